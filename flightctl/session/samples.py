"""From a flight session's samples to its core: the FlightCore made, the samples released to it.

:func:`flight_core` makes the core (estimator, guidance, controller) at the first tick that knows the vehicle's
local position and heading; :func:`warm_up` compiles its kernels before the link matters. The mixin of
:class:`flightctl.session.flight.FlightSession` drops a link's stale backlog before the filter starts and
releases the pending samples older than the fusion horizon (all of them in lockstep), in time order.
"""

from __future__ import annotations

from bisect import bisect_right
from operator import attrgetter

from flightctl.autopilots import ardupilot as apm
from flightctl.control import mapping_kernel, smc_kernel
from flightctl.core import FlightCore
from flightctl.estimation import kalman, sensor_kernels
from flightctl.guidance import segments
from flightctl.session.options import ATTITUDE_OUTPUT_GAINS, STALE_BACKLOG_US
from flightctl.types import AttitudeSample

_T_US = attrgetter("t_us")


def flight_core(cfg, estimator: str, profile: str | None, output: str, pending, origin_ned_m, newest_t_us: int,
                switching: str | None = None, ardupilot: bool = False, explicit=()) -> FlightCore:
    """The FlightCore of a flight over MAVLink, made at the first tick that knows the vehicle's local position.

    Parameters
    ----------
    cfg : Config; estimator : 'kf' | 'measured' | 'sensor_ekf'; profile : mission profile name (None = default);
    output : 'rates' | 'attitude' | 'actuator'; switching : switching-law override (None = params).
    pending : the samples received so far and not yet fused (their timestamps [us], autopilot clock).
    origin_ned_m : the first LOCAL_POSITION_NED position, NED [m]: the mission's start point.
    newest_t_us : timestamp of the newest sample received [us] (autopilot clock).
    ardupilot : the vehicle is an ArduPilot one (its rules for the tilt's heading and the outer loop's gains:
        flightctl.autopilots.ardupilot). explicit : the flight's --set overrides (they win over those rules).

    The heading is the newest pending attitude sample's yaw [rad] (else the profile's); mission time 0 is
    put far in the future until :meth:`FlightCore.start_mission`; the filter starts at the oldest pending
    sample. The companion and the study's MAVLink runner (:mod:`flightctl.simulate_mavlink`) both use this.
    """
    if ardupilot and output != "attitude" and apm.softened_outer_loop(output):
        # (attitude output has them already, from its options)
        cfg = apm.with_overrides(cfg, ATTITUDE_OUTPUT_GAINS, explicit)
    yaw0 = None
    att = [e for e in pending if isinstance(e, AttitudeSample)]
    if att:
        yaw0 = att[-1].euler_rad[2]
    core = FlightCore(cfg, estimator, switching, profile=profile, t0_us=newest_t_us + 10**12,
                      origin_ned_m=origin_ned_m, yaw0_rad=yaw0)
    core.estimator.t_us = min(e.t_us for e in pending) if pending else newest_t_us
    # an attitude setpoint is (roll_d, pitch_d, psi_d) as a whole: resolve the tilt about psi_d
    core.controller.tilt_at_commanded_heading = (apm.tilt_at_commanded_heading(output) if ardupilot
                                                 else output == "attitude")
    return core


def warm_up(cfg, estimator: str) -> None:
    """Compile (or load from numba's cache) the estimator's and the controller's kernels: ~20 s once per
    install, ~0.5 s later. A driver does this before the link matters, not at the first estimator step."""
    if estimator == "kf":
        kalman.warm_up(cfg.estimator, cfg.vehicle)
    elif estimator == "sensor_ekf":
        sensor_kernels.warm_up()
    smc_kernel.warm_up()
    segments.warm_up()
    mapping_kernel.warm_up()


class CoreSamples:
    """The core and its samples in a :class:`~flightctl.session.flight.FlightSession` (module docstring)."""

    def _release_samples(self) -> list:
        """Samples due for fusion. Lockstep: all of them. A live link: those older than the newest
        by ``reorder_s`` (the fusion horizon), so datagrams delayed by jitter are fused in timestamp
        order rather than dropped as late; the controller uses the estimate extrapolated to now."""
        pending = self.pending
        if self._lockstep or self.opts.reorder_s <= 0 or not pending:
            self.pending = []
            self._pending_sorted = True
            return pending
        # the newest sample received is pending (with a horizon > 0 it is never due), so this is
        # max(t_us of pending) - horizon
        cutoff = self.ap_clock[0] - self._reorder_us
        if self._pending_sorted:           # (the usual case, e.g. a replayed log): the due ones are a prefix
            k = bisect_right(pending, cutoff, key=_T_US)
            self.pending = pending[k:]
            return pending[:k]
        times = [e.t_us for e in pending]
        keep = [t for t in times if t > cutoff]
        self._pending_sorted = keep == sorted(keep)
        self.pending = [e for e, t in zip(pending, times) if t > cutoff]
        return [e for e, t in zip(pending, times) if t <= cutoff]

    def _maybe_make_core(self) -> None:
        if self.origin is None or self.ap_clock is None:
            return
        if self.opts.estimator != "sensor_ekf" and "AttitudeSample" not in self.last_t_us:
            # the mission's heading is the vehicle's (the newest attitude): without one yet it would be the
            # profile's, and the vehicle would turn to it at take-off (a position may come first, e.g. a
            # stream another client asked for)
            return
        # A link's backlog: ArduPilot keeps writing a TCP/serial port while no client reads it, and a new client
        # first gets those old bytes (seconds-old samples). The filter must not start from them (an 11 s
        # prediction on the ground overflowed its covariance), nor the mission from an old position.
        cutoff = self.ap_clock[0] - STALE_BACKLOG_US
        if any(e.t_us < cutoff for e in self.pending):
            self.pending = [e for e in self.pending if e.t_us >= cutoff]
            self._pending_sorted = all(a.t_us <= b.t_us for a, b in zip(self.pending, self.pending[1:]))
            if self.pos_ned is not None:
                self.origin = self.pos_ned
        self.core = self._new_core()

    def _new_core(self) -> FlightCore:
        """A new FlightCore from the pending samples and the mission's start point (:func:`flight_core`)."""
        return flight_core(self.cfg, self.opts.estimator, self.opts.profile, self.opts.output, self.pending,
                           self.origin, self.ap_clock[0], switching=self.opts.switching, ardupilot=self._ardupilot,
                           explicit=self.opts.param_overrides)
