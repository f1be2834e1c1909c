"""The autopilot's clock as a live driver knows it: TIMESYNC, else the telemetry clock (sans-IO: times passed in).

A driver hands the flight session the autopilot's time of each tick (``FlightSession.tick(now_us,
autopilot_now_us)``). In lockstep that is the simulator's period marker. On a live link it is this module's:

* ``clock='timesync'`` (the default): our clock plus the offset of TIMESYNC exchanges, one request a second
  (:class:`flightctl.mavlink.timesync.TimesyncEstimator`: the quickest of the last 16 round trips), once the
  autopilot has answered one;
* ``clock='telemetry'``, or before the first answer: the telemetry clock, the newest message timestamp plus the
  time since it came, which runs behind by the downlink's delay (measured here: ``lag_us``;
  docs/real-drone.md §6).

The tick's time is kept increasing: a quicker round trip may move the offset back a little.

The same round trips measure the link's delay (:func:`one_way_delay_us`), which the failsafe's link-delay row
and the pre-arm check act on (flightctl.safety.failsafe). Once a second is too slow to see a link slowing down
in flight in time (from 100 ms of one-way delay the estimate ran away 1.3-2 s after the onset, before the
second slow round trip: docs/reliability.md), and a faster schedule would change what a replay of an earlier
recording must send. So the telemetry's own age on the TIMESYNC clock (``probe_lag_us``: the newest sample's
timestamp against the autopilot's time now) asks for a round trip at once, at most four a second, while it is
over the bound: a round trip, not that age, decides (a step of the autopilot's clock, as after a freeze of a
paused SITL, ages the telemetry just as a slower link would until TIMESYNC follows it).
"""

from __future__ import annotations

import numpy as np

from flightctl.mavlink.timesync import TimesyncEstimator

#: time between two scheduled TIMESYNC requests [us] (module docstring)
TIMESYNC_INTERVAL_US = 1_000_000
#: shortest time between two extra requests while the telemetry looks late (module docstring) [us]
PROBE_INTERVAL_US = 250_000
#: round trips the link delay is taken from: the quickest of the last two (a freeze or a host's hiccup
#: slows one exchange; a slower link, all of them) [-]
DELAY_WINDOW = 2


def one_way_delay_us(rtt_ns, window: int = DELAY_WINDOW) -> int | None:
    """The link's one-way delay [us]: half the quickest of the last ``window`` TIMESYNC round trips [ns] (newest
    last; a symmetric link: queueing only adds delay), None without any. Unlike the telemetry's age on the
    TIMESYNC clock, a round trip cannot be faked by a step of the autopilot's clock (e.g. after a freeze)."""
    recent = list(rtt_ns[-window:])
    return int(min(recent) // 2000) if recent else None


class AutopilotClock:
    """The autopilot's clock of a live link (module docstring).

    Parameters
    ----------
    mode : 'timesync' | 'telemetry'.
    wall_offset_us : Unix time of the driver's clock 0 [us]: TIMESYNC times are Unix time, the .tlog records'
        base, so that a replay of the recording sends the same bytes.
    probe_lag_us : telemetry older than this on the TIMESYNC clock asks for a round trip at once (module
        docstring) [us]; None: only the scheduled ones.
    """

    def __init__(self, mode: str, wall_offset_us: int, probe_lag_us: int | None = None) -> None:
        self.mode = mode
        self.probe_lag_us = probe_lag_us
        self._probe_us: int | None = None        # our time of the last extra request [us]
        self.probes = 0                          # extra requests sent
        self.wall_offset_us = int(wall_offset_us)
        self.timesync = TimesyncEstimator(interval_us=TIMESYNC_INTERVAL_US)
        #: how far the telemetry clock ran behind the TIMESYNC one at each answer [us]
        self.lag_us: list = []

    def request(self, now_us: int, telemetry_now_us: int | None = None) -> int | None:
        """The ts1 [ns] of the TIMESYNC request due at our clock snapshot now_us [us], or None: one a second, and
        at most every ``PROBE_INTERVAL_US`` while the telemetry clock then, ``telemetry_now_us`` [us], runs behind
        the TIMESYNC one by more than ``probe_lag_us`` (module docstring)."""
        unix_us = self.wall_offset_us + now_us
        ts = self.timesync
        if (self.probe_lag_us is not None and telemetry_now_us is not None and ts.offset_ns is not None
                and ts.autopilot_now_us(unix_us) - telemetry_now_us > self.probe_lag_us
                and (self._probe_us is None or now_us - self._probe_us >= PROBE_INTERVAL_US)
                and not ts.due(unix_us)):
            self._probe_us = now_us
            self.probes += 1
            ts.request_now()
        return ts.request(unix_us) if ts.due(unix_us) else None

    def on_timesync(self, tc1_ns: int, ts1_ns: int, now_us: int, telemetry_now_us: int | None) -> None:
        """A TIMESYNC that came at our snapshot now_us [us]: an answer to one of our requests (tc1 > 0) moves
        the offset; ``telemetry_now_us``: the telemetry clock then [us] (None: no telemetry yet), for the lag."""
        unix_us = self.wall_offset_us + now_us
        if tc1_ns > 0 and self.timesync.on_reply(tc1_ns, ts1_ns, unix_us) and telemetry_now_us is not None:
            self.lag_us.append(self.timesync.autopilot_now_us(unix_us) - telemetry_now_us)

    def delay_us(self) -> int | None:
        """The link's one-way delay now [us] (:func:`one_way_delay_us`), None before the first answer."""
        return one_way_delay_us(self.timesync.rtt_ns)

    def tick_time_us(self, now_us: int, telemetry_now_us: int | None, last_tick_us: int | None) -> int | None:
        """The autopilot's time [us] of a tick at our snapshot now_us [us] (None: no telemetry yet), later than
        the last control tick's, ``last_tick_us`` [us] (None: none yet)."""
        if telemetry_now_us is None:
            return None
        if self.mode == "timesync" and self.timesync.offset_ns is not None:
            t_us = self.timesync.autopilot_now_us(self.wall_offset_us + now_us)
        else:
            t_us = telemetry_now_us
        if last_tick_us is not None and t_us <= last_tick_us:
            t_us = last_tick_us + 1
        return t_us

    def summary(self) -> dict:
        """TIMESYNC figures: requests and replies, round trip p50 / max [ms], the clock offset (autopilot minus
        companion) [ms] and how far the telemetry clock ran behind, p50 / max [ms] (None without replies)."""
        ts = self.timesync
        rtt = np.asarray(ts.rtt_ns, dtype=float) * 1e-6
        lag = np.asarray(self.lag_us, dtype=float) * 1e-3
        return {"clock": "timesync" if self.mode == "timesync" and ts.rtt_ns else "telemetry",
                "requests": ts.requests, "replies": len(ts.rtt_ns), "unmatched": ts.unmatched, "clock_steps": ts.steps,
                "rtt_ms_p50": float(np.median(rtt)) if rtt.size else None,
                "rtt_ms_max": float(rtt.max()) if rtt.size else None,
                "offset_ms": None if ts.offset_ns is None else ts.offset_ns * 1e-6,
                "telemetry_clock_lag_ms_p50": float(np.median(lag)) if lag.size else None,
                "telemetry_clock_lag_ms_max": float(lag.max()) if lag.size else None}


#: the TIMESYNC figures of a lockstep flight (no requests: simulation time is the period marker)
LOCKSTEP_SUMMARY = {"clock": "lockstep", "requests": 0, "replies": 0, "unmatched": 0, "clock_steps": 0,
                    "rtt_ms_p50": None, "rtt_ms_max": None, "offset_ms": None, "telemetry_clock_lag_ms_p50": None,
                    "telemetry_clock_lag_ms_max": None}
