"""The replay drivers: a recorded log fed to a :class:`flightctl.session.flight.FlightSession`, with the log's time.

A replay is the second kind of driver (the first: the live and lockstep one, :mod:`flightctl.companion`). Both
are a :class:`flightctl.driver.FlightDriver`, which runs the session's sequence, the tick and its table, the
operator's stops and the summary; a replay is not the live companion and has none of its link, wall clock,
.tlog or forwarding. It reads no clock and no socket. Its time is a plain integer, ``t_us`` [us], that moves
only to the times of the records it delivers; the records go to the session's codec (a
.tlog's packets) or straight to ``on_event`` (a ULog's or DataFlash log's decoded samples), and what the
session sends is captured (and, for a flightctl recording, compared with what the live companion sent),
never transmitted. Three schedules:

* :class:`LockstepReplay`, a .tlog ``flightctl`` recorded against a lockstep simulator: order-driven. The live
  ticks were triggered by the simulator's end-of-period markers, which are in the file, so every received
  packet up to the next one the companion sent is delivered, and the session must send exactly that packet.
* :class:`RecordedReplay`, a .tlog ``flightctl`` recorded on the wall clock: time- and order-driven by the
  records' times (the live companion's clock snapshots) and its marker records (a tick, an expired wait, an
  operator stop: :meth:`flightctl.mavlink.codec.Codec.tick_marker`): each tick runs where its marker is, each
  wait expires where its marker is, and each tick's autopilot time is checked against its marker's.
* :class:`TimedReplay`, everything else (another program's .tlog, a ULog or DataFlash log): a dry run, each
  item delivered when the replay's time reaches its recorded time.

Sent packets are compared byte for byte, and where the bytes differ field by field within float tolerance
(:func:`packets_close`). docs/replay.md explains why a wall-clock flight replays exactly.
"""

from __future__ import annotations

import math

from flightctl.driver import FlightDriver
from flightctl.mavlink.codec import MARKER_TC1
from flightctl.mavlink.wire import msgid_of, parse_header
from flightctl.session.flight import FlightSession
from flightctl.session.schedule import TickSchedule

_MSG_TIMESYNC = 111
_MARKER_KIND = {tc1: kind for kind, tc1 in MARKER_TC1.items()}
_NEVER_US = 1 << 62


def _advance_us(t_us: int, dt_s: float) -> int:
    """t_us [us] moved forward by dt_s [s], rounded up to whole microseconds (never back)."""
    return t_us + max(0, math.ceil(dt_s * 1e6 - 1e-3))


class _ReplayDriver(FlightDriver):
    """What every replay driver shares: the replay's time ``t_us`` as the driver's clock, no link, and the
    pump of whole recorded packets into the codec (the wait before it is each schedule's ``_wait``).

    ``t_us`` is already the records' Unix time, so the driver's time 0 is Unix time 0 (``wall_offset_us`` 0, as
    the live driver's arithmetic gives for a clock that reads Unix time)."""

    def __init__(self, cfg, opts, start_us: int = 0, log=print, session_cls=None) -> None:
        #: the replay's time [us]: the records' times (Unix microseconds), or a log's timestamps
        self.t_us = int(start_us)
        self.eof = False          # every record was delivered and the session waited for more
        self.sent: list = []
        super().__init__(cfg, opts, log, session_cls or FlightSession, 0, self._snapshot())

    def _snapshot(self) -> int:
        """The replay's time [us], rounded down to 4 us (the .tlog's resolution, as live)."""
        return self.t_us & ~3

    def clock(self) -> float:
        """The replay's time [s] (the lockstep wait's stall guard)."""
        return self.t_us * 1e-6

    def _send(self, data: bytes) -> None:
        """Capture (and compare) a packet the session sends; outside a tick, a snapshot after it."""
        self._sent(data)
        if not self._in_tick:
            self.session.now_us = self.t_us & ~3

    def _pump(self, timeout_s: float) -> None:
        """Wait up to timeout_s (:meth:`_wait`: the replay's time moves), then up to 64 recorded packets whose
        time has come, each decoded and its events handed to the session on a snapshot of the replay's time."""
        self._wait(timeout_s)
        s = self.session
        codec, on_event, recv = s.codec, s.on_event, self._recv
        st = codec.stats
        for _ in range(64):
            data = recv()
            if not data:
                break
            s.now_us = now = self.t_us & ~3
            before = st.rx_messages
            events = codec.feed_packet(data)
            if st.rx_messages > before and self._first_rx_us is None:
                self._first_rx_us = now
            for e in events:
                on_event(e)


class LockstepReplay(_ReplayDriver):
    """Order-driven replay of a flightctl lockstep .tlog (module docstring).

    Parameters
    ----------
    records : the file's valid records (flightctl.io.tlog.TlogRecord), in file order.
    is_ours : callable(record) -> bool: True for the companion's own records.

    Attributes
    ----------
    matched, close, mismatched, missed, extra : int
        Sent packets identical to the recorded ones; equal within float tolerance (:func:`packets_close`:
        another CPU's floating point may round the last bit differently); different; recorded but not sent;
        sent but not recorded.
    after_end : int
        Sent once the replay had delivered the recording's last record: the recording ends before the flight
        does (a file cut at a record boundary reads clean), so these are not compared (not ``extra``); an
        undamaged recording has none.
    first_difference : str or None: where the replay first departed from the recording.
    """

    def __init__(self, cfg, opts, records: list, is_ours, log=print, session_cls=None, start_us: int = 0) -> None:
        self.records = records
        self.i = 0
        self.matched = self.close = self.mismatched = self.missed = self.extra = self.after_end = 0
        self.first_difference = None
        # 'rx', 'tx', or the kind of one of the companion's marker records ('tick', 'timeout', 'stop')
        self.kind = [("tx" if r.msgid != _MSG_TIMESYNC or (mk := marker_kind(r.packet)) is None else mk)
                     if is_ours(r) else "rx" for r in records]
        self._stops = 0
        self._deferred: list = []
        super().__init__(cfg, opts, start_us=start_us, log=log, session_cls=session_cls)

    def comparison(self) -> dict:
        """What the replayed session sent against the recording."""
        return {"compared": "bytes", "matched": self.matched, "close": self.close, "mismatched": self.mismatched,
                "missed": self.missed, "extra": self.extra, "after_end": self.after_end,
                "first_difference": self.first_difference,
                "recorded": self.kind.count("tx")}          # the companion's records that are not markers

    def _at_ours(self) -> bool:
        return self.i < len(self.records) and self.kind[self.i] != "rx"

    def _note(self, text: str) -> None:
        if self.first_difference is None:
            self.first_difference = text

    def _collect_stops(self) -> None:
        """The operator's stops where the live companion saw them: a stop marker at the cursor (consumed)
        gives their count so far."""
        if self.i < len(self.records) and self.kind[self.i] == "stop" and not self._deferred:
            self._stops = _timesync_fields(self.records[self.i].packet)[1]
            self.i += 1
        self.stop_requests = max(self.stop_requests, self._stops)
        super()._collect_stops()

    # --- the records
    def _wait(self, timeout_s: float) -> None:
        """The session has nothing to read. If the recording says the companion sent something here, the
        replay has departed from it: those records are counted as missed and skipped."""
        while self._at_ours():
            r = self.records[self.i]
            self.missed += 1
            self._note(f"record at byte {r.offset} (message id {r.msgid}) was sent live but not in the replay")
            self.i += 1
        if self.i >= len(self.records):
            self.eof = True
            self.t_us = _advance_us(self.t_us, timeout_s)

    def _recv(self) -> bytes | None:
        """The next received packet, or None at a record of the companion's (or at the end)."""
        i = self.i
        if i >= len(self.kind) or self.kind[i] != "rx":
            return None
        r = self.records[i]
        self.i = i + 1
        if r.t_us > self.t_us:
            self.t_us = r.t_us
        return r.packet

    def _sent(self, data: bytes) -> None:
        """Compare a packet the session sends with the recorded one at this point."""
        data = bytes(data)
        self.sent.append(data)
        if self._at_ours():
            r = self.records[self.i]
            self.i += 1
            self.t_us = max(self.t_us, r.t_us)
            if r.packet == data:
                self.matched += 1
            elif packets_close(r.packet, data):
                self.close += 1
            else:
                self.mismatched += 1
                self._note(f"record at byte {r.offset}: sent packet differs from the recorded one "
                           f"(message id {r.msgid} recorded, {msgid_of(data)} sent)")
        elif self.i >= len(self.records):
            # the recording has ended (every record delivered; ``eof`` implies it, as the cursor never moves
            # back): nothing to compare with. A file cut at a record boundary reads clean, and its next setpoint
            # can go out before the session waits on the end
            self.after_end += 1
        else:
            self.extra += 1
            self._note(f"a packet (message id {msgid_of(data)}) was sent in the replay that the recording does not "
                       f"have before byte {self.records[self.i].offset}")


class RecordedReplay(LockstepReplay):
    """Replay of a flight ``flightctl`` flew on the wall clock (a real vehicle, the SITL in real time, a live
    dry run): time-driven *and* order-driven (module docstring).

    The live companion dated every .tlog record with the clock snapshot it decided with and wrote a marker
    for each decision it took from its clock. The replay delivers the received packets in file order up to
    the next record of the companion's own, its time moving to each one's; runs each tick where the live one
    ran (:meth:`_recorded_tick_us`) and expires each wait where the live one expired (:meth:`_timeout_due`);
    compares every sent packet byte for byte, and every tick's autopilot time with its marker's
    (``ticks_matched``, ``ticks_mismatched``).
    """

    def __init__(self, cfg, opts, records: list, is_ours, log=print, session_cls=None) -> None:
        self.ticks_matched = self.ticks_mismatched = 0
        self._stall = -1
        super().__init__(cfg, opts, records, is_ours, log=log, session_cls=session_cls,
                         start_us=records[0].t_us if records else 0)

    def comparison(self) -> dict:
        return {**super().comparison(), "ticks_matched": self.ticks_matched, "ticks_mismatched": self.ticks_mismatched}

    def _wait(self, timeout_s: float) -> None:
        """Move the time by up to timeout_s [s], stopping at the next record. A record of the companion's that
        is due and was not produced (after one chance) is counted as missed."""
        while self._at_ours() and self.records[self.i].t_us <= self.t_us:
            if self._stall != self.i:
                self._stall = self.i          # just reached: the session gets one chance to produce it
                return
            r = self.records[self.i]
            self.missed += 1
            self._note(f"record at byte {r.offset} ({self.kind[self.i]}, message id {r.msgid}) was written live "
                       "but not in the replay")
            self.i += 1
        if self.i >= len(self.records) and not self._deferred:
            self.eof = True
            self.t_us = _advance_us(self.t_us, timeout_s)
        elif self._at_ours():
            self.t_us = min(_advance_us(self.t_us, timeout_s), max(self.t_us, self.records[self.i].t_us))

    def _recv(self) -> bytes | None:
        """The next received packet, up to the next record of the companion's (its time: the live arrival)."""
        if self._deferred:
            return self._deferred.pop(0)
        return super()._recv()

    def _sent(self, data: bytes) -> None:
        """Compare a sent packet with the next record of the companion's; the received packets before that
        record are deferred (the live pump took them before deciding; their order is kept)."""
        while self.i < len(self.records) and self.kind[self.i] == "rx":
            self._deferred.append(self.records[self.i].packet)
            self.i += 1
        if self._at_ours():
            self.t_us = max(self.t_us, self.records[self.i].t_us)
        super()._sent(data)

    def _recorded_tick_us(self, scheduled_us: int) -> int:
        """When the next tick runs [us], for a tick scheduled at scheduled_us.

        Once every record before the next tick marker was delivered: if the schedule had the tick due by the
        marker's time (the live check ``clock >= next_tick`` ran just before the marker's snapshot, which
        rounds down by up to 3 us), the tick is due now: the time moves to the marker's, which is returned.
        Otherwise the live loop went round once more first: the schedule is returned. Before the marker:
        never (a huge time). After the recording: the schedule."""
        if self.i >= len(self.records):
            return scheduled_us
        if self.kind[self.i] == "tick" and not self._deferred:
            t_us = self.records[self.i].t_us
            if t_us + 3 >= scheduled_us:
                self.t_us = max(self.t_us, t_us)
                return t_us
            return scheduled_us
        return _NEVER_US

    def _timeout_due(self) -> bool:
        """The live companion's wait expired here: the cursor is at a timeout marker (consumed)."""
        if self.i < len(self.records) and self.kind[self.i] == "timeout" and not self._deferred:
            self.t_us = max(self.t_us, self.records[self.i].t_us)
            self.i += 1
            return True
        return self.eof

    def _mark_tick(self, t_us: int) -> None:
        """The replayed session ticked at autopilot time t_us [us]: compare with the recorded marker."""
        if self.i < len(self.records) and self.kind[self.i] == "tick":
            r = self.records[self.i]
            self.t_us = max(self.t_us, r.t_us)
            self.i += 1
            if _timesync_fields(r.packet)[1] == int(t_us) * 1000:
                self.ticks_matched += 1
            else:
                self.ticks_mismatched += 1
                self._note(f"tick marker at byte {r.offset} differs (the tick ran at another autopilot time)")
        else:
            self.extra += 1
            self._note("a control tick ran in the replay where the recording has none")

    def _wait_wall(self, seconds: float, until, what: str) -> bool:
        """The live driver's wait (``Companion._wait_wall``) with the recorded ticks and timeouts: the
        schedule in integer microseconds from the last snapshot, as live; a tick runs where its marker is and
        the wait expires where its marker is."""
        s = self.session
        sched = TickSchedule(s.now_us, s.period_us, self._first_rx_us is not None)
        while True:
            if self.eof:
                return bool(until is not None and until())    # the recording has ended
            self._take_stops(what)
            if until is not None and until():
                return True
            now_us = self.t_us
            if self._timeout_due():
                self._mark_timeout()
                return False
            due_us = self._recorded_tick_us(sched.next_us)
            # (the records stop the time at the next one whatever the timeout: give it room)
            self._pump(max(0, min(due_us - now_us, 1_000_000)) * 1e-6)
            sched.anchor(self._first_rx_us)
            due_us = self._recorded_tick_us(sched.next_us)
            if self.t_us >= due_us:
                if until is not None and until():
                    return True
                self._tick()
                sched.ticked(self._tick_start_us)


class TimedReplay(_ReplayDriver):
    """Time-driven dry run of a log (module docstring): each item delivered when the replay's time reaches its
    recorded time, ticks on the live driver's schedule.

    Parameters
    ----------
    items : list of (t_us, payload): the recorded items in delivery order with their times [us]; a time that
        goes backwards is delivered at once (the replay's time never runs backwards). A payload is a packet
        (bytes: another program's .tlog) or a decoded sample or event (a ULog, a DataFlash log; ``events``).
    start_us : the replay's time at the start [us] (default: the first item's).
    """

    def __init__(self, cfg, opts, items: list, events: bool = False, log=print, session_cls=None,
                 start_us: int | None = None) -> None:
        self._times = [int(t) for t, _ in items]
        self._payloads = [p for _, p in items]
        self._events = events
        self.i = 0
        if start_us is None:
            start_us = self._times[0] if items else 0
        super().__init__(cfg, opts, start_us=start_us, log=log, session_cls=session_cls)

    def comparison(self) -> dict:
        return {}            # a dry run of someone else's log: nothing recorded to compare with

    def delivered(self) -> list:
        """The items delivered so far, in delivery order."""
        return self._payloads[:self.i]

    def _sent(self, data: bytes) -> None:
        self.sent.append(bytes(data))

    def _wait(self, timeout_s: float) -> None:
        """Move the time by up to timeout_s [s] (rounded up to whole microseconds), stopping at the next item."""
        now = self.t_us
        t = _advance_us(now, timeout_s)
        if self.i >= len(self._times):
            self.eof = True
            self.t_us = t
            return
        nxt = self._times[self.i]
        self.t_us = t if t <= nxt else (nxt if nxt > now else now)

    def _recv(self):
        """The next item whose time has come, or None."""
        i = self.i
        if i < len(self._times) and self._times[i] <= self.t_us:
            self.i = i + 1
            return self._payloads[i]
        return None

    def _pump(self, timeout_s: float) -> None:
        if not self._events:
            super()._pump(timeout_s)
            return
        # decoded events: every one of the next recorded time, if it comes within timeout_s, at once
        self._wait(timeout_s)
        times, i, now = self._times, self.i, self.t_us
        n = len(times)
        s = self.session
        s.now_us = snap = now & ~3
        if i >= n or times[i] > now:
            return
        j = i + 1
        while j < n and times[j] <= now:
            j += 1
        self.i = j
        if self._first_rx_us is None:
            self._first_rx_us = snap
        on_event = s.on_event
        for e in self._payloads[i:j]:
            on_event(e)

    def _wait_wall(self, seconds: float, until, what: str) -> bool:
        """The live driver's wait (``Companion._wait_wall``) on the log's times; the log's end ends it."""
        s = self.session
        end_us = s.now_us + int(round(seconds * 1e6))
        sched = TickSchedule(s.now_us, s.period_us, self._first_rx_us is not None)
        events = self._events
        while True:
            if self.eof:
                return bool(until is not None and until())    # the log has ended
            self._take_stops(what)
            if until is not None and until():
                return True
            now_us = self.t_us
            if now_us >= end_us:
                self._mark_timeout()
                return False
            if events and sched.anchored:
                if self._pump_times(min(sched.next_us, end_us), now_us, until):
                    return True
            else:
                self._pump(max(0, min(sched.next_us, end_us) - now_us) * 1e-6)
            sched.anchor(self._first_rx_us)
            if self.t_us >= sched.next_us:
                if until is not None and until():
                    return True
                self._tick()
                sched.ticked(self._tick_start_us)

    def _pump_times(self, target_us: int, now_us: int, until) -> bool:
        """:meth:`_wait_wall`'s pumps towards ``target_us`` [us] (the next tick or the wait's end; ``now_us``:
        the time now [us]) in one call: one pump per recorded time, with the loop's timeouts, and between them
        what the loop looks at between two of its pumps (nothing else can have changed: no tick or timeout is
        due before target_us). True where the loop would return True (``until()`` holds); False to hand back
        to the loop: the target reached (it ticks or ends the wait), or the log ended."""
        pump = self._pump
        while True:
            pump((target_us - now_us if target_us > now_us else 0) * 1e-6)
            now_us = self.t_us
            if now_us >= target_us or self.eof:
                return False
            if until is not None and until():
                return True


def _timesync_fields(packet: bytes) -> tuple:
    """(tc1, ts1) of a raw TIMESYNC packet, unpacked with pymavlink's own layout of the message (v2 payloads
    may be truncated: zeros restored), without building a message object."""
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
    return _MARKER_KIND.get(_timesync_fields(packet)[0])


#: at most this many sequence breaks are listed one by one (then their count)
MAX_SEQ_BREAKS_LISTED = 10


def packet_seq(packet: bytes) -> int:
    """The MAVLink sequence number (0..255) of a raw v1 or v2 packet."""
    return packet[4] if packet[0] == 0xFD else packet[2]


def own_sequence_breaks(records: list, is_ours) -> list:
    """Where the companion's own packets in a flightctl recording do not follow each other: damage.

    The live companion writes every packet it sends into its .tlog, in the order of its sequence numbers, and
    every marker record (encoded by its own MAVLink object, so a second gapless sequence); neither is subject to
    link loss. A step other than +1 (mod 256) in either sequence between two consecutive records of that stream
    is therefore records missing from the file (cut out) or moved or duplicated within it; the autopilot's
    sequence is not checked, as a lossy link leaves gaps in it. A break across bytes the scan could not read
    (a gap in the records' byte offsets: a bad CRC, an unreadable region) is already reported and not listed
    again. A cut of a multiple of 256 packets of each stream goes unseen.

    Parameters
    ----------
    records : the file's valid records (flightctl.io.tlog.TlogRecord), in file order.
    is_ours : callable(record) -> bool: True for the companion's own records.

    Returns
    -------
    list of (offset [byte], previous seq, seq, stream) per break, stream 'sent' or 'marker'.
    """
    last: dict = {}            # stream -> (seq, holes before its record)
    holes, end, out = 0, None, []
    for r in records:
        if end is not None and r.offset != end:
            holes += 1          # unreadable bytes between two records: reported by the scan
        end = r.offset + 8 + len(r.packet)
        if not is_ours(r):
            continue
        stream = "marker" if marker_kind(r.packet) is not None else "sent"
        seq = packet_seq(r.packet)
        prev = last.get(stream)
        if prev is not None and (seq - prev[0]) & 0xFF != 1 and prev[1] == holes:
            out.append((r.offset, prev[0], seq, stream))
        last[stream] = (seq, holes)
    return out


def sequence_break_warnings(breaks: list) -> list:
    """The warnings of :func:`own_sequence_breaks` ``breaks``, each with its byte offset."""
    what = {"sent": "a packet the companion sent", "marker": "a marker record of the companion's"}
    w = [f"record at byte {o}: {what[k]} has sequence number {b} after {a} ({(a + 1) & 0xFF} expected; every one "
         "is recorded): records are missing here (cut out of the file) or moved (damage)"
         for o, a, b, k in breaks[:MAX_SEQ_BREAKS_LISTED]]
    if len(breaks) > MAX_SEQ_BREAKS_LISTED:
        w.append(f"{len(breaks)} breaks in all in the companion's sequence numbers (damage)")
    return w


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
