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
replies, take up every n-th request late (a busy controller), close the link after n requests,
block a joint (``--stall``); ``baud`` makes replies take a serial line's time.
"""

from __future__ import annotations

import gc
import os
import socket
import struct
import sys
import threading
import time
import tty
from dataclasses import dataclass
from typing import Any

from vs6577_driver.realtime import fifo

from . import rc
from .address import LOCAL, host_port
from .codec import (
    FrameReader,
    Packet,
)
from .controller import Controller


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


# SCHED_FIFO priority of `vs6577 emulator`'s process: a controller's cycle does not wait for the
# machines beside it
EMULATOR_PRIORITY = 30
# Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS; Python's socket module does not name it): the kernel
# stamps each packet's arrival, so the emulator knows how long a request waited for it to read
SO_TIMESTAMPNS = 35
_TIMESPEC = struct.Struct("@qq")


def stamp_arrivals(sock: socket.socket) -> None:
    """Ask the kernel to stamp each arrival on sock (Linux); elsewhere ``receive`` finds no stamp."""
    if sys.platform.startswith("linux"):
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        except OSError:
            pass


def receive(sock: socket.socket) -> tuple[bytes, Any, float | None]:
    """recvfrom, with the kernel's arrival stamp (CLOCK_REALTIME, s) where ``stamp_arrivals``."""
    data, anc, _, peer = sock.recvmsg(65536, socket.CMSG_SPACE(_TIMESPEC.size))
    for level, kind, raw in anc:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(raw) >= _TIMESPEC.size:
            sec, nsec = _TIMESPEC.unpack_from(raw)
            return data, peer, sec + 1e-9 * nsec
    return data, peer, None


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
        self.arrived_s: float | None = None  # the kernel's stamp of the last request read (TCP, UDP)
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
            waited_s = time.time() - self.arrived_s if self.arrived_s is not None else 0.0
            code, ret = self.c.handle(pkt, max(0.0, waited_s))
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

        self._start(self.serve_fd, read, lambda b: os.write(master, b), close)
        return path

    # -- TCP ----------------------------------------------------------------------------------
    def start_tcp(self, host: str = LOCAL, port: int = rc.PORT) -> int:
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
                stamp_arrivals(conn)

                def read(c: socket.socket = conn) -> bytes | None:
                    try:
                        data, _, self.arrived_s = receive(c)  # a TCP stamp is its last segment's
                        return data
                    except TimeoutError:
                        return None

                self.serve_fd(read, conn.sendall, conn.close)
                conn.close()

        self._start(accept_loop)
        return int(srv.getsockname()[1])

    # -- UDP ----------------------------------------------------------------------------------
    def start_udp(self, host: str = LOCAL, port: int = rc.PORT) -> int:
        """Serve b-CAP over UDP, one packet a datagram (DENSO's slave-mode transport); returns the port."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((host, port))
        sock.settimeout(0.1)
        stamp_arrivals(sock)
        self._udp = sock

        def loop() -> None:
            while not self.stop.is_set():
                try:
                    data, peer, self.arrived_s = receive(sock)
                except TimeoutError:
                    continue
                except OSError:
                    return
                for pkt in FrameReader(False).feed(data):  # a datagram is one whole packet, or nothing
                    self._serve(pkt, len(data), lambda b, to=peer: sock.sendto(b, to), lambda: None)

        self._start(loop)
        return int(sock.getsockname()[1])

    def _start(self, target: Any, *args: Any) -> None:
        """A serving thread; it has the scheduling of the thread that starts it (`vs6577 emulator`
        raises its process to EMULATOR_PRIORITY first)."""
        t = threading.Thread(target=target, args=args, daemon=True)
        t.start()
        self.threads.append(t)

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
    ap.add_argument(
        "--stall",
        nargs=2,
        metavar=("JOINT", "AFTER_S"),
        help="test fault: joint JOINT (1-6) blocks where it is AFTER_S seconds after the motors went on",
    )


def freeze_heap() -> None:
    """What start-up built lives for the whole run: keep it out of the garbage collector's full
    scans, which stalled the emulator's cycle for 14-21 ms now and then (a controller's cycle does
    not pause; docs/benchmarks.md, "The emulator's cycle")."""
    gc.collect()
    gc.freeze()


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
    stall = None
    if args.stall:
        try:
            joint, after = int(args.stall[0]), float(args.stall[1])
        except ValueError:
            joint, after = 0, -1.0
        if not (1 <= joint <= 6 and 0.0 <= after <= 3600.0):
            print(f"vs6577 emulator: --stall takes a joint 1-6 and seconds >= 0, got {args.stall}", file=sys.stderr)
            return 2
        stall = (joint - 1, after)
    if args.tcp or args.udp:
        try:
            host, port = host_port(args.tcp or args.udp, server=True)
        except ValueError as exc:
            print(f"vs6577 emulator: --{'tcp' if args.tcp else 'udp'} {exc}", file=sys.stderr)
            return 2
    ctrl = Controller(servo=servo, generation=rc.GENERATIONS[args.controller], stall=stall)
    # a controller runs its cycle in real time: where the OS allows it, so does the emulator, and a
    # CPU-bound process beside it cannot stall a cycle that the real one would run on time
    fifo(EMULATOR_PRIORITY)
    if args.pty:
        srv = Server(ctrl, crc=True, faults=faults, baud=args.baud)
        print(srv.start_pty(), flush=True)
    else:
        srv = Server(ctrl, crc=False, faults=faults, baud=args.baud)
        start = srv.start_tcp if args.tcp else srv.start_udp
        try:
            print(f"{host}:{start(host, port)}", flush=True)
        except OSError as exc:
            print(f"vs6577 emulator: cannot serve on {host}:{port}: {exc}", file=sys.stderr)
            return 2
    ctrl.on_note = lambda text: print(f"vs6577 emulator: {text}", file=sys.stderr, flush=True)
    freeze_heap()
    try:
        while True:
            time.sleep(0.5)
            ctrl.advance()
    except KeyboardInterrupt:
        pass
    finally:
        srv.close()
        print(f"vs6577 emulator: {ctrl.held_off.summary()}", file=sys.stderr, flush=True)
        print(f"vs6577 emulator: {ctrl.late_starts.summary()}", file=sys.stderr, flush=True)
    return 0
