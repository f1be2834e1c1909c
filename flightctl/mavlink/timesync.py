"""Link round trip and clock offset from TIMESYNC exchanges (sans-IO: times are passed in).

The MAVLink TIMESYNC handshake: we send (tc1 = 0, ts1 = our time [ns]); the autopilot answers
(tc1 = its time [ns], ts1 = our ts1). With our time ``now`` when the answer arrives, the round trip is
``now - ts1`` and, for a symmetric path, the autopilot's clock is ours plus
``tc1 - (ts1 + now) / 2`` (:func:`flightctl.mavlink.codec.timesync_offset_ns`). Queueing only adds delay,
so the exchange with the shortest round trip in a window gives the best offset (as PX4's and MAVSDK's
time sync do).

A clock that steps (an autopilot stopped and continued, whose clock paused meanwhile; a reboot) must be
followed at once, not after the window has forgotten the exchanges before the step: the shortest round
trip would otherwise keep the old offset for up to ``window`` exchanges (a 0.4 s freeze of the bundled SITL
left the companion's clock 0.4 s ahead of the telemetry for seconds, and the vehicle lost control).
Causality bounds each exchange: the autopilot stamped tc1 between our send and our receipt, so the true
offset lies within ``offset +- rtt / 2``. The bounds of exchanges of one clock always overlap (at the true
offset); a new exchange whose bounds miss the best one's by more than ``step_tolerance_us`` (clock drift
over the window) proves the clock stepped: the exchanges before it are dropped and it is the new best
(counted in ``steps``).

On a live link the companion takes the autopilot's clock from it (``--clock timesync``, the default),
measures the link with it (the round trip, and how far the telemetry clock, the newest message timestamp
plus the time since it arrived, runs behind: about the downlink's delay) and reports both in the flight
summary (docs/real-drone.md §6).
"""

from __future__ import annotations

from collections import deque

from flightctl.mavlink.codec import timesync_offset_ns

__all__ = ["TimesyncEstimator"]


class TimesyncEstimator:
    """Round trips and clock offset of one link from TIMESYNC exchanges.

    Parameters
    ----------
    interval_us : int
        Time between two requests [us] (:meth:`due`).
    window : int
        Number of recent exchanges the offset is taken from (the one with the shortest round trip).
    max_pending : int
        Requests remembered while unanswered; older ones are forgotten (their answers are ignored).
    step_tolerance_us : int
        How far two exchanges' causality bounds may miss each other before the clock counts as stepped [us]
        (the two clocks' drift over the window: 50 ppm over 16 s is 0.8 ms).
    """

    def __init__(self, interval_us: int = 1_000_000, window: int = 16, max_pending: int = 8,
                 step_tolerance_us: int = 1_000) -> None:
        if interval_us <= 0 or window <= 0 or max_pending <= 0 or step_tolerance_us < 0:
            raise ValueError("interval_us, window and max_pending must be positive, step_tolerance_us >= 0")
        self.interval_us = int(interval_us)
        self.step_tolerance_ns = int(step_tolerance_us) * 1000
        self.steps = 0                                 # clock steps detected (module docstring)
        self._pending: deque = deque(maxlen=max_pending)
        self._recent: deque = deque(maxlen=window)     # (rtt_ns, offset_ns)
        self._next_us: int | None = None
        self.requests = 0
        self.rtt_ns: list = []                         # every answered round trip [ns]
        self.unmatched = 0                             # answers to no pending request of ours

    def due(self, now_us: int) -> bool:
        """True when a request should be sent at our time now_us [us] (the first at once)."""
        return self._next_us is None or now_us >= self._next_us

    def request(self, now_us: int) -> int:
        """Note a request sent at our time now_us [us]; returns its ts1 [ns] (our time, for the packet)."""
        ts1_ns = int(now_us) * 1000
        self._pending.append(ts1_ns)
        self._next_us = int(now_us) + self.interval_us
        self.requests += 1
        return ts1_ns

    def on_reply(self, tc1_ns: int, ts1_ns: int, now_us: int) -> bool:
        """Take an answer (tc1, ts1) [ns] that arrived at our time now_us [us]. Returns False (and
        counts it) if ts1 is none of our pending requests, e.g. an answer to someone else's."""
        if ts1_ns not in self._pending:
            self.unmatched += 1
            return False
        self._pending.remove(ts1_ns)
        offset, rtt = timesync_offset_ns(int(now_us) * 1000, int(tc1_ns), int(ts1_ns))
        if rtt < 0:
            self.unmatched += 1
            return False
        self.rtt_ns.append(rtt)
        if self._recent:
            best_rtt, best_offset = min(self._recent)
            if abs(offset - best_offset) > (rtt + best_rtt) // 2 + self.step_tolerance_ns:
                self._recent.clear()               # the autopilot's clock stepped: the old exchanges are void
                self.steps += 1
        self._recent.append((rtt, offset))
        return True

    def request_now(self) -> None:
        """Make the next request due at once (the caller suspects the offset, e.g. the telemetry disagrees)."""
        self._next_us = None

    @property
    def offset_ns(self) -> int | None:
        """Autopilot clock minus ours [ns], from the recent exchange with the shortest round trip (None
        before the first answer)."""
        if not self._recent:
            return None
        return min(self._recent)[1]

    def autopilot_now_us(self, now_us: int) -> int | None:
        """The autopilot's clock at our time now_us [us] by TIMESYNC (None before the first answer)."""
        off = self.offset_ns
        return None if off is None else int(now_us) + off // 1000
