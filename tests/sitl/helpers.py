"""Shared helpers of the sitl tests: an in-memory pymavlink client, a loopback UDP client, a server thread."""

from __future__ import annotations

import contextlib
import hashlib
import socket
import threading
import time
from types import SimpleNamespace

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightctl.config import load_config, with_overrides

KEY = hashlib.sha256(b"sitl test passphrase").digest()
NULL_SETPOINT_MASK = 0xC7  # attitude, rates and thrust ignored: advances lockstep, applies nothing


def config(*overrides: str):
    """The project's params with ``dotted.key=value`` overrides."""
    cfg = load_config()
    return with_overrides(cfg, list(overrides)) if overrides else cfg


class Outbox:
    """pymavlink 'file' that collects packed frames."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, b) -> None:
        self.frames.append(bytes(b))

    def take(self) -> bytes:
        out = b"".join(self.frames)
        self.frames.clear()
        return out


class MavPeer:
    """A client-side MAVLink 2 encoder/decoder working on bytes (no sockets)."""

    def __init__(self, sysid: int = 255, compid: int = 190, signing_key: bytes | None = None,
                 link_id: int = 1) -> None:
        self.out = Outbox()
        self.mav = mavlink.MAVLink(self.out, sysid, compid)
        if signing_key is not None:
            mavutil.mavfile.setup_signing(SimpleNamespace(mav=self.mav), signing_key, sign_outgoing=True,
                                          link_id=link_id)
        self.rx = mavlink.MAVLink(None, sysid, compid)

    def take(self) -> bytes:
        """Bytes of everything encoded since the last call."""
        return self.out.take()

    def decode(self, datagrams) -> list:
        """Messages in a list of datagrams (raises on invalid input: the vehicle must send valid frames)."""
        msgs = []
        for d in datagrams:
            msgs.extend(self.rx.parse_buffer(d) or [])
        return msgs


def wait_until(pred, timeout_s: float, step_s: float = 0.01) -> bool:
    """Poll ``pred`` until true or ``timeout_s`` wall seconds passed."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step_s)
    return bool(pred())


class UdpClient(MavPeer):
    """A pymavlink client on a loopback UDP socket; learns the vehicle's address from its datagrams."""

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.server_addr = None
        self.datagrams: list[bytes] = []
        self.messages: list = []

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def close(self) -> None:
        self.sock.close()

    def send(self, data: bytes | None = None, addr=None) -> None:
        """Send ``data`` (default: the encoded frames) to the vehicle."""
        data = self.take() if data is None else data
        self.sock.sendto(data, addr or self.server_addr)

    def pump(self, timeout_s: float) -> list:
        """Receive for up to ``timeout_s`` (returns after the first datagram batch); new messages."""
        self.sock.settimeout(timeout_s)
        new = []
        try:
            data, addr = self.sock.recvfrom(65535)
        except socket.timeout:
            return new
        self.sock.settimeout(0)
        while True:
            self.server_addr = addr
            self.datagrams.append(data)
            new.extend(self.rx.parse_buffer(data) or [])
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, socket.timeout):
                break
        self.messages.extend(new)
        return new

    def wait(self, pred, timeout_s: float):
        """First message (received from now on) satisfying ``pred``, or None after ``timeout_s``."""
        end = time.monotonic() + timeout_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return None
            for m in self.pump(min(left, 0.2)):
                if pred(m):
                    return m

    def wait_type(self, name: str, timeout_s: float, pred=lambda m: True):
        return self.wait(lambda m: m.get_type() == name and pred(m), timeout_s)

    def command(self, command: int, *params: float, timeout_s: float = 3.0, target=(1, 1)):
        """Send a COMMAND_LONG and return its COMMAND_ACK (None on timeout)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(target[0], target[1], command, 0, *p)
        self.send()
        return self.wait_type("COMMAND_ACK", timeout_s, lambda m: m.command == command)


@contextlib.contextmanager
def sitl_server(cfg, client_port: int, **kw):
    """A SitlServer on loopback with one UDP link to ``client_port``, run in a thread; stopped and joined after."""
    from sitl.server import SitlServer, UdpLinkSpec

    kw.setdefault("stats_interval_s", 0.0)
    srv = SitlServer(cfg, udp_links=[UdpLinkSpec("test", "127.0.0.1", client_port, 0, "onboard")], **kw).open()
    errors = []

    def target() -> None:
        try:
            srv.run()
        except BaseException as exc:  # surfaced in the test thread below
            errors.append(exc)
            raise

    th = threading.Thread(target=target, name="sitl-server", daemon=True)
    th.start()
    try:
        yield srv
    finally:
        srv.request_stop()
        th.join(15.0)
        assert not th.is_alive(), "the SITL server thread did not stop"
        assert not errors, f"the SITL server raised: {errors!r}"


def lockstep_run(client: UdpClient, respond, max_periods: int, timeout_s: float = 5.0) -> int:
    """Drive a lockstep server: after every period marker (TIMESYNC tc1 = 0, the last message of a period's
    output, starting with t = 0) send ``respond(k)`` (bytes; None stops and leaves the marker pending for the
    next call). Returns the periods answered."""
    k = 0
    while k < max_periods:
        if not getattr(client, "marker_pending", False):
            new = client.pump(timeout_s)
            if not new:
                raise AssertionError(f"lockstep stalled after {k} periods")
            last = new[-1]
            if not (last.get_type() == "TIMESYNC" and last.tc1 == 0):
                continue
        client.marker_pending = True
        data = respond(k)
        if data is None:
            break
        client.send(data)
        client.marker_pending = False
        k += 1
    return k
