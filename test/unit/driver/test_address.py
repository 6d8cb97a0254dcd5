"""A controller's Ethernet address as the driver, the probe and the emulator read it."""

from __future__ import annotations

import pytest

from vs6577_driver.bcap.address import host_port
from vs6577_driver.nodes.serial_link import LinkSettings, settings_error
from vs6577_kinematics.model import VS6577


def test_an_address_gives_its_host_and_port_and_b_caps_port_when_none_is_given():
    assert host_port("socket://192.168.0.1:5008") == ("192.168.0.1", 5008)
    assert host_port("udp://robot.lab") == ("robot.lab", 5007)
    assert host_port("10.0.0.2:1") == ("10.0.0.2", 1)
    # a server may leave out the host (this machine) and ask for any free port
    assert host_port(":0", server=True) == ("127.0.0.1", 0)
    assert host_port("0.0.0.0", server=True) == ("0.0.0.0", 5007)


@pytest.mark.parametrize(
    ("text", "server", "fragment"),
    [
        ("socket://10.0.0.2:0", False, "the port must be a number 1 to 65535 (b-CAP's is 5007), got '0'"),
        ("socket://10.0.0.2:65536", False, "got '65536'"),
        ("udp://10.0.0.2:-1", False, "got '-1'"),
        ("socket://10.0.0.2:x", False, "got 'x'"),
        ("socket://:5007", False, "names no host: give HOST[:PORT], such as 192.168.0.1:5007"),
        ("127.0.0.1:70000", True, "the port must be a number 0 to 65535"),
    ],
)
def test_a_bad_address_says_what_is_wrong(text, server, fragment):
    with pytest.raises(ValueError) as exc:
        host_port(text, server=server)
    assert fragment in str(exc.value) and repr(text) in str(exc.value)


def test_the_driver_refuses_a_port_it_could_never_connect_to():
    def settings(port: str) -> LinkSettings:
        return LinkSettings(
            port=port, baud=38400, parity="N", stopbits=1, link_timeout_s=0.0, retries=3, velocity_scale=0.9,
            reconnect_s=1.0, controller="rc8", via_period_s=0.0, model=VS6577,
        )  # fmt: skip

    why = settings_error(settings("udp://10.0.0.2:99999"))
    assert why is not None and why.startswith("port 'udp://10.0.0.2:99999': the port must be a number 1 to 65535")
    assert settings_error(settings("socket://10.0.0.2:5007")) is None
    assert settings_error(settings("socket://10.0.0.2")) is None
