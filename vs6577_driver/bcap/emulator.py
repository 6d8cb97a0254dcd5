"""A VS-6577 controller emulator serving b-CAP on a pseudo-terminal (serial framing), TCP or UDP.

It holds to the controller as DENSO documents it (vs6577_driver/bcap/rc.py, docs/controller.md),
for an RC8 or an RC7M (``--controller``); nothing makes it more lenient:
  * slave mode: slvChangeMode with a mode the generation accepts; slvMove set-points in degrees
    (J1..J8, a ninth mask element accepted) into the controller's buffer (3 slots in 0x0** and
    0x2**, 1 overwritten in 0x1**), one executed every 8 ms cycle and checked there against the
    joint limits and the per-cycle speed and acceleration (the arm model's, where DENSO publishes
    none); in 0x2** the reply waits for a free slot. An empty buffer while the arm moves is
    0x84201482; any error leaves slave mode. The reply is the joints, in degrees [J1..J8];
  * a command not allowed in slave mode (ClearError, Motor, TakeArm, GiveArm, Robot_Move) is
    0x83501032; slvMove outside slave mode is 0x83500121;
  * outside slave mode, Robot_Move PTP to a joint pose (motion.py: SPEED, ACCEL, pass motion @P,
    Next), scaled by the robot variables @EXTSPEED and @EXTACCEL, interpolated by the controller
    each 8 ms cycle; a motion command's reply waits until the motion before it lets it start;
  * errors latch (@ERROR_CODE reads them) until ClearError; e-stop (``estop()`` or Robot_Halt)
    stops at once and turns the motors off;
  * HighCurJntEx answers [time ms, J1..J8] (degrees); TakeArm/GiveArm/Motor as on the arm.
The servo behind it is the driver's sim model, stepped in real time at 1 kHz; the slave cycle
runs on the same clock. Fault injection: drop every n-th reply, corrupt every n-th reply, delay
replies, take up every n-th request late (a busy controller), close the link after n requests;
``baud`` makes replies take a serial line's time.
"""

from __future__ import annotations

import math
import os
import socket
import sys
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from vs6577_driver.realtime import fifo
from vs6577_driver.servo import ServoModel
from vs6577_driver.servo_params import ServoParams
from vs6577_kinematics.model import VS6577, RobotModel

from . import rc
from .codec import (
    E_HANDLE,
    E_INVALIDARG,
    E_NOT_STARTED,
    E_NOTIMPL,
    ID_CONTROLLER_CONNECT,
    ID_CONTROLLER_DISCONNECT,
    ID_CONTROLLER_EXECUTE,
    ID_CONTROLLER_GETROBOT,
    ID_CONTROLLER_GETVARIABLE,
    ID_ROBOT_EXECUTE,
    ID_ROBOT_GETVARIABLE,
    ID_ROBOT_HALT,
    ID_ROBOT_MOVE,
    ID_ROBOT_RELEASE,
    ID_SERVICE_START,
    ID_SERVICE_STOP,
    ID_VARIABLE_GETVALUE,
    ID_VARIABLE_PUTVALUE,
    ID_VARIABLE_RELEASE,
    S_OK,
    VT_ARRAY,
    VT_R8,
    FrameReader,
    Packet,
    Variant,
)
from .motion import Motion, MoveError, parse_move

# what the controller refuses while in slave mode (pendant text, denso_robot_ros#42); assumed: which ones
REFUSED_IN_SLAVE_MODE = ("ClearError", "Motor", "TakeArm", "GiveArm")
# how often a held slvMove reply looks again for a free slot (s)
HELD_POLL_S = 0.0005


@dataclass
class Faults:
    drop_every: int = 0  # drop the n-th, 2n-th ... reply
    corrupt_every: int = 0  # flip a byte of the n-th, 2n-th ... reply
    delay_s: float = 0.0  # hold every reply this long
    close_after: int = 0  # close the link after this many requests (0: never)
    executing_first: bool = False  # answer S_EXECUTING (0x900) before every real reply
    garbage_every: int = 0  # put line noise (including a stray SOH) before the n-th, 2n-th ... reply
    malformed_every: int = 0  # answer the n-th, 2n-th ... request S_OK but with a string for its values
    late_every: int = 0  # take up the n-th, 2n-th ... request late_s after it came (a busy controller)
    late_s: float = 0.0


class Controller:
    """The controller's state machine; ``handle(packet)`` -> (HRESULT, return values)."""

    def __init__(
        self,
        servo: ServoParams | None = None,
        q0: Any = None,
        generation: rc.Generation = rc.RC8,
        model: RobotModel = VS6577,
    ) -> None:
        self.lock = threading.RLock()
        self.servo = ServoModel(servo or ServoParams(), 0.001, list(q0 if q0 is not None else model.home))
        self.generation = generation
        self.limits = rc.CycleLimits(model.lower, model.upper, model.velocity, model.acceleration)
        self.t0 = time.monotonic()
        self.steps = 0
        self.cycles_run = 0  # 8 ms slave cycles since t0
        self.started = False
        self.handles: dict[int, str] = {}
        self.next_handle = 1
        self.arm_taken = False
        self.motor = False
        self.slave: rc.SlaveCycle | None = None
        self.recv_format = rc.RECV_POSE_J
        self.error = 0
        self.target = self.servo.target
        self.counts: dict[str, int] = {}
        self.motion: Motion | None = None  # Robot_Move's interpolation, while one runs
        # the external speed and acceleration (%), robot variables a pendant sets (RC7M guide)
        self.ext = {"@EXTSPEED": 100.0, "@EXTACCEL": 100.0, "@EXTDECEL": 100.0}

    @property
    def slave_mode(self) -> int:
        return self.slave.mode if self.slave is not None and self.slave.active else 0

    # -- real time -----------------------------------------------------------------------
    def advance(self) -> None:
        """Step the servo up to now (1 kHz), running each 8 ms slave cycle on the way."""
        with self.lock:
            now = time.monotonic()
            due = int((now - self.t0) / 0.001)
            n = min(due - self.steps, 5000)
            for _ in range(max(0, n)):
                self.steps += 1
                # the 8 ms cycle runs whether or not the controller is in slave mode: slave mode
                # starts at the next cycle boundary, never with cycles owed from before
                if self.steps * 0.001 >= (self.cycles_run + 1) * rc.CYCLE_S - 1e-9:
                    self.cycles_run += 1
                    if self.slave is not None:
                        self._slave_cycle()
                    elif self.motion is not None:
                        self.target = list(self.motion.position(self.cycles_run * rc.CYCLE_S))
                cmd = self.target if (self.motor and not self.error) else self.servo.target
                self.servo.step(cmd)
            self.steps = due

    def _slave_cycle(self) -> None:
        sc = self.slave
        assert sc is not None
        if not sc.active:
            return
        code = sc.cycle()
        if code:
            self._fault(code)
            return
        self.target = list(sc.q)

    def joints_deg(self) -> list[float]:
        return [math.degrees(v) for v in self.servo.measured()] + [0.0, 0.0]

    def estop(self) -> None:
        with self.lock:
            self.servo.halt()
            self.motor = False
            self.slave = None
            self.motion = None
            self.error = rc.ESTOP
            self.target = self.servo.target

    def _fault(self, code: int) -> None:
        # any error leaves slave mode and stops the arm (DENSO staff, denso_robot_ros#6)
        self.error = code
        self.slave = None
        self.motion = None
        self.servo.brake()
        self.target = self.servo.target
        self.counts[f"error_{code:08X}"] = self.counts.get(f"error_{code:08X}", 0) + 1

    def _new_handle(self, kind: str) -> int:
        h = self.next_handle
        self.next_handle += 1
        self.handles[h] = kind
        return h

    # -- functions -------------------------------------------------------------------------
    def handle(self, pkt: Packet) -> tuple[int, list[Any]]:
        fid, a = pkt.code, pkt.args
        if fid == ID_ROBOT_EXECUTE and len(a) > 1 and str(a[1]) == "slvMove":
            self._hold_for_a_slot()
        if fid == ID_ROBOT_MOVE:
            return self._robot_move(a)
        with self.lock:
            self.advance()
            self.counts[str(fid)] = self.counts.get(str(fid), 0) + 1
            if fid == ID_SERVICE_START:
                self.started = True
                return S_OK, []
            if fid == ID_SERVICE_STOP:
                self.started = False
                return S_OK, []
            if not self.started:
                return E_NOT_STARTED, []
            if fid == ID_CONTROLLER_CONNECT:
                return S_OK, [self._new_handle("controller")]
            if fid in (ID_CONTROLLER_GETROBOT, ID_CONTROLLER_GETVARIABLE):
                if self.handles.get(_int(a, 0)) != "controller":
                    return E_HANDLE, []
                name = str(a[1]) if len(a) > 1 else ""
                return S_OK, [self._new_handle("robot" if fid == ID_CONTROLLER_GETROBOT else f"var:{name}")]
            if fid == ID_ROBOT_GETVARIABLE:
                if self.handles.get(_int(a, 0)) != "robot":
                    return E_HANDLE, []
                return S_OK, [self._new_handle(f"var:{str(a[1]) if len(a) > 1 else ''}")]
            if fid in (ID_CONTROLLER_DISCONNECT, ID_ROBOT_RELEASE, ID_VARIABLE_RELEASE):
                self.handles.pop(_int(a, 0), None)
                return S_OK, []
            if fid == ID_CONTROLLER_EXECUTE:
                cmd = str(a[1]) if len(a) > 1 else ""
                if cmd == "ClearError":
                    if self.slave_mode:
                        return self._refused_in_slave()
                    self.error = 0
                    return S_OK, []
                if cmd in ("GetCurErrorCount",):
                    return S_OK, [1 if self.error else 0]
                return E_NOTIMPL, []
            if fid == ID_VARIABLE_GETVALUE:
                kind = self.handles.get(_int(a, 0), "")
                if kind == "var:@ERROR_CODE":
                    return S_OK, [self.error]
                if kind == "var:@CURRENT_TIME":
                    return S_OK, [time.monotonic() - self.t0]
                if kind == "var:@TYPE_NAME":
                    return S_OK, ["VS-6577"]
                if kind == "var:@VERSION":
                    return S_OK, [f"emulator ({self.generation.name})"]
                if kind[4:] in self.ext:
                    return S_OK, [self.ext[kind[4:]]]
                return (E_HANDLE, []) if not kind.startswith("var:") else (S_OK, [0])
            if fid == ID_VARIABLE_PUTVALUE:
                name = self.handles.get(_int(a, 0), "")[4:]
                if name in self.ext:
                    v = _first(a[1]) if len(a) > 1 else None
                    if not isinstance(v, (int, float)) or not (0.0 < float(v) <= 100.0):
                        return E_INVALIDARG, []
                    self.ext[name] = float(v)
                return S_OK, []
            if fid == ID_ROBOT_HALT:  # Robot_Halt: e-stop
                self.estop()
                return S_OK, []
            if fid == ID_ROBOT_EXECUTE:
                if self.handles.get(_int(a, 0)) != "robot":
                    return E_HANDLE, []
                return self._robot_execute(str(a[1]) if len(a) > 1 else "", a[2] if len(a) > 2 else None)
            return E_NOTIMPL, []

    def _not_ready(self) -> int:
        """Why the arm cannot be moved now (a latched error, the arm not taken, the motors off), or 0."""
        if self.error:
            return rc.IN_ERROR
        if not self.arm_taken:
            return rc.ARM_NOT_TAKEN
        return 0 if self.motor else rc.MOTOR_OFF

    def _clock(self) -> float:
        """The controller's time (s since it started); its cycles run at multiples of 8 ms."""
        return time.monotonic() - self.t0

    def _robot_move(self, a: list[Any]) -> tuple[int, list[Any]]:
        """Robot_Move: checked, held until the motion before it lets it start, started at a cycle."""
        with self.lock:
            self.advance()
            self.counts[str(ID_ROBOT_MOVE)] = self.counts.get(str(ID_ROBOT_MOVE), 0) + 1
            if not self.started:
                return E_NOT_STARTED, []
            if self.handles.get(_int(a, 0)) != "robot":
                return E_HANDLE, []
            if self.slave_mode:
                return self._refused_in_slave()
            if self._not_ready():
                return self._not_ready(), []
            try:
                move = parse_move(_int(a, 1), a[2] if len(a) > 2 else None, a[3] if len(a) > 3 else "")
            except MoveError:
                return E_INVALIDARG, []
            lim = self.limits
            for j, x in enumerate(move.target):
                if not lim.lower[j] - 1e-9 <= x <= lim.upper[j] + 1e-9:
                    self._fault(rc.software_limit(j))
                    return rc.software_limit(j), []
            if self.motion is None:
                self.servo.release()
                self.motion = Motion(self.target, lim.velocity, lim.acceleration)
            motion = self.motion
            arrived = self._clock()
        if not self._wait(lambda: motion.free_at()):
            return self.error or rc.IN_ERROR, []
        with self.lock:
            self.advance()
            if self.motion is not motion:
                return self.error or rc.IN_ERROR, []
            # at the first cycle after it arrived and the motion before let it start (a move has made no
            # progress at its start, so the cycle that just ran is as good); an older one is gone: the next
            start = rc.next_cycle(max(arrived, motion.free_at()))
            if start < self.cycles_run * rc.CYCLE_S - 1e-6:
                start = rc.next_cycle(self._clock())
            speed = move.speed_pct * self.ext["@EXTSPEED"] / 100.0
            accel = move.accel_pct * self.ext["@EXTACCEL"] / 100.0
            running = motion.start(replace(move, speed_pct=speed, accel_pct=accel), start)
        # the reply comes once the motion has started (Next), or has let the next one start
        if not self._wait(lambda: start if running is None or move.next_ else running.released):
            return self.error or rc.IN_ERROR, []
        return S_OK, []

    def _hold(self, done: Callable[[], bool]) -> None:
        """Hold a reply, the controller running meanwhile, until done() (asked under the lock)."""
        while True:
            with self.lock:
                self.advance()
                if done():
                    return
            time.sleep(HELD_POLL_S)

    def _wait(self, until: Callable[[], float]) -> bool:
        """Hold a reply until the controller's clock reaches until() (False: the motion was stopped)."""
        motion = self.motion

        def stopped() -> bool:
            return self.motion is not motion or bool(self.error)

        self._hold(lambda: stopped() or self._clock() >= until())
        with self.lock:
            return not stopped()

    def _hold_for_a_slot(self) -> None:
        """Mode 0x2**: the slvMove reply waits until the buffer has a free slot (the cycle frees one)."""

        def free() -> bool:
            sc = self.slave
            return sc is None or not sc.active or sc.family != rc.HELD or bool(sc.free)

        self._hold(free)

    def _refused_in_slave(self) -> tuple[int, list[Any]]:
        # refused, and as any error on the controller it ends slave mode
        self._fault(rc.REFUSED_IN_SLAVE)
        return rc.REFUSED_IN_SLAVE, []

    def _robot_execute(self, cmd: str, param: Any) -> tuple[int, list[Any]]:
        if cmd in REFUSED_IN_SLAVE_MODE and self.slave_mode:
            return self._refused_in_slave()
        if cmd == "TakeArm":
            self.arm_taken = True
            return S_OK, [0]
        if cmd == "GiveArm":
            self.arm_taken = False
            return S_OK, [0]
        if cmd == "Motor":
            on = bool(_first(param))
            if on and self.error:
                return rc.IN_ERROR, []
            self.motor = on
            if not on:
                self.motion = None
                self.servo.brake()
                self.target = self.servo.target
            return S_OK, [0]
        if cmd in ("HighCurJntEx", "CurJnt"):
            q = self.joints_deg()
            return S_OK, [
                Variant(VT_R8 | VT_ARRAY, [1000.0 * (time.monotonic() - self.t0), *q] if cmd == "HighCurJntEx" else q)
            ]
        if cmd == "slvRecvFormat":
            fmt = int(_first(param) or 0)
            if fmt not in (rc.RECV_POSE_J, rc.RECV_POSE_J | rc.RECV_TIME):
                return E_INVALIDARG, []
            self.recv_format = fmt
            return S_OK, []
        if cmd == "slvChangeMode":
            mode = int(_first(param) or 0)
            if mode == 0:
                self.slave = None
                return S_OK, []
            if self.motion is not None and self.motion.moving:
                return rc.MOVING, []
            if self.generation.refuse_mode(mode):
                return E_INVALIDARG, []
            if self._not_ready():
                return self._not_ready(), []
            self.servo.release()
            self.motion = None
            here = self.servo.motor[:]
            self.target = here
            self.slave = rc.SlaveCycle(mode, here, self.limits)
            return S_OK, []
        if cmd == "slvMove":
            if self.error:
                return rc.IN_ERROR, []
            sc = self.slave
            if sc is None or not sc.active:
                return rc.NOT_SLAVE, []
            vals = _floats(param)
            if len(vals) < 6:
                return E_INVALIDARG, []
            code = sc.offer([math.radians(d) for d in vals[:6]])
            if code == rc.NOT_SLAVE:
                return code, []
            joints = Variant(VT_R8 | VT_ARRAY, self.joints_deg())
            if self.recv_format & rc.RECV_TIME:
                return code, [[1000.0 * (time.monotonic() - self.t0), joints]]
            return code, [joints]
        return E_NOTIMPL, []


def _int(a: list, i: int) -> int:
    try:
        return int(a[i])
    except (IndexError, TypeError, ValueError):
        return -1


def _first(param: Any) -> Any:
    return param[0] if isinstance(param, list) and param else param


def _floats(param: Any) -> list[float]:
    if isinstance(param, list):
        return [float(v) for v in param if isinstance(v, (int, float))]
    return []


class Server:
    """Serves one Controller over a byte link (pty master fd or a TCP connection) or UDP."""

    def __init__(self, controller: Controller, crc: bool, faults: Faults | None = None, baud: int = 0) -> None:
        self.c = controller
        self.crc = crc
        self.faults = faults or Faults()
        self.baud = baud
        self.stop = threading.Event()
        self.requests = 0
        self.replies = 0
        self.resent = 0  # resends answered from the reply before
        self._last: tuple[int, int, list[Any]] | None = None  # (first try's serial, code, values)
        self.threads: list[threading.Thread] = []

    def serve_fd(self, read: Any, write: Any, close: Any) -> None:
        reader = FrameReader(self.crc)
        while not self.stop.is_set():
            try:
                data = read()
            except OSError:
                return
            if data is None:
                continue
            if data == b"":
                return
            for pkt in reader.feed(data):
                if not self._serve(pkt, reader.last_len, write, close):
                    return

    def _serve(self, pkt: Packet, in_len: int, write: Any, close: Any) -> bool:
        """Answer one request; False once the link is closed."""
        self.requests += 1
        n = self.requests
        if self.faults.close_after and n >= self.faults.close_after:
            self.faults.close_after = 0  # once: a reconnecting client finds the link again
            close()
            return False
        if self.faults.late_every and n % self.faults.late_every == 0:
            time.sleep(self.faults.late_s)
        if self.baud:  # a serial request has arrived whole only after its time on the line
            time.sleep(10.0 * in_len / self.baud)
        last = self._last
        if pkt.reserved and pkt.reserved != pkt.serial and last is not None and last[0] == pkt.reserved:
            # a resend (its reserved field is the first try's serial, as DENSO's client sends it):
            # the reply was lost, not the request; answered again, not done twice (assumed)
            code, ret = last[1], last[2]
            self.resent += 1
        else:
            code, ret = self.c.handle(pkt)
            self._last = (pkt.reserved or pkt.serial, code, ret)
        if self.faults.malformed_every and (n % self.faults.malformed_every) == 0 and ret:
            ret = ["not what the client asked for"]  # well framed, wrong content
        out = bytearray(Packet(serial=pkt.serial, code=code, args=ret, reserved=pkt.reserved).encode(self.crc))
        if self.faults.drop_every and n % self.faults.drop_every == 0:
            return True
        if self.faults.corrupt_every and n % self.faults.corrupt_every == 0:
            out[len(out) // 2] ^= 0x5A
        wait = self.faults.delay_s + (10.0 * len(out) / self.baud if self.baud else 0.0)
        if wait:
            time.sleep(wait)
        try:
            if self.faults.garbage_every and n % self.faults.garbage_every == 0:
                write(b"\x00\xff\x01\x07\x00\x00\x00noise")
            if self.faults.executing_first:
                write(Packet(serial=pkt.serial, code=0x900, args=[], reserved=pkt.reserved).encode(self.crc))
            write(bytes(out))
        except OSError:
            return False
        self.replies += 1
        return True

    # -- pseudo-terminal ---------------------------------------------------------------------
    def start_pty(self) -> str:
        """Open a pty, serve on its master; returns the slave device path for the client."""
        master, slave = os.openpty()
        tty.setraw(slave)
        path = os.ttyname(slave)
        self._pty = (master, slave)
        import select

        def read() -> bytes | None:
            r, _, _ = select.select([master], [], [], 0.05)
            return os.read(master, 65536) if r else None

        def close() -> None:
            os.close(master)

        t = threading.Thread(target=self.serve_fd, args=(read, lambda b: os.write(master, b), close), daemon=True)
        t.start()
        self.threads.append(t)
        return path

    # -- TCP ----------------------------------------------------------------------------------
    def start_tcp(self, host: str = "127.0.0.1", port: int = 5007) -> int:
        """Listen on host:port (0 = any free port); returns the port. One client at a time, like an RC8 slot."""
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind((host, port))
        srv.listen(1)
        srv.settimeout(0.1)
        self._sock = srv

        def accept_loop() -> None:
            while not self.stop.is_set():
                try:
                    conn, _ = srv.accept()
                except TimeoutError:
                    continue
                except OSError:
                    return
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                conn.settimeout(0.05)

                def read(c: socket.socket = conn) -> bytes | None:
                    try:
                        return c.recv(65536)
                    except TimeoutError:
                        return None

                self.serve_fd(read, conn.sendall, conn.close)
                conn.close()

        t = threading.Thread(target=accept_loop, daemon=True)
        t.start()
        self.threads.append(t)
        return int(srv.getsockname()[1])

    # -- UDP ----------------------------------------------------------------------------------
    def start_udp(self, host: str = "127.0.0.1", port: int = 5007) -> int:
        """Serve b-CAP over UDP, one packet a datagram (DENSO's slave-mode transport); returns the port."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((host, port))
        sock.settimeout(0.1)
        self._udp = sock

        def loop() -> None:
            while not self.stop.is_set():
                try:
                    data, peer = sock.recvfrom(65536)
                except TimeoutError:
                    continue
                except OSError:
                    return
                for pkt in FrameReader(False).feed(data):  # a datagram is one whole packet, or nothing
                    self._serve(pkt, len(data), lambda b, to=peer: sock.sendto(b, to), lambda: None)

        t = threading.Thread(target=loop, daemon=True)
        t.start()
        self.threads.append(t)
        return int(sock.getsockname()[1])

    def close(self) -> None:
        self.stop.set()
        for t in self.threads:
            t.join(timeout=2.0)
        for fd in getattr(self, "_pty", ()):
            try:
                os.close(fd)
            except OSError:
                pass
        if hasattr(self, "_sock"):
            self._sock.close()
        if hasattr(self, "_udp"):
            self._udp.close()


def add_arguments(ap: Any) -> None:
    """The options of `vs6577 emulator`."""
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument(
        "--pty", action="store_true", help="serve on a new pseudo-terminal (serial framing, CRC); prints its path"
    )
    g.add_argument("--tcp", metavar="HOST:PORT", help="serve b-CAP over TCP like an RC8 (port 5007 by default)")
    g.add_argument("--udp", metavar="HOST:PORT", help="serve b-CAP over UDP like an RC8 (port 5007 by default)")
    ap.add_argument("--baud", type=int, default=0, help="emulate a serial line of this speed (reply delay), e.g. 38400")
    ap.add_argument("--drop-every", type=int, default=0)
    ap.add_argument("--corrupt-every", type=int, default=0)
    ap.add_argument("--delay", type=float, default=0.0, help="extra reply delay (s)")
    ap.add_argument("--close-after", type=int, default=0)
    ap.add_argument("--garbage-every", type=int, default=0, help="line noise before every n-th reply")
    ap.add_argument(
        "--malformed-every",
        type=int,
        default=0,
        help="a well-framed reply with the wrong content for every n-th request",
    )
    ap.add_argument("--late-every", type=int, default=0, help="take up every n-th request late (a busy controller)")
    ap.add_argument("--late", type=float, default=0.0, help="how late (s), with --late-every")
    ap.add_argument(
        "--controller",
        choices=sorted(rc.GENERATIONS),
        default="rc8",
        help="the controller generation to behave as (default rc8; the VS-6577 often ships with an RC7M)",
    )
    ap.add_argument("--servo", metavar="FILE", help="servo YAML of the emulated arm (as the driver's servo_config)")


def serve(args: Any) -> int:
    """Serve until SIGINT (or SIGTERM, which the caller makes a KeyboardInterrupt); 2 for bad options."""
    if args.late_every < 0 or not (0.0 <= args.late <= 10.0):
        print(
            f"vs6577 emulator: --late-every must be >= 0 and --late in [0, 10] s, got {args.late_every} and "
            f"{args.late:g}",
            file=sys.stderr,
        )
        return 2
    servo = None
    if args.servo:
        from vs6577_driver.servo_params import ServoConfigError, load_servo_file

        try:
            servo = load_servo_file(args.servo)
        except ServoConfigError as exc:
            print(f"vs6577 emulator: {exc}", file=sys.stderr)
            return 2
    faults = Faults(
        args.drop_every,
        args.corrupt_every,
        args.delay,
        args.close_after,
        garbage_every=args.garbage_every,
        malformed_every=args.malformed_every,
        late_every=args.late_every,
        late_s=args.late,
    )
    ctrl = Controller(servo=servo, generation=rc.GENERATIONS[args.controller])
    # a controller runs its cycle in real time: where the OS allows it, so does the emulator, and a
    # CPU-bound process beside it cannot stall a cycle that the real one would run on time
    fifo(30)
    if args.pty:
        srv = Server(ctrl, crc=True, faults=faults, baud=args.baud)
        print(srv.start_pty(), flush=True)
    else:
        host, _, port = (args.tcp or args.udp).rpartition(":")
        srv = Server(ctrl, crc=False, faults=faults, baud=args.baud)
        start = srv.start_tcp if args.tcp else srv.start_udp
        print(f"{host or '127.0.0.1'}:{start(host or '127.0.0.1', int(port or 5007))}", flush=True)
    try:
        while True:
            time.sleep(0.5)
            ctrl.advance()
    except KeyboardInterrupt:
        pass
    finally:
        srv.close()
    return 0
