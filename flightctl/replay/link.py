"""Replay links: a recorded log standing in for the autopilot's MAVLink link, with its own clock.

The companion (:class:`flightctl.companion.Companion`) runs unchanged on top of these: it calls
``wait(timeout_s)`` where a live link would block in ``select``, then ``recv()`` (bytes of one
packet) or ``recv_events()`` (decoded samples and events, for logs that are not MAVLink). What it
sends is captured (and, for a lockstep recording, compared with what the live companion sent), never
transmitted. The clock (:class:`ReplayClock`) only moves when the link says so, so a replay reads no
wall clock and runs as fast as the machine allows.

Two schedules:

* :class:`LockstepReplayLink`, for a ``.tlog`` that ``flightctl`` recorded against a lockstep
  simulator. The live companion's control ticks were triggered by the simulator's end-of-period
  markers, not by time, so the replay is driven by order: every received packet up to the next packet
  the companion sent is delivered, then the link waits for the companion to send. Each sent packet is
  compared byte for byte with the recorded one.
* :class:`TimedReplayLink`, for everything else (a flight ticked by the wall clock, another
  program's .tlog, a ULog or DataFlash log): each item is delivered when the clock reaches its
  recorded time; ``wait`` advances the clock to the earlier of the timeout and the next item.
"""

from __future__ import annotations


class ReplayClock:
    """The replay's monotonic clock [s], advanced by the replay link; a stand-in for ``time.monotonic``."""

    def __init__(self, t_s: float = 0.0) -> None:
        self.t_s = float(t_s)

    def __call__(self) -> float:
        """Current replay time [s]."""
        return self.t_s

    def wall_us(self) -> int:
        """Current replay time as integer microseconds (the companion's tlog clock)."""
        return int(round(self.t_s * 1e6))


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
    matched, mismatched, missed, extra : int
        Sent packets identical to the recorded ones, different, recorded but not sent, sent but not
        recorded.
    first_difference : str or None
        Where the replay first departed from the recording (record offset and packet ids).
    eof : bool
        Every record was delivered and the companion waited for more.
    """

    whole_packets = True

    def __init__(self, records: list, is_ours, clock: ReplayClock) -> None:
        self.records = records
        self.is_ours = is_ours
        self.clock = clock
        self.i = 0
        self.matched = self.mismatched = self.missed = self.extra = 0
        self.first_difference = None
        self.sent: list = []
        self.eof = False

    def fileno(self) -> int:
        """No file descriptor: the companion calls :meth:`wait` instead of select()."""
        return -1

    def _at_ours(self) -> bool:
        return self.i < len(self.records) and self.is_ours(self.records[self.i])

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
            self.clock.t_s += max(timeout_s, 0.0)

    def recv(self) -> bytes | None:
        """The next received packet, or None at a packet the companion sent (or at the end)."""
        if self.i >= len(self.records) or self._at_ours():
            return None
        r = self.records[self.i]
        self.i += 1
        self.clock.t_s = max(self.clock.t_s, r.t_us * 1e-6)
        return r.packet

    def send(self, data: bytes) -> None:
        """Compare a packet the companion sends with the recorded one at this point."""
        self.sent.append(bytes(data))
        if self._at_ours():
            r = self.records[self.i]
            self.i += 1
            self.clock.t_s = max(self.clock.t_s, r.t_us * 1e-6)
            if r.packet == bytes(data):
                self.matched += 1
            else:
                self.mismatched += 1
                self._note(f"record at byte {r.offset}: sent packet differs from the recorded one "
                           f"(message id {r.msgid} recorded, {_msgid(data)} sent)")
        else:
            self.extra += 1
            self._note(f"a packet (message id {_msgid(data)}) was sent in the replay that the recording does not "
                       f"have before byte {self.records[self.i].offset if self.i < len(self.records) else 'end'}")

    def close(self) -> None:
        """Nothing to release."""


class TimedReplayLink:
    """Time-driven replay (see module docstring).

    Parameters
    ----------
    items : list of (t_s, payload)
        Recorded items in delivery order with their times [s] on the replay clock; a time that goes
        backwards is delivered at once (the clock never runs backwards).
    clock : ReplayClock
        Started at the first item's time.
    events : bool
        Payloads are decoded samples/events (see :class:`TimedEventLink`) rather than packet bytes.

    Attributes
    ----------
    sent : list of (t_s, bytes)
        What the companion sent, with the replay time.
    eof : bool
        Every item was delivered and the companion waited for more.
    """

    def __init__(self, items: list, clock: ReplayClock, events: bool = False) -> None:
        self.items = items
        self.clock = clock
        self.i = 0
        self.events_mode = events
        self.whole_packets = not events
        self.sent: list = []
        self.eof = False
        if items:
            clock.t_s = items[0][0]

    def fileno(self) -> int:
        """No file descriptor: the companion calls :meth:`wait` instead of select()."""
        return -1

    def wait(self, timeout_s: float) -> None:
        """Advance the clock by up to timeout_s [s], stopping at the next recorded item."""
        if self.i >= len(self.items):
            self.eof = True
            self.clock.t_s += max(timeout_s, 0.0)
            return
        nxt = self.items[self.i][0]
        if nxt > self.clock.t_s:
            self.clock.t_s = min(self.clock.t_s + max(timeout_s, 0.0), nxt)

    def recv(self) -> bytes | None:
        """The next packet whose time has come, or None."""
        if self.i < len(self.items) and self.items[self.i][0] <= self.clock.t_s:
            self.i += 1
            return self.items[self.i - 1][1]
        return None

    def send(self, data: bytes) -> None:
        """Capture what the companion sends (never transmitted)."""
        self.sent.append((self.clock.t_s, bytes(data)))

    def close(self) -> None:
        """Nothing to release."""


class TimedEventLink(TimedReplayLink):
    """A :class:`TimedReplayLink` of decoded samples and events (a ULog or DataFlash log): the
    companion takes them from :meth:`recv_events` instead of decoding bytes."""

    def __init__(self, items: list, clock: ReplayClock) -> None:
        super().__init__(items, clock, events=True)

    def recv_events(self) -> list:
        """Every sample/event whose time has come."""
        out = []
        items, n, now = self.items, len(self.items), self.clock.t_s
        while self.i < n and items[self.i][0] <= now:
            out.append(items[self.i][1])
            self.i += 1
        return out


def _msgid(packet: bytes) -> int | None:
    """Message id of a raw v1/v2 packet (None if it is not one)."""
    if len(packet) >= 10 and packet[0] == 0xFD:
        return packet[7] | packet[8] << 8 | packet[9] << 16
    if len(packet) >= 6 and packet[0] == 0xFE:
        return packet[5]
    return None
