"""Forward MAVLink between the autopilot's link and ground stations while the companion flies.

What ``--forward URL`` (repeatable) does, the way MAVProxy's ``--out`` and mavlink-router do: every chunk of
bytes read from the autopilot goes, as it came, to each ground station; what the ground stations send goes to
the autopilot **after a filter** (:func:`gcs_verdict`), because the companion is flying the vehicle.

* ``udpout:HOST:PORT`` sends to HOST:PORT (QGroundControl listens on 14550) from a port the OS picks; the
  ground station's replies come back to that port.
* ``udpin:HOST:PORT`` listens on HOST:PORT and answers the last address a valid frame came from.

Nothing here waits: sockets are non-blocking, a datagram that does not fit the socket's buffer is dropped
and counted (UDP may lose it anyway), and :meth:`Forwarder.from_gcs` reads only what is already waiting, so a
slow or absent ground station cannot block the companion. The companion queues what it reads
(:meth:`Forwarder.queue`, a list append) and flushes it (:meth:`Forwarder.flush`) after its control tick has
sent the setpoint: a send to a ground station on the same machine wakes that process, which on a busy machine
can take the CPU for a while, and that must come after the setpoint, not before it
(benchmarks/bench_companion.py measures both).

The filter (:data:`GCS_MESSAGES`, :data:`GCS_COMMANDS`) passes what lets a pilot watch and take over, and
drops what would fight the companion or starve it: setpoints and manual control (they would mix with the
companion's, and in lockstep a setpoint advances simulated time), stream-rate requests (the ground station
shares the companion's link: REQUEST_DATA_STREAM or SET_MESSAGE_INTERVAL would change the rates the
estimator depends on), parameter writes (GUID_OPTIONS or the hover thrust changed under the controller),
TIMESYNC (its replies would reach the companion's clock estimator), arming and take-off (the companion owns
the flight sequence), and anything not listed. Mode changes, LAND, RTL, flight termination and disarming pass:
they are how a pilot takes the vehicle back, and the companion then hands back or lands (its failsafe).
"""

from __future__ import annotations

import socket
import struct
from collections import Counter
from dataclasses import dataclass

from flightctl.mavlink.wire import FRAME, GARBAGE, crc_extras, scan

__all__ = ["Forwarder", "ForwardError", "ForwardTarget", "parse_forward_url", "gcs_verdict", "GCS_MESSAGES",
           "GCS_COMMANDS"]

#: Messages from a ground station passed to the autopilot (message id -> name); COMMAND_LONG / COMMAND_INT
#: pass only for the commands of :data:`GCS_COMMANDS`.
GCS_MESSAGES = {
    0: "HEARTBEAT",                  # the ground station's presence (the autopilot's GCS-loss failsafe)
    2: "SYSTEM_TIME",
    4: "PING",
    11: "SET_MODE",                  # a pilot's mode change: the companion hands back
    20: "PARAM_REQUEST_READ",        # reading parameters (a full list is a burst on a slow link)
    21: "PARAM_REQUEST_LIST",
    40: "MISSION_REQUEST",           # mission download (read only)
    43: "MISSION_REQUEST_LIST",
    47: "MISSION_ACK",
    51: "MISSION_REQUEST_INT",
    75: "COMMAND_INT",
    76: "COMMAND_LONG",
}
#: Commands (MAV_CMD) from a ground station passed to the autopilot: name, and whether only param1 == 0 passes.
GCS_COMMANDS = {
    20: ("NAV_RETURN_TO_LAUNCH", False),
    21: ("NAV_LAND", False),
    176: ("DO_SET_MODE", False),
    185: ("DO_FLIGHTTERMINATION", False),
    400: ("COMPONENT_ARM_DISARM", True),     # disarm only: arming belongs to the companion's sequence
    510: ("GET_MESSAGE_INTERVAL", False),
    512: ("REQUEST_MESSAGE", False),
    519: ("REQUEST_PROTOCOL_VERSION", False),
    520: ("REQUEST_AUTOPILOT_CAPABILITIES", False),
}
#: names of the messages a ground station commonly sends that are dropped (for the counters; others by id)
_DROPPED_NAMES = {23: "PARAM_SET", 66: "REQUEST_DATA_STREAM", 69: "MANUAL_CONTROL", 70: "RC_CHANNELS_OVERRIDE",
                  82: "SET_ATTITUDE_TARGET", 84: "SET_POSITION_TARGET_LOCAL_NED",
                  86: "SET_POSITION_TARGET_GLOBAL_INT", 109: "RADIO_STATUS", 110: "FILE_TRANSFER_PROTOCOL",
                  111: "TIMESYNC", 139: "SET_ACTUATOR_CONTROL_TARGET"}
_COMMAND_LONG, _COMMAND_INT = 76, 75
_CMD_LONG = struct.Struct("<7fH")     # param1..7, command
_CMD_INT = struct.Struct("<4fiifH")   # param1..4, x, y, z, command


class ForwardError(RuntimeError):
    """A forward URL is malformed or its socket cannot be opened."""


@dataclass(frozen=True)
class ForwardTarget:
    """One output: 'udpout' (send to host:port) or 'udpin' (listen on host:port)."""

    kind: str
    host: str
    port: int


def parse_forward_url(url: str) -> ForwardTarget:
    """``udpout:HOST:PORT`` or ``udpin:HOST:PORT`` (also ``udpout://HOST:PORT``, ``udpin://HOST:PORT``)."""
    text = url.strip().replace("://", ":", 1)
    kind, _, rest = text.partition(":")
    host, sep, port = rest.rpartition(":")
    if kind not in ("udpout", "udpin") or not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ForwardError(f"bad forward URL {url!r}: expected udpout:HOST:PORT or udpin:HOST:PORT")
    return ForwardTarget(kind, host, int(port))


def gcs_verdict(msgid: int, payload: bytes) -> str | None:
    """None when a ground station's message may go to the autopilot while the companion flies, else its name
    (the reason it is dropped). ``payload``: the frame's payload (MAVLink 2 may have trimmed trailing zeros)."""
    name = GCS_MESSAGES.get(msgid)
    if name is None:
        return _DROPPED_NAMES.get(msgid, f"message {msgid}")
    if msgid not in (_COMMAND_LONG, _COMMAND_INT):
        return None
    layout = _CMD_LONG if msgid == _COMMAND_LONG else _CMD_INT
    fields = layout.unpack_from(bytes(payload[:layout.size]).ljust(layout.size, b"\0"))
    command, param1 = fields[-1], fields[0]
    allowed = GCS_COMMANDS.get(command)
    if allowed is None:
        return f"command {command}"
    if allowed[1] and param1 != 0.0:
        return "arming"
    return None


class _Output:
    __slots__ = ("target", "sock", "peer")

    def __init__(self, target: ForwardTarget, sock: socket.socket, peer) -> None:
        self.target, self.sock, self.peer = target, sock, peer


class Forwarder:
    """The ground-station side of ``--forward`` (module docstring).

    Parameters
    ----------
    urls : sequence of str
        ``udpout:HOST:PORT`` / ``udpin:HOST:PORT``.

    Attributes
    ----------
    to_gcs_datagrams, to_gcs_dropped : int
        Datagrams sent to the ground stations; dropped because a socket buffer was full or unreachable.
    from_gcs_frames : int
        Frames from the ground stations passed to the autopilot.
    blocked : Counter
        Frames from the ground stations dropped by the filter, by name.
    garbage_bytes : int
        Bytes from the ground stations outside any valid frame.
    """

    def __init__(self, urls) -> None:
        self.outputs: list[_Output] = []
        self._crcs = crc_extras()
        self.to_gcs_datagrams = self.to_gcs_dropped = self.from_gcs_frames = self.garbage_bytes = 0
        self.blocked: Counter = Counter()
        self._queue: list[bytes] = []
        try:
            for url in urls:
                t = parse_forward_url(url)
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self.outputs.append(_Output(t, sock, (t.host, t.port) if t.kind == "udpout" else None))
                try:
                    sock.bind(("", 0) if t.kind == "udpout" else (t.host, t.port))
                except OSError as exc:
                    raise ForwardError(f"cannot open forward {url!r}: {exc}") from None
                sock.setblocking(False)
        except ForwardError:
            self.close()
            raise

    @property
    def local_ports(self) -> list[int]:
        """The local UDP port of each output (udpout: where the ground station's replies arrive)."""
        return [o.sock.getsockname()[1] for o in self.outputs]

    #: queued datagrams that make :meth:`queue` flush by itself (a long wait with no control tick)
    MAX_QUEUED = 256

    def queue(self, data: bytes) -> None:
        """Keep bytes read from the autopilot for the next :meth:`flush` (sent at once past MAX_QUEUED)."""
        q = self._queue
        q.append(data)
        if len(q) >= self.MAX_QUEUED:
            self._send_queued()

    def flush(self) -> list[bytes]:
        """Send what :meth:`queue` kept to the ground stations, then return what they sent that may go to the
        autopilot (:meth:`from_gcs`)."""
        if self._queue:
            self._send_queued()
        return self.from_gcs()

    def _send_queued(self) -> None:
        q, self._queue = self._queue, []
        for data in q:
            self.to_gcs(data)

    def to_gcs(self, data: bytes) -> None:
        """Send bytes read from the autopilot to every ground station (never waits; a full buffer drops)."""
        for o in self.outputs:
            if o.peer is None:
                continue
            try:
                o.sock.sendto(data, o.peer)
                self.to_gcs_datagrams += 1
            except OSError:            # buffer full, ICMP unreachable (no ground station yet): lost, as UDP may
                self.to_gcs_dropped += 1

    def from_gcs(self, max_datagrams: int = 16) -> list[bytes]:
        """What the ground stations sent since the last call that may go to the autopilot: one bytes object of
        whole frames per datagram that held any (at most ``max_datagrams`` per output per call)."""
        out = []
        for o in self.outputs:
            for _ in range(max_datagrams):
                try:
                    data, addr = o.sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:        # e.g. ICMP port unreachable from an earlier send
                    continue
                passed, valid = self._filter(data)
                if valid and o.target.kind == "udpin":
                    o.peer = addr      # answer the ground station that talks to us
                if passed:
                    out.append(passed)
        return out

    def _filter(self, data: bytes) -> tuple[bytes, bool]:
        """(the frames of a datagram that pass :func:`gcs_verdict`, joined; whether any frame was valid).

        Framed by :func:`flightctl.mavlink.wire.scan`, the one framer: bytes before a start marker are garbage;
        a marker that does not begin a whole frame with a good CRC is one garbage byte, and the search goes on
        from the next byte (a false marker must not swallow a real frame behind it)."""
        keep = []
        valid = False
        i, n = 0, len(data)
        crcs = self._crcs
        while i < n:
            what, size, msgid, _, hlen = scan(data, i, n, crcs)
            if what == GARBAGE:
                self.garbage_bytes += size
                i += size
                continue
            if what != FRAME:
                self.garbage_bytes += 1
                i += 1
                continue
            valid = True
            why = gcs_verdict(msgid, data[i + hlen:i + hlen + data[i + 1]])
            if why is None:
                keep.append(data[i:i + size])
                self.from_gcs_frames += 1
            else:
                self.blocked[why] += 1
            i += size
        return b"".join(keep), valid

    def stats(self) -> dict:
        """The counters as a JSON-ready dict."""
        return {"outputs": [f"{o.target.kind}:{o.target.host}:{o.target.port}" for o in self.outputs],
                "to_gcs_datagrams": self.to_gcs_datagrams, "to_gcs_dropped": self.to_gcs_dropped,
                "from_gcs_frames": self.from_gcs_frames, "blocked": dict(self.blocked),
                "garbage_bytes": self.garbage_bytes}

    def close(self) -> None:
        """Close every socket (idempotent)."""
        for o in self.outputs:
            o.sock.close()
