"""Connection URL parsing and a loopback round trip through Link (127.0.0.1 only)."""

from __future__ import annotations

import socket
import time

import pytest

from flightctl.io.link import Link, LinkError, parse_url


@pytest.mark.parametrize("url,device,kind,baud", [
    ("udpin:0.0.0.0:14540", "udpin:0.0.0.0:14540", "udpin", 0),
    ("udpout:127.0.0.1:14580", "udpout:127.0.0.1:14580", "udpout", 0),
    ("tcp:127.0.0.1:5760", "tcp:127.0.0.1:5760", "tcp", 0),
    ("udpin://0.0.0.0:14540", "udpin:0.0.0.0:14540", "udpin", 0),
    ("udpout://10.0.0.2:14550", "udpout:10.0.0.2:14550", "udpout", 0),
    ("udp://:14540", "udpin:0.0.0.0:14540", "udpin", 0),
    ("udpout://:14540", None, None, None),
    ("/dev/ttyACM0,921600", "/dev/ttyACM0", "serial", 921600),
    ("/dev/ttyUSB0", "/dev/ttyUSB0", "serial", 57600),
    ("serial:///dev/ttyACM0:921600", "/dev/ttyACM0", "serial", 921600),
])
def test_parse_url(url, device, kind, baud):
    if device is None:
        with pytest.raises(LinkError):
            parse_url(url)
        return
    spec = parse_url(url)
    assert (spec.device, spec.kind, spec.baud) == (device, kind, baud)


@pytest.mark.parametrize("bad", ["", "carrier-pigeon:1", "udpin:localhost", "udpout:host:99999", "/dev/ttyS0,fast"])
def test_bad_urls_name_the_problem(bad):
    with pytest.raises(LinkError) as info:
        parse_url(bad)
    assert repr(bad.strip()) in str(info.value) or "empty" in str(info.value)


def test_missing_serial_device_is_a_clear_error():
    with pytest.raises(LinkError, match="does not exist"):
        Link("/dev/flightctl-no-such-port,57600")


def test_udpin_round_trip_on_loopback():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    link = Link(f"udpin:127.0.0.1:{port}")
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        peer.settimeout(1.0)
        peer.sendto(b"\xfd hello", ("127.0.0.1", port))
        got = b""
        deadline = time.monotonic() + 2.0
        while not got and time.monotonic() < deadline:
            got = link.recv()
            if not got:
                time.sleep(0.01)
        assert got == b"\xfd hello"
        link.send(b"lost")                     # no valid frame heard yet: nobody to answer
        link.accept_peer()                     # the owner's codec found a valid frame in it
        link.send(b"reply")
        assert peer.recvfrom(100)[0] == b"reply"
    finally:
        peer.close()
        link.close()


def test_udpin_port_0_listens_on_a_port_the_os_picks_and_names_it():
    """The bundled SITL's link: no window between choosing a free port and binding it."""
    link = Link("udpin:127.0.0.1:0")
    try:
        port = link.local_port
        assert 0 < port < 65536 and link.spec.device == f"udpin:127.0.0.1:{port}"
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            tx.sendto(b"\xfd\x00", ("127.0.0.1", port))
            deadline = time.monotonic() + 2.0
            got = b""
            while not got and time.monotonic() < deadline:
                got = link.recv()
                time.sleep(0.01)
        assert got == b"\xfd\x00"
    finally:
        link.close()
    for bad in ("udpout:127.0.0.1:0", "tcp:127.0.0.1:0", "udpout://127.0.0.1:0"):
        with pytest.raises(LinkError):
            parse_url(bad)
