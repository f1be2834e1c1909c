"""Replay links: a recorded log standing in for the autopilot's MAVLink link, with its own clock.

The companion (:class:`flightctl.companion.Companion`) runs unchanged on top of these: it calls
``wait(timeout_s)`` where a live link would block in ``select``, then ``recv()`` (bytes of one packet);
or, for logs that are not MAVLink, ``wait_events(timeout_s)`` (the wait, then the decoded samples and
events whose time has come). What it sends is captured (and, for a lockstep recording, compared with what the live companion sent), never
transmitted. The clock (:class:`ReplayClock`) only moves when the link says so, so a replay reads no
wall clock and runs as fast as the machine allows.

Three schedules:

* :class:`LockstepReplayLink`, for a ``.tlog`` that ``flightctl`` recorded against a lockstep
  simulator. The live companion's control ticks were triggered by the simulator's end-of-period
  markers, not by time, so the replay is driven by order: every received packet up to the next packet
  the companion sent is delivered, then the link waits for the companion to send. Each sent packet is
  compared byte for byte with the recorded one.
* :class:`RecordedFlightLink`, for a .tlog ``flightctl`` recorded while ticking on the wall clock:
  time-driven by the records' times (the live companion's own clock snapshots) and order-driven at
  the packets it sent, with the live tick times given back to the companion.
* :class:`TimedReplayLink` / :class:`TimedEventLink`, for everything else (another program's .tlog,
  a ULog or DataFlash log): each item is delivered when the clock reaches its recorded time;
  ``wait`` advances the clock to the earlier of the timeout and the next item.
"""

from __future__ import annotations

import math

from flightctl.mavlink.codec import MARKER_TC1
from flightctl.mavlink.wire import msgid_of, parse_header

_MSG_TIMESYNC = 111
_MARKER_KIND = {tc1: kind for kind, tc1 in MARKER_TC1.items()}
_NEVER_US = 1 << 62


class ReplayClock:
    """The replay's monotonic clock, in integer microseconds, advanced by the replay link; a stand-in
    for ``time.monotonic`` (``clock()`` [s]) and for the companion's microsecond clock (``now_us``)."""

    def __init__(self, t_us: int = 0) -> None:
        self.t_us = int(t_us)

    def __call__(self) -> float:
        """Current replay time [s]."""
        return self.t_us * 1e-6

    def now_us(self) -> int:
        """Current replay time [us]."""
        return self.t_us

    def wall_us(self) -> int:
        """The replay's wall clock [us]: the same time (records are dated in Unix microseconds)."""
        return self.t_us

    def advance_s(self, dt_s: float, limit_us: int | None = None) -> None:
        """Move forward by dt_s [s] (rounded up to whole microseconds), but not past limit_us."""
        t = self.t_us + max(0, math.ceil(dt_s * 1e6 - 1e-3))
        self.t_us = t if limit_us is None else min(t, max(self.t_us, limit_us))


class LockstepReplayLink:
    """Order-driven replay of a flightctl lockstep .tlog (see module docstring).

    Parameters
    ----------
    records : list of flightctl.io.tlog.TlogRecord
        The file's valid records, in file order.
    is_ours : callable(record) -> bool
        True for packets the companion sent.
    clock : ReplayClock
        Set to each delivered record's time [s] (record times are Unix [us]).

    Attributes
    ----------
    matched, close, mismatched, missed, extra : int
        Sent packets identical to the recorded ones; equal within float tolerance (:func:`packets_close`:
        another CPU's floating point may round the last bit differently); different; recorded but not
        sent; sent but not recorded.
    first_difference : str or None
        Where the replay first departed from the recording (record offset and packet ids).
    eof : bool
        Every record was delivered and the companion waited for more.
    """

    whole_packets = True

    def __init__(self, records: list, is_ours, clock: ReplayClock) -> None:
        self.records = records
        self.clock = clock
        self.i = 0
        self.matched = self.close = self.mismatched = self.missed = self.extra = 0
        self.first_difference = None
        self.sent: list = []
        self.eof = False
        # 'rx', 'tx', or the kind of one of the companion's marker records ('tick', 'timeout', 'stop')
        self.kind = [("tx" if r.msgid != _MSG_TIMESYNC or (mk := marker_kind(r.packet)) is None else mk)
                     if is_ours(r) else "rx" for r in records]
        self._stops = 0
        self._deferred: list = []

    def fileno(self) -> int:
        """No file descriptor: the companion calls :meth:`wait` instead of select()."""
        return -1

    def _at_ours(self) -> bool:
        return self.i < len(self.records) and self.kind[self.i] != "rx"

    def stops_due(self) -> int:
        """The operator's stop requests so far: a stop marker at the cursor (consumed) gives its count."""
        if self.i < len(self.records) and self.kind[self.i] == "stop" and not self._deferred:
            self._stops = _timesync_fields(self.records[self.i].packet)[1]
            self.i += 1
        return self._stops

    def _note(self, text: str) -> None:
        if self.first_difference is None:
            self.first_difference = text

    def wait(self, timeout_s: float) -> None:
        """The companion has nothing to read. If the recording says it sent something at this point, the
        replay has departed from it: those recorded packets are counted as missed and skipped."""
        while self._at_ours():
            r = self.records[self.i]
            self.missed += 1
            self._note(f"record at byte {r.offset} (message id {r.msgid}) was sent live but not in the replay")
            self.i += 1
        if self.i >= len(self.records):
            self.eof = True
            self.clock.advance_s(timeout_s)

    def recv(self) -> bytes | None:
        """The next received packet, or None at a packet the companion sent (or at the end)."""
        i = self.i
        if i >= len(self.kind) or self.kind[i] != "rx":
            return None
        r = self.records[i]
        self.i = i + 1
        c = self.clock
        if r.t_us > c.t_us:
            c.t_us = r.t_us
        return r.packet

    def send(self, data: bytes) -> None:
        """Compare a packet the companion sends with the recorded one at this point."""
        self.sent.append(bytes(data))
        if self._at_ours():
            r = self.records[self.i]
            self.i += 1
            self.clock.t_us = max(self.clock.t_us, r.t_us)
            if r.packet == bytes(data):
                self.matched += 1
            elif packets_close(r.packet, bytes(data)):
                self.close += 1
            else:
                self.mismatched += 1
                self._note(f"record at byte {r.offset}: sent packet differs from the recorded one "
                           f"(message id {r.msgid} recorded, {msgid_of(data)} sent)")
        else:
            self.extra += 1
            self._note(f"a packet (message id {msgid_of(data)}) was sent in the replay that the recording does not "
                       f"have before byte {self.records[self.i].offset if self.i < len(self.records) else 'end'}")

    def close(self) -> None:
        """Nothing to release."""


class TimedReplayLink:
    """Time-driven replay (see module docstring).

    Parameters
    ----------
    items : list of (t_us, payload)
        Recorded items in delivery order with their times [us] on the replay clock; a time that goes
        backwards is delivered at once (the clock never runs backwards).
    clock : ReplayClock
        Started at the first item's time.

    Attributes
    ----------
    sent : list of (t_us, bytes)
        What the companion sent, with the replay time.
    eof : bool
        Every item was delivered and the companion waited for more.
    """

    whole_packets = True

    def __init__(self, items: list, clock: ReplayClock) -> None:
        self.items = items
        self.clock = clock
        self.i = 0
        self.sent: list = []
        self.eof = False
        if items:
            clock.t_us = int(items[0][0])

    def fileno(self) -> int:
        """No file descriptor: the companion calls :meth:`wait` instead of select()."""
        return -1

    def wait(self, timeout_s: float) -> None:
        """Advance the clock by up to timeout_s [s], stopping at the next recorded item."""
        if self.i >= len(self.items):
            self.eof = True
            self.clock.advance_s(timeout_s)
            return
        self.clock.advance_s(timeout_s, limit_us=self.items[self.i][0])

    def recv(self) -> bytes | None:
        """The next packet whose time has come, or None."""
        if self.i < len(self.items) and self.items[self.i][0] <= self.clock.t_us:
            self.i += 1
            return self.items[self.i - 1][1]
        return None

    def send(self, data: bytes) -> None:
        """Capture what the companion sends (never transmitted)."""
        self.sent.append((self.clock.t_us, bytes(data)))

    def close(self) -> None:
        """Nothing to release."""


class TimedEventLink(TimedReplayLink):
    """A :class:`TimedReplayLink` of decoded samples and events (a ULog or DataFlash log): the
    companion takes them from :meth:`wait_events` instead of decoding bytes.

    The companion calls :meth:`wait_events` two to three times per control tick, so
    it works on the item times and payloads split into two lists once, here (``items`` is not read
    again after construction)."""

    whole_packets = False

    def __init__(self, items: list, clock: ReplayClock) -> None:
        super().__init__(items, clock)
        self._times = [int(t) for t, _ in items]
        self._payloads = [p for _, p in items]

    def wait(self, timeout_s: float) -> None:
        """Advance the clock by up to timeout_s [s] (rounded up to whole microseconds), stopping at the
        next recorded item (the same as :meth:`TimedReplayLink.wait`)."""
        c = self.clock
        if self.i >= len(self._times):
            self.eof = True
            c.advance_s(timeout_s)
            return
        now = c.t_us
        t = now + max(0, math.ceil(timeout_s * 1e6 - 1e-3))
        nxt = self._times[self.i]
        c.t_us = t if t <= nxt else (nxt if nxt > now else now)

    def recv(self) -> bytes | None:
        """The next item whose time has come, or None (the companion uses :meth:`wait_events`)."""
        i = self.i
        if i < len(self._times) and self._times[i] <= self.clock.t_us:
            self.i = i + 1
            return self._payloads[i]
        return None

    def delivered(self) -> list:
        """The samples and events delivered so far, in delivery order."""
        return self._payloads[:self.i]

    def wait_events(self, timeout_s: float) -> list:
        """:meth:`wait`, then every sample/event whose time has come, in recorded order: those of the next
        recorded time if it comes within timeout_s [s] (the companion's wait on this link)."""
        self.wait(timeout_s)
        times, i, now = self._times, self.i, self.clock.t_us
        n = len(times)
        if i >= n or times[i] > now:
            return []
        j = i + 1
        while j < n and times[j] <= now:
            j += 1
        self.i = j
        return self._payloads[i:j]


def _timesync_fields(packet: bytes) -> tuple:
    """(tc1, ts1) of a raw TIMESYNC packet, unpacked with pymavlink's own layout of the message (v2
    payloads may be truncated: zeros restored), without building a message object."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    unpacker = mavlink2.MAVLink_timesync_message.unpacker
    h = parse_header(packet)
    payload = bytes(packet[h.header_len:h.header_len + packet[1]])
    payload = (payload + bytes(unpacker.size))[:unpacker.size]
    tc1, ts1 = unpacker.unpack(payload)[:2]
    return tc1, ts1


def marker_kind(packet: bytes) -> str | None:
    """'tick', 'timeout' or 'stop' for a companion marker record (a TIMESYNC with tc1 = -1, -2 or -3,
    :data:`flightctl.mavlink.codec.MARKER_TC1`), else None (a TIMESYNC request or reply really sent)."""
    if msgid_of(packet) != _MSG_TIMESYNC:
        return None
    tc1 = _timesync_fields(packet)[0]
    return _MARKER_KIND.get(tc1)


class RecordedFlightLink(LockstepReplayLink):
    """Replay of a flight ``flightctl`` flew on the wall clock (a real vehicle, the SITL in real time,
    or a live dry run): time-driven *and* order-driven.

    The live companion dated every .tlog record with the clock snapshot it decided with, and wrote a
    marker for each decision it took from its clock: one per control tick and one per expired wait,
    and one where it saw an operator stop (:meth:`flightctl.mavlink.codec.Codec.tick_marker`,
    ``timeout_marker``, ``stop_marker``; see
    :class:`flightctl.companion.Companion`). The replay delivers the received packets in file order up
    to the next record of the companion's own, moving the clock to each one's time; runs each tick
    where the live one ran (:meth:`recorded_tick_us`) and expires each wait where the live one expired
    (:meth:`timeout_due`); compares every sent packet byte for byte with the recorded one, as
    :class:`LockstepReplayLink` does, and every tick's autopilot time with its marker's. Times are the records' Unix microseconds.
    """

    def __init__(self, records: list, is_ours, clock: ReplayClock) -> None:
        super().__init__(records, is_ours, clock)
        self.ticks_matched = self.ticks_mismatched = 0
        self._stall = -1
        if records:
            clock.t_us = records[0].t_us

    def wait(self, timeout_s: float) -> None:
        """Advance the clock by up to timeout_s [s], stopping at the next record. A record of the
        companion's that is due and was not produced (after one chance) is counted as missed."""
        while self._at_ours() and self.records[self.i].t_us <= self.clock.t_us:
            if self._stall != self.i:
                self._stall = self.i          # just reached: the companion gets one chance to produce it
                return
            r = self.records[self.i]
            self.missed += 1
            self._note(f"record at byte {r.offset} ({self.kind[self.i]}, message id {r.msgid}) was written live "
                       "but not in the replay")
            self.i += 1
        if self.i >= len(self.records) and not self._deferred:
            self.eof = True
            self.clock.advance_s(timeout_s)
        elif self._at_ours():
            self.clock.advance_s(timeout_s, limit_us=self.records[self.i].t_us)

    def recv(self) -> bytes | None:
        """The next received packet, up to the next record of the companion's; the clock moves to its
        time (the live arrival snapshot)."""
        if self._deferred:
            return self._deferred.pop(0)
        return super().recv()

    def _skip_to_ours(self) -> None:
        """Defer the received packets before the next record of the companion's (the live pump took them
        before deciding; their order among themselves is kept)."""
        while self.i < len(self.records) and self.kind[self.i] == "rx":
            self._deferred.append(self.records[self.i].packet)
            self.i += 1

    def send(self, data: bytes) -> None:
        """Compare a sent packet with the next recorded one; the clock moves to that record's time."""
        self._skip_to_ours()
        if self._at_ours():
            self.clock.t_us = max(self.clock.t_us, self.records[self.i].t_us)
        super().send(data)

    def recorded_tick_us(self, scheduled_us: int) -> int:
        """When the next tick runs [us], for a tick scheduled at scheduled_us.

        Once every record before the next tick marker was delivered: if the schedule had the tick due by
        the marker's time (the live check ``clock >= next_tick`` ran just before the marker's snapshot,
        which rounds down by up to 3 us), the tick is due now: the clock moves to the marker's time,
        which is returned. Otherwise the live loop went round once more first (the tick comes from a new
        wait): the schedule is returned. Before the marker: never (a huge time). After the recording:
        the schedule."""
        if self.i >= len(self.records):
            return scheduled_us
        if self.kind[self.i] == "tick" and not self._deferred:
            t_us = self.records[self.i].t_us
            if t_us + 3 >= scheduled_us:
                self.clock.t_us = max(self.clock.t_us, t_us)
                return t_us
            return scheduled_us
        return _NEVER_US

    def timeout_due(self) -> bool:
        """The live companion's wait expired here: the cursor is at a timeout marker (consumed)."""
        if self.i < len(self.records) and self.kind[self.i] == "timeout" and not self._deferred:
            self.clock.t_us = max(self.clock.t_us, self.records[self.i].t_us)
            self.i += 1
            return True
        return self.eof

    def on_tick(self, t_us: int) -> None:
        """The replayed companion ticked at autopilot time t_us [us]: compare with the recorded marker."""
        if self.i < len(self.records) and self.kind[self.i] == "tick":
            r = self.records[self.i]
            self.clock.t_us = max(self.clock.t_us, r.t_us)
            self.i += 1
            if _timesync_fields(r.packet)[1] == int(t_us) * 1000:
                self.ticks_matched += 1
            else:
                self.ticks_mismatched += 1
                self._note(f"tick marker at byte {r.offset} differs (the tick ran at another autopilot time)")
        else:
            self.extra += 1
            self._note("a control tick ran in the replay where the recording has none")


_DECODER = None


def packets_close(a: bytes, b: bytes, rel: float = 1e-5, abs_: float = 1e-6) -> bool:
    """Two MAVLink packets carry the same message with the same fields, floats equal within
    ``abs_ + rel * |value|`` and everything else identical (sequence numbers are not fields)."""
    global _DECODER
    if _DECODER is None:
        from pymavlink.dialects.v20 import ardupilotmega as mavlink2

        _DECODER = mavlink2.MAVLink(None)
    try:
        ma, mb = _DECODER.decode(bytearray(a)), _DECODER.decode(bytearray(b))
    except Exception:
        return False
    if ma.get_msgId() != mb.get_msgId():
        return False
    for name in ma.get_fieldnames():
        va, vb = getattr(ma, name), getattr(mb, name)
        va, vb = (list(va), list(vb)) if isinstance(va, (list, tuple)) else ([va], [vb])
        if len(va) != len(vb):
            return False
        for x, y in zip(va, vb):
            if isinstance(x, float) or isinstance(y, float):
                if not abs(x - y) <= abs_ + rel * max(abs(x), abs(y)):
                    return False
            elif x != y:
                return False
    return True
