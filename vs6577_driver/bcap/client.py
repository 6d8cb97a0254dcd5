"""A b-CAP client: a serial device path or pyserial URL (serial framing with CRC), or a
controller's Ethernet port, `socket://host:5007` over TCP or `udp://host:5007` over UDP (no CRC).
Replies are matched by serial number; S_EXECUTING (0x900) keeps a call waiting; a missing or corrupt
reply is retried on serial links with a new serial number (the reserved field
carries the first attempt's, as Denso's client does). A failed HRESULT raises
BcapError naming the function and the code.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from .address import host_port
from .codec import (
    E_TIMEOUT,
    FUNCTION_NAMES,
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
    S_EXECUTING,
    VT_I4,
    VT_UI4,
    BcapError,
    FrameReader,
    Packet,
    Variant,
    failed,
    r8_array,
)


def is_ethernet(port: str) -> bool:
    """b-CAP on a controller's Ethernet port (TCP ``socket://`` or UDP ``udp://``, no CRC), as
    opposed to a serial line."""
    return str(port).startswith(("socket://", "udp://"))


def is_udp(port: str) -> bool:
    return str(port).startswith("udp://")


class SocketLink:
    """b-CAP on a controller's Ethernet port, with the read/write a pyserial port offers: TCP
    (``socket://host:port``) or UDP (``udp://``, one packet a datagram). A read takes what has
    arrived in one call: pyserial's own socket:// port reads a byte a call, two system calls and
    two hand-overs of the GIL each, and beside a busy executor a reply of ~90 bytes took tens of
    milliseconds to read."""

    in_waiting = 0

    def __init__(self, url: str, timeout: float) -> None:
        import socket

        udp = is_udp(url)
        address = host_port(url)
        if udp:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.connect(address)
        else:
            self.sock = socket.create_connection(address, timeout=max(timeout, 1.0))
            self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # a request goes at once
        self.stream = not udp
        self.sock.settimeout(timeout)

    def write(self, data: bytes) -> int:
        if self.stream:
            self.sock.sendall(data)
            return len(data)
        return self.sock.send(data)

    def read(self, n: int = 1) -> bytes:
        try:
            data = self.sock.recv(65536)
        except (TimeoutError, ConnectionRefusedError):  # nothing (yet), or (UDP) no one listening
            return b""
        if self.stream and not data:
            raise ConnectionResetError("the controller closed the b-CAP connection")
        return data

    def close(self) -> None:
        self.sock.close()


def open_link(
    port: str,
    baudrate: int = 38400,
    parity: str = "N",
    stopbits: float = 1,
    timeout: float = 0.02,
    exclusive: bool = True,
) -> Any:
    """A pyserial port for a device path or URL (socket:// and udp:// a SocketLink); exclusive locks
    a real device against a second user."""
    if is_ethernet(port):
        return SocketLink(port, timeout)
    import serial

    kw: dict[str, Any] = {
        "baudrate": baudrate,
        "parity": parity,
        "stopbits": stopbits,
        "bytesize": 8,
        "timeout": timeout,
    }
    if not port.startswith(("socket://", "loop://", "rfc2217://", "spy://")):
        kw["exclusive"] = exclusive
    return serial.serial_for_url(port, **kw)


def handle(h: int) -> Variant:
    """Send a handle back as the controller gave it: I4, or UI4 above 2^31."""
    return Variant(VT_UI4 if h >= 2**31 or h < 0 else VT_I4, h & 0xFFFFFFFF if h < 0 else h)


class BcapClient:
    def __init__(self, link: Any, crc: bool, timeout: float = 0.5, retries: int = 3, datagram: bool = False) -> None:
        self.link = link
        self.crc = crc
        # a serial line or UDP may lose a packet: a call is sent again (with the first try's serial
        # in the reserved field), as DENSO's client does; over TCP never (DENSO's sets 1 try)
        self.resend = crc or datagram
        self.timeout = timeout
        self.retries = max(1, retries)
        self.reader = FrameReader(crc)
        self._serial = 1
        self.retried = 0
        self.last_code = 0

    @classmethod
    def connect(
        cls,
        port: str,
        baudrate: int = 38400,
        parity: str = "N",
        stopbits: float = 1,
        timeout: float = 0.5,
        retries: int = 3,
    ) -> BcapClient:
        link = open_link(port, baudrate, parity, stopbits)
        return cls(link, crc=not is_ethernet(port), timeout=timeout, retries=retries, datagram=is_udp(port))

    def close(self) -> None:
        try:
            self.link.close()
        except Exception:
            pass

    def _next(self) -> int:
        s = self._serial
        self._serial = 1 if self._serial >= 0xFFFF else self._serial + 1
        return s

    def call(self, fid: int, *args: Any) -> list[Any]:
        name = FUNCTION_NAMES.get(fid, f"function {fid}")
        first = self._serial
        attempts = self.retries if self.resend else 1
        for attempt in range(attempts):
            serial_no = self._next()
            pkt = Packet(serial=serial_no, code=fid, args=list(args), reserved=first if self.resend else 0)
            self.link.write(pkt.encode(self.crc))
            deadline = time.monotonic() + self.timeout
            while time.monotonic() < deadline:
                data = self.link.read(max(1, getattr(self.link, "in_waiting", 0) or 1))
                if not data:
                    continue
                for reply in self.reader.feed(data):
                    if reply.serial != serial_no:
                        continue  # a late reply to an earlier attempt
                    if reply.code == S_EXECUTING:
                        deadline = time.monotonic() + self.timeout
                        continue
                    if failed(reply.code):
                        raise BcapError(name, reply.code)
                    self.last_code = reply.code  # a success code may say more than S_OK (a full buffer)
                    return reply.args
            if attempt + 1 < attempts:
                self.retried += 1
        raise BcapError(name, E_TIMEOUT, f"no valid reply within {self.timeout:g} s after {attempts} attempt(s)")

    # -- the functions the driver uses --------------------------------------------------------
    def service_start(self, option: str = "") -> None:
        self.call(ID_SERVICE_START, option)

    def service_stop(self) -> None:
        self.call(ID_SERVICE_STOP)

    def controller_connect(
        self, name: str = "", provider: str = "CaoProv.DENSO.VRC", machine: str = "localhost", option: str = ""
    ) -> int:
        return int(self.call(ID_CONTROLLER_CONNECT, name, provider, machine, option)[0])

    def controller_disconnect(self, h: int) -> None:
        self.call(ID_CONTROLLER_DISCONNECT, handle(h))

    def controller_get_robot(self, h: int, name: str = "Robot", option: str = "") -> int:
        return int(self.call(ID_CONTROLLER_GETROBOT, handle(h), name, option)[0])

    def controller_get_variable(self, h: int, name: str, option: str = "") -> int:
        return int(self.call(ID_CONTROLLER_GETVARIABLE, handle(h), name, option)[0])

    def controller_execute(self, h: int, command: str, param: Any = None) -> Any:
        r = self.call(ID_CONTROLLER_EXECUTE, handle(h), command, param)
        return r[0] if r else None

    def robot_execute(self, h: int, command: str, param: Any = None) -> Any:
        r = self.call(ID_ROBOT_EXECUTE, handle(h), command, param)
        return r[0] if r else None

    def robot_get_variable(self, h: int, name: str, option: str = "") -> int:
        return int(self.call(ID_ROBOT_GETVARIABLE, handle(h), name, option)[0])

    def robot_move(self, h: int, comp: int, pose: Any, option: str = "") -> None:
        self.call(ID_ROBOT_MOVE, handle(h), comp, pose, option)

    def robot_halt(self, h: int, option: str = "") -> None:
        self.call(ID_ROBOT_HALT, handle(h), option)

    def robot_release(self, h: int) -> None:
        self.call(ID_ROBOT_RELEASE, handle(h))

    def variable_get_value(self, h: int) -> Any:
        return self.call(ID_VARIABLE_GETVALUE, handle(h))[0]

    def variable_put_value(self, h: int, value: Any) -> None:
        self.call(ID_VARIABLE_PUTVALUE, handle(h), value)

    def variable_release(self, h: int) -> None:
        self.call(ID_VARIABLE_RELEASE, handle(h))

    def slv_move(self, h: int, joints_deg: Sequence[float]) -> list[float]:
        """One slave-mode set-point (degrees, padded to J1..J8); returns the pose the controller reports."""
        vals = list(joints_deg) + [0.0] * (8 - len(joints_deg))
        return list(self.robot_execute(h, "slvMove", r8_array(vals[:8])))
