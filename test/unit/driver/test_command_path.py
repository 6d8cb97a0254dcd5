"""The driver's command path (vs6577_driver/command_path.py): streamed commands at once or delayed,
trajectories waiting, joined and followed, and what ends them."""

from __future__ import annotations

import pytest

from vs6577_driver.command_path import CommandPath
from vs6577_driver.joint_trajectory import NS, prepare
from vs6577_kinematics.model import JOINT_NAMES, VS6577

HOME = list(VS6577.home)


def at_j1(x: float) -> list[float]:
    return [x, *HOME[1:]]


def _prep(points, times):
    return prepare(list(JOINT_NAMES), times, points, None, VS6577)


class Events:
    def __init__(self) -> None:
        self.started: list[tuple[int, float]] = []
        self.refused: list[str] = []
        self.done = 0

    def path(self, command_delay_ns: int = 0) -> CommandPath:
        return CommandPath(
            HOME, VS6577, command_delay_ns,
            on_started=lambda n, s: self.started.append((n, s)),
            on_refused=self.refused.append,
            on_done=self._done,
        )  # fmt: skip

    def _done(self) -> None:
        self.done += 1


def test_a_streamed_command_is_the_set_point_at_once_without_a_delay():
    p = Events().path()
    assert not p.scheduled and p.set_point_at(0) == HOME
    p.stream(5 * NS, at_j1(0.1), now_ns=0)  # its stamp does not matter: used at once
    assert p.set_point_at(0) == at_j1(0.1)


def test_delayed_commands_apply_at_stamp_plus_delay_in_stamp_order():
    p = Events().path(command_delay_ns=30_000_000)
    assert p.scheduled
    p.stream(100_000_000, at_j1(0.1), now_ns=0)
    p.stream(140_000_000, at_j1(0.3), now_ns=0)
    p.stream(120_000_000, at_j1(0.2), now_ns=0)  # late, out of order: kept in apply-time order
    assert p.set_point_at(129_999_999) == HOME
    assert p.set_point_at(130_000_000) == at_j1(0.1)
    assert p.set_point_at(160_000_000) == at_j1(0.2)
    assert p.set_point_at(10 * NS) == at_j1(0.3) and not p.queue  # used up
    p.stream(11 * NS, at_j1(0.4), now_ns=0)
    p.hold(at_j1(-0.1))  # holding drops what is queued
    assert p.set_point_at(12 * NS) == at_j1(-0.1)


def test_a_trajectory_waits_for_its_start_then_is_followed_to_its_end():
    ev = Events()
    p = ev.path()
    prep = _prep([at_j1(0.2)], [1.0])
    assert p.install(prep, 2 * NS, 1, p.next_epoch())
    assert p.scheduled and p.set_point_at(NS) == HOME and not ev.started
    q = p.set_point_at(2 * NS)
    assert q == pytest.approx(HOME) and ev.started == [(1, pytest.approx(1.0))]
    mid = p.set_point_at(2 * NS + NS // 2)
    assert 0.0 < mid[0] < 0.2
    assert p.set_point_at(3 * NS) == pytest.approx(at_j1(0.2)) and ev.done == 1 and not p.scheduled
    assert p.set_point_at(4 * NS) == pytest.approx(at_j1(0.2))  # holds the last point
    assert p.started == 1


def test_what_ends_a_trajectory():
    ev = Events()
    p = ev.path()
    prep = _prep([at_j1(0.2)], [1.0])
    # superseded while it was checked: a newer arrival (or a command) bumped the epoch
    epoch = p.next_epoch()
    p.next_epoch()
    assert not p.install(prep, 0, 1, epoch)
    # a streamed command takes over where the trajectory's set-point is
    assert p.install(prep, 0, 1, p.next_epoch())
    mid = p.set_point_at(NS // 2)
    p.stream(0, at_j1(-0.1), now_ns=NS // 2)
    assert not p.scheduled and p.set_point_at(NS) == at_j1(-0.1)
    # clear: nothing waiting, the set-point stays, or becomes the one given
    assert p.install(prep, 5 * NS, 1, p.next_epoch())
    p.clear(0)
    assert not p.scheduled and p.set_point_at(6 * NS) == at_j1(-0.1)
    p.clear(0, hold=mid)
    assert p.set_point_at(6 * NS) == mid
    assert ev.done == 0


def test_a_trajectory_that_cannot_join_the_set_point_is_refused_and_nothing_moves():
    ev = Events()
    p = ev.path()
    p.stream(0, at_j1(0.1), now_ns=0)
    # a first point at time 0 must be where the set-point is
    prep = _prep([at_j1(0.3), at_j1(0.4)], [0.0, 1.0])
    assert p.install(prep, 0, 2, p.next_epoch())
    assert p.set_point_at(NS) == at_j1(0.1)
    assert len(ev.refused) == 1 and "only a point at the start position may have time 0" in ev.refused[0]
    assert not ev.started and not p.scheduled


def test_a_trajectory_arriving_while_one_is_followed_joins_it_at_its_speed():
    ev = Events()
    p = ev.path()
    assert p.install(_prep([at_j1(0.4)], [2.0]), 0, 1, p.next_epoch())
    p.set_point_at(0)
    q1 = p.set_point_at(NS)
    assert p.follow is not None
    v1 = p.progress().v
    assert p.install(_prep([at_j1(0.0)], [2.0]), NS, 1, p.next_epoch())
    q2 = p.set_point_at(NS)
    assert q2 == pytest.approx(q1) and p.progress().v == pytest.approx(v1)  # no jump in speed
    assert len(ev.started) == 2


def test_progress_names_the_followed_trajectorys_epoch_until_another_takes_over():
    p = Events().path()
    epoch = p.next_epoch()
    assert p.install(_prep([at_j1(0.4)], [2.0]), 0, 1, epoch)
    p.set_point_at(NS // 2)
    assert p.progress().epoch == epoch and p.progress().following
    p.next_epoch()  # a trajectory arrives and is refused while checked: this one goes on
    p.set_point_at(NS)
    assert p.progress().epoch == epoch and p.outcome(epoch) is None
    p.stream(NS, at_j1(0.2), NS)  # a streamed command takes over
    assert p.progress().epoch == 0 and not p.progress().following and p.outcome(epoch) is None


def test_only_the_newest_outcomes_are_kept():
    from vs6577_driver.command_path import ENDED_KEPT

    p = Events().path()
    epochs = []
    for k in range(ENDED_KEPT + 10):
        epoch = p.next_epoch()
        assert p.install(_prep([at_j1(0.01 * (k % 2))], [0.5]), k * NS, 1, epoch)
        p.set_point_at(k * NS)  # started
        p.set_point_at(k * NS + 6 * NS // 10)  # past its end: it ran to its end
        epochs.append(epoch)
    assert all(p.outcome(e) == "" for e in epochs[-ENDED_KEPT:])
    assert p.outcome(epochs[0]) is None and len(p._ended) == ENDED_KEPT
