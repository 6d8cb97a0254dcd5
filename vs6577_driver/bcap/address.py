"""Where a controller's Ethernet port is: ``socket://HOST[:PORT]`` (TCP) or ``udp://HOST[:PORT]``,
or for the emulator's ``--tcp`` / ``--udp`` just ``[HOST]:PORT``; b-CAP's port when none is given."""

from __future__ import annotations

from .rc import PORT

LOCAL = "127.0.0.1"


def host_port(text: str, server: bool = False) -> tuple[str, int]:
    """(host, port) of ``[scheme://]HOST[:PORT]``; ValueError saying what is wrong. A ``server``
    may leave out the host (this machine) and take port 0 (any free port)."""
    rest = text.split("://", 1)[1] if "://" in text else text
    host, colon, port = rest.rpartition(":")
    if not colon:
        host, port = rest, ""
    low = 0 if server else 1
    if not host and not server:
        raise ValueError(f"{text!r} names no host: give HOST[:PORT], such as 192.168.0.1:{PORT}")
    if port and not (port.isdigit() and low <= int(port) <= 65535):
        raise ValueError(f"{text!r}: the port must be a number {low} to 65535 (b-CAP's is {PORT}), got {port!r}")
    return host or LOCAL, int(port) if port else PORT
