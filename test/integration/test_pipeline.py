"""The experiment end to end: five node processes (or the five in one) over DDS, the bag, the report,
the offline twin."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import REPO
from rosbags.rosbag2 import Reader

import vs6577_kinematics as kin
from vs6577_common import cdr
from vs6577_common.topics import JOINT_STATE, POSE_STAMPED, TOPIC_TYPES
from vs6577_driver.servo_params import ServoParams
from vs6577_eval import bag as bags
from vs6577_eval import experiment, offline, reference
from vs6577_eval.bag import bulk, mcap_index
from vs6577_eval.bag import load as read_bag
from vs6577_eval.bag.read import read_metadata
from vs6577_eval.bag.rosbag2_write import TYPESTORE

SHORT = {"transition_s": 2.0, "circle_s": 4.0, "return_s": 2.0}
N_REF = int(8.0 * 1024) + 1
# The driver's jitter buffer: commands apply at stamp + 150 ms, so transport and
# scheduling delays below that do not change the motion. (p99 is a few ms on a quiet
# machine, but a loaded two-core box stalls single processes for 30-100 ms.)
DELAY = 0.15


def _experiment(tmp_path_factory, step: bool = False, one_process: bool = False, path: str = "", **driver):
    import os

    from ros_harness import next_domain, ros_env

    env = ros_env(next_domain())
    saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ.update({k: env[k] for k in saved})
    out = tmp_path_factory.mktemp("experiment")
    try:
        overrides = {
            "trajectory_publisher": {} if path else dict(SHORT),
            "driver": {"command_delay_s": DELAY, **driver},
        }
        rep = experiment.run(
            experiment.Settings(
                out_dir=out,
                profile="" if path else "short",
                path=path,
                step=step,
                overrides=overrides,
                env=env,
                quiet=True,
                one_process=one_process,
            )
        )
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return out, rep


@pytest.fixture(scope="module", params=[False, True], ids=["five_processes", "one_process"])
def run(tmp_path_factory, request):
    # every check below holds for both deployments: the same nodes, in five processes or in one
    return _experiment(tmp_path_factory, one_process=request.param)


def test_outputs_exist(run):
    import yaml

    out, _ = run
    meta = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert "vs6577_windows" in meta["custom_data"]
    for name in (
        "report.json",
        "report.md",
        "path_3d.png",
        "xyz_reference_vs_output.png",
        "error_over_time.png",
        "rmse_per_phase.png",
        "joint_angles.png",
    ):
        assert (out / name).stat().st_size > 0, name
    assert (out / "bag" / "metadata.yaml").exists()
    assert list((out / "bag").glob("*.mcap"))


def test_report_schema(run):
    _, rep = run
    for phase in ("transition", "circle", "return", "overall"):
        ph = rep["phases"][phase]
        assert isinstance(ph["n"], int) and ph["n"] > 0
        for key in ("rmse_m", "max_abs_m"):
            assert set(ph[key]) == {"x", "y", "z", "3d"}
            assert all(np.isfinite(v) and v >= 0 for v in ph[key].values())
        assert ph["max_abs_m"]["3d"] >= ph["rmse_m"]["3d"]
    # phase sample counts add up and match the windows at 1024 Hz
    assert rep["phases"]["overall"]["n"] == sum(rep["phases"][p]["n"] for p in ("transition", "circle", "return"))
    assert abs(rep["phases"]["circle"]["n"] - 4 * 1024) <= 2
    # the servo's type-1 lag is 2 zeta / wn = 79.6 ms; the pipeline adds transport latency
    assert 0.078 + DELAY < rep["phases"]["circle"]["lag_s"] < 0.095 + DELAY


def test_bag_topics_types_counts_and_stamps(run):
    # read with the package's own chunk reader; rosbags' deserialiser checks a sample of messages
    out, _ = run
    src = bags.locate(out / "bag")
    sc = mcap_index.scan(src.mcap)
    assert sc.complete and not sc.problems
    meta = read_metadata(out / "bag" / "metadata.yaml")
    listed = {m["topic_metadata"]["name"]: m for m in meta["topics_with_message_count"]}
    for name, msgtype in TOPIC_TYPES.items():  # every topic, even one nobody published on
        topic = "/" + name.lstrip("/")
        assert listed[topic]["topic_metadata"]["type"] == msgtype, name
        if topic in sc.topics:
            assert sc.topics[topic].channel.msgtype == msgtype
    counts = {t: len(top) for t, top in sc.topics.items()}
    assert {t: m["message_count"] for t, m in listed.items() if m["message_count"]} == counts
    assert listed["/joint_trajectory"]["message_count"] == 0  # (no trajectory in this run)
    # zero loss at the first two hops: every reference sample became a command
    assert counts["/reference_pose"] == N_REF
    assert counts["/joint_command"] == N_REF
    assert counts["/tracking_error"] > 0.9 * N_REF
    stamps, names, frames = {}, set(), set()
    for topic in ("/reference_pose", "/fk_pose"):
        raws = sc.topics[topic].raw()
        stamps[topic] = bulk.pose_stamped(raws)[0].tolist()
        frames |= {TYPESTORE.deserialize_cdr(r, POSE_STAMPED).header.frame_id for r in raws[::500]}
    for topic in ("/joint_command", "/joint_states"):
        raws = sc.topics[topic].raw()
        stamps[topic] = bulk.joint_state(raws)[0].tolist()
        names |= {tuple(cdr.joint_state(r)[1]) for r in raws}
    typed = [TYPESTORE.deserialize_cdr(r, JOINT_STATE) for r in sc.topics["/joint_command"].raw()[:5]]
    assert [cdr.stamp_ns(r) for r in sc.topics["/joint_command"].raw()[:5]] == stamps["/joint_command"][:5]
    assert names == {tuple(f"joint_{i}" for i in range(1, 7))}
    assert frames == {"base_link"}
    # reference stamps are t0 + i / 1024 s exactly (to the rounding of a nanosecond)
    step = np.diff(np.sort(np.array(stamps["/reference_pose"])))
    assert np.all(np.abs(step - 1e9 / 1024) <= 1)
    # a command keeps its reference's stamp; an fk_pose keeps its joint state's stamp
    assert set(stamps["/joint_command"]) == set(stamps["/reference_pose"])
    # (from the first joint state the evaluator recorded: before that its subscription had not matched yet)
    js = set(stamps["/joint_states"])
    fk = set(stamps["/fk_pose"])
    assert {t for t in fk if t >= min(js)} <= js
    # and during the trajectory every joint state became an fk_pose: zero loss at that hop too
    ref = stamps["/reference_pose"]
    during = {t for t in js if min(ref) <= t <= max(ref)}
    assert len(during) > 8000 and during <= fk
    assert all(len(m.position) == 6 and list(m.name) == [f"joint_{i}" for i in range(1, 7)] for m in typed)


def test_phases_recoverable_from_the_bag(run):
    out, rep = run
    data = read_bag(out / "bag")
    assert [p for _, p in data.phases] == ["transition", "circle", "return", "done"]
    assert set(data.windows_ns) == {"transition", "circle", "return"}
    assert {k: list(v) for k, v in data.windows_ns.items()} == rep["windows_ns"]
    w = data.windows_ns
    assert w["transition"][1] == w["circle"][0] and w["circle"][1] == w["return"][0]
    assert abs((w["circle"][1] - w["circle"][0]) / 1e9 - 4.0) < 1e-9
    assert json.loads(data.custom["vs6577_windows"])["samples"] == N_REF


def test_report_matches_the_offline_pipeline(run):
    _, rep = run
    # Same profile, same servo parameters (config/experiment.yaml defaults), same
    # command delay, no ROS. What remains is the driver's cycle phase against the
    # reference grid (< 1 ms) and any transport delay beyond the buffer:
    # RMSE agrees within 2 % + 0.02 mm per axis.
    off = offline.run(reference.profile("short", **SHORT), command_delay_s=DELAY).report
    rows = []
    for phase in ("transition", "circle", "return", "overall"):
        for axis in ("x", "y", "z", "3d"):
            a = rep["phases"][phase]["rmse_m"][axis]
            b = off["phases"][phase]["rmse_m"][axis]
            rows.append((phase, axis, a, b, abs(a - b) <= 0.02 * b + 2e-5))
        assert rep["phases"][phase]["n"] == pytest.approx(off["phases"][phase]["n"], abs=3)
    print("ROS vs offline RMSE (mm):", [(p, x, round(1e3 * a, 4), round(1e3 * b, 4)) for p, x, a, b, _ in rows])
    assert all(r[-1] for r in rows), [r for r in rows if not r[-1]]


def test_analysis_of_the_bag_reproduces_the_report(run):
    from vs6577_eval import analyze
    from vs6577_eval import bag as bags

    out, rep = run
    again = analyze.analyse(bags.load(out / "bag"))
    for phase, ph in rep["phases"].items():
        for key in ("rmse_m", "max_abs_m", "mean_m", "p95_m", "rmse_compensated_m"):
            for axis, v in ph[key].items():
                assert again["phases"][phase][key][axis] == pytest.approx(v, rel=1e-9, abs=1e-12), (phase, key, axis)
        assert again["phases"][phase]["n"] == ph["n"]
        assert again["phases"][phase]["lag_s"] == pytest.approx(ph["lag_s"], abs=1e-9)


def test_bulk_decoder_equals_rosbags_on_every_message_of_a_real_bag(run):
    from vs6577_eval.bag import bulk
    from vs6577_eval.bag import mcap_index as mcapscan

    out, _ = run
    sc = mcapscan.scan(next((out / "bag").glob("*.mcap")))
    with Reader(out / "bag") as reader:
        for topic in ("/reference_pose", "/fk_pose", "/joint_command", "/joint_states"):
            conn = next(c for c in reader.connections if c.topic == topic)
            msgs = [TYPESTORE.deserialize_cdr(raw, conn.msgtype) for _, _, raw in reader.messages(connections=[conn])]
            top = sc.topics[topic]
            assert len(top) == len(msgs) == conn.msgcount
            stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs])
            if conn.msgtype.endswith("PoseStamped"):
                t, v = bulk.pose_stamped(top.raw())
                ref = np.array(
                    [
                        [
                            m.pose.position.x,
                            m.pose.position.y,
                            m.pose.position.z,
                            m.pose.orientation.x,
                            m.pose.orientation.y,
                            m.pose.orientation.z,
                            m.pose.orientation.w,
                        ]
                        for m in msgs
                    ]
                )
            else:
                t, v, names = bulk.joint_state(top.raw())
                ref = np.array([m.position for m in msgs])
                assert names == list(msgs[0].name)
            assert np.array_equal(t, stamps) and np.array_equal(v, ref), topic


def test_tf_in_the_bag_composes_to_the_fk_pose(run):
    # what RViz or Foxglove does on replay: /tf_static + /tf up to tool0 at each stamp, decoded by
    # rosbags (not the package's packer), equals the fk_pose of that joint state to 1e-9
    out, _ = run
    sc = mcap_index.scan(bags.locate(out / "bag").mcap)
    tf_type = TOPIC_TYPES["/tf"]
    static = [TYPESTORE.deserialize_cdr(r, tf_type) for r in sc.topics["/tf_static"].raw()]
    moving = [TYPESTORE.deserialize_cdr(r, tf_type) for r in sc.topics["/tf"].raw()]
    assert len(moving) == len(sc.topics["/joint_states"])

    def matrix(tf) -> np.ndarray:
        t, q = tf.transform.translation, tf.transform.rotation
        T = np.eye(4)
        T[:3, :3] = kin.quaternion_to_matrix((q.x, q.y, q.z, q.w))
        T[:3, 3] = (t.x, t.y, t.z)
        return T

    edges = {tf.child_frame_id: (tf.header.frame_id, matrix(tf)) for m in static for tf in m.transforms}
    fk_t, fk_v = bulk.pose_stamped(sc.topics["/fk_pose"].raw())
    fk = dict(zip(fk_t.tolist(), fk_v))
    worst, checked = 0.0, 0
    for m in moving:
        stamp = m.transforms[0].header.stamp.sec * 1_000_000_000 + m.transforms[0].header.stamp.nanosec
        if stamp not in fk:
            continue
        tree = dict(edges, **{tf.child_frame_id: (tf.header.frame_id, matrix(tf)) for tf in m.transforms})
        T, frame = np.eye(4), "tool0"
        while frame != "base_link":
            parent, M = tree[frame]
            T, frame = M @ T, parent
        p = fk[stamp]
        want = np.eye(4)
        want[:3, :3] = kin.quaternion_to_matrix(p[3:])
        want[:3, 3] = p[:3]
        worst = max(worst, float(np.abs(T - want).max()))
        checked += 1
    assert checked > 8000
    assert worst < 1e-9, worst
    description = cdr.string(sc.topics["/robot_description"].raw()[0])
    assert '<robot name="denso_vs6577"' in description and 'name="tool0"' in description


def test_step_run_matches_the_offline_step_run(tmp_path_factory):
    # the paper's step reference: both pipelines start the arm at home, so the transition
    # errors are the travel to the held target, the same in both within 2 %. A step magnifies
    # the computer's disturbances (reference poses lost at the step move the whole travel), so
    # the check that holds whatever the timing is against the run's own commands replayed
    # through the same servo; the one against the undisturbed offline run holds when the run
    # is valid, and a run that is not must say why.
    out, rep = _experiment(tmp_path_factory, step=True)
    off = offline.run(reference.profile("short", step=True, **SHORT), command_delay_s=DELAY).report
    own = offline.replay(read_bag(out / "bag"), ServoParams()).report
    if not rep["run"]["valid"]:
        assert rep["run"]["reasons"], rep["run"]
    for phase in ("transition", "return"):
        a, b, c = (r["phases"][phase]["rmse_m"]["3d"] for r in (rep, off, own))
        assert c > 0.01 and a == pytest.approx(c, rel=0.02), (phase, a, c)
        if rep["run"]["valid"]:
            assert b > 0.01 and a == pytest.approx(b, rel=0.02), (phase, a, b)
        assert rep["phases"][phase]["lag_s"] is None and "not meaningful" in rep["phases"][phase]["lag_note"]
    # nothing compared across the jumps: the circle's largest error is the circle's own (the lag
    # behind its reference, as in the smooth run), not a sample against the 0.3 m step
    smooth = offline.run(reference.profile("short", **SHORT), command_delay_s=DELAY).report
    bound = smooth["phases"]["circle"]["max_abs_m"]["3d"]
    assert rep["phases"]["circle"]["max_abs_m"]["3d"] <= 1.05 * bound + 2e-5, (rep["phases"]["circle"], bound)


@pytest.mark.parametrize("name", ["square", "figure_eight", "pick_and_place"])
def test_a_path_file_runs_over_ros_its_segments_the_phases_and_offline_agrees(tmp_path_factory, name):
    # the path's segments are the report's phases, in order, each with its samples; the ROS run
    # and the offline pipeline of the same path agree within 2 % + 0.02 mm per axis, as the paper's do
    file = REPO / "config" / "paths" / f"{name}.yaml"
    out, rep = _experiment(tmp_path_factory, one_process=True, path=str(file))
    assert rep["run"]["valid"], rep["run"]["reasons"]
    traj = reference.load(file)
    assert list(rep["phases"]) == [*traj.phases, "overall"]
    off = offline.run(traj, command_delay_s=DELAY).report
    rows = []
    for phase in rep["phases"]:
        expected = (traj.windows[phase][1] - traj.windows[phase][0]) * 1024 if phase != "overall" else len(traj)
        assert rep["phases"][phase]["n"] == pytest.approx(expected, abs=3 + 0.01 * expected), phase
        for axis in ("x", "y", "z", "3d"):
            a, b = rep["phases"][phase]["rmse_m"][axis], off["phases"][phase]["rmse_m"][axis]
            rows.append((phase, axis, a, b, abs(a - b) <= 0.02 * b + 2e-5))
    print(
        f"{name}: ROS vs offline RMSE (mm):", [(p, x, round(1e3 * a, 4), round(1e3 * b, 4)) for p, x, a, b, _ in rows]
    )
    assert all(r[-1] for r in rows), [r for r in rows if not r[-1]]
    md = (out / "report.md").read_text()
    assert all(f"| {phase} |" in md for phase in traj.phases), md


def test_feedforward_over_ros_tracks_the_circle_within_20_micrometres(tmp_path_factory):
    # the driver shapes the streamed commands for its own servo model: the lag is gone
    _, rep = _experiment(tmp_path_factory, one_process=True, feedforward="own")
    assert rep["run"]["valid"], rep["run"]["reasons"]
    assert rep["run"]["driver"]["feedforward"] == "own"  # the report says how its commands were made
    ph = rep["phases"]
    assert ph["circle"]["rmse_m"]["3d"] <= 20e-6, ph["circle"]["rmse_m"]
    assert ph["transition"]["rmse_m"]["3d"] <= 0.2e-3 and ph["return"]["rmse_m"]["3d"] <= 0.2e-3
    off = offline.run(reference.profile("short", **SHORT), command_delay_s=DELAY).report["phases"]
    assert off["circle"]["rmse_m"]["3d"] > 50 * ph["circle"]["rmse_m"]["3d"]  # unshaped: the servo's lag


def test_a_path_with_corners_is_shaped_through_the_filter_over_ros_as_offline(tmp_path_factory):
    # poses at 100 Hz replayed piecewise linear: the driver smooths the reference it inverts, so
    # nothing saturates, and the figures are the offline pipeline's
    from conftest import CIRCLE_POSES

    file = CIRCLE_POSES

    out, rep = _experiment(
        tmp_path_factory, path=str(file), one_process=True, feedforward="own", feedforward_filter_hz=20.0
    )
    assert "Commands: shaped for own, reference filtered at 20 Hz" in (out / "report.md").read_text()
    assert rep["run"]["valid"], rep["run"]["reasons"]
    assert rep["run"]["driver"]["feedforward"] == "own, reference filtered at 20 Hz"
    assert rep["run"]["driver"]["saturation"]["saturated"] == 0 and rep["run"]["driver"]["refused"] == {}
    off = offline.run(
        reference.load(file), command_delay_s=DELAY, feedforward=ServoParams(), feedforward_filter_hz=20.0
    ).report["phases"]
    a, b = rep["phases"]["circle"]["rmse_m"]["3d"], off["circle"]["rmse_m"]["3d"]
    print("circle RMSE 3d over ROS", a, "offline", b)
    assert a == pytest.approx(b, rel=0.05) and b < 0.005e-3


def test_shaped_commands_a_step_asks_beyond_the_limits_saturate_over_ros_as_offline(tmp_path_factory):
    # the step's inverse is an impulse far past the limits: the driver holds the shaped commands
    # inside them (it refuses none), as the offline pipeline does, and the report says where
    from ros_harness import undisturbed

    rep, _ = undisturbed(lambda k: _experiment(tmp_path_factory, step=True, one_process=True, feedforward="own")[1])
    off = offline.run(reference.profile("short", step=True, **SHORT), command_delay_s=DELAY, feedforward=ServoParams())
    assert off.saturation is not None and off.saturation.samples > 0
    sat = rep["run"]["driver"]["saturation"]
    print("saturated over ROS", sat, "offline", off.saturation)
    assert rep["run"]["driver"]["refused"] == {}
    assert [n > 0 for n in sat["per_joint"]] == [n > 0 for n in off.saturation.per_joint]
    assert sat["saturated"] == pytest.approx(off.saturation.samples, rel=0.05)
    assert sat["first"].startswith("joint_")
    for phase in ("transition", "return"):
        a, b = (r["phases"][phase]["rmse_m"]["3d"] for r in (rep, off.report))
        assert a == pytest.approx(b, rel=0.05), (phase, a, b)
