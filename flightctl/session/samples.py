"""From a flight session's samples to its core: the FlightCore made, the samples released to it.

:func:`flight_core` makes the core (estimator, guidance, controller) at the first tick that knows the vehicle's
local position and heading; :func:`warm_up` compiles its kernels before the link matters.
:class:`SampleQueue` keeps the samples received and not yet fused, each kind's newest time and the telemetry
clock's base; it drops a link's stale backlog before the filter starts and releases the pending samples older than the
fusion horizon (all of them in lockstep), in time order.
"""

from __future__ import annotations

from bisect import bisect_right
from functools import lru_cache
from operator import attrgetter

from flightctl.autopilots import ardupilot as apm
from flightctl.autopilots import px4 as px4_rules
from flightctl.config import ConfigError, bundled_params_dir, default_params_dir, load_config
from flightctl.control import mapping_kernel, smc_kernel
from flightctl.core import FlightCore
from flightctl.estimation import kalman, sensor_kernels
from flightctl.guidance import segments
from flightctl.session.options import ATTITUDE_OUTPUT_GAINS, STALE_BACKLOG_US
from flightctl.types import AttitudeSample

_T_US = attrgetter("t_us")


def flight_config(cfg, output: str, ardupilot: bool = False, px4: bool = False, explicit=()):
    """``cfg`` with the autopilot's rules for ``output`` applied (the flight's --set overrides ``explicit`` win):
    ArduPilot's rates output, flown by its attitude controller, takes attitude output's slower outer loop
    (flightctl.autopilots.ardupilot; attitude output has it already, from its options); PX4's rates output with
    the default params' controller (not a file given for the flight) takes the gains for PX4's rate loop
    (:data:`flightctl.autopilots.px4.RATE_LOOP_GAINS`), each one still at its default value."""
    if ardupilot and output != "attitude" and apm.softened_outer_loop(output):
        return apm.with_overrides(cfg, ATTITUDE_OUTPUT_GAINS, explicit)
    if px4 and px4_rules.flies_rate_loop_gains(output, cfg.sources.get("controller"), _default_controllers()):
        # only the gains still at the default params' values: one changed anywhere (--set, a campaign's
        # overrides) is the user's, and wins
        base = _default_config()
        unchanged = [o for o in px4_rules.RATE_LOOP_GAINS
                     if _dotted(cfg, o.split("=", 1)[0]) == _dotted(base, o.split("=", 1)[0])]
        return apm.with_overrides(cfg, unchanged, explicit)
    return cfg


def _default_controllers() -> tuple:
    """The default params' controller files: the params directory's and the installed package's (none that
    cannot be found: a broken or zipped install has no bundled directory, so no controller came from it)."""
    out = []
    for where in (default_params_dir, bundled_params_dir):
        try:
            out.append(where() / "controller.yaml")
        except ConfigError:
            pass
    return tuple(out)


@lru_cache(maxsize=1)
def _default_config():
    """The default params' Config (what a key holds when nobody changed it)."""
    return load_config()


def _dotted(cfg, key: str):
    """The value of ``key`` ("controller.axes.roll.k") in ``cfg``."""
    v = cfg
    for part in key.split("."):
        v = getattr(v, part)
    return v


def flight_core(cfg, estimator: str, profile: str | None, output: str, pending, origin_ned_m, newest_t_us: int,
                switching: str | None = None, ardupilot: bool = False, explicit=(), px4: bool = False) -> FlightCore:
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
    px4 : the vehicle is a PX4 one (its rate loop's gains: :func:`flight_config`).

    The heading is the newest pending attitude sample's yaw [rad] (else the profile's); mission time 0 is
    put far in the future until :meth:`FlightCore.start_mission`; the filter starts at the oldest pending
    sample. The companion and the study's MAVLink runner (:mod:`flightctl.simulate_mavlink`) both use this.
    """
    cfg = flight_config(cfg, output, ardupilot, px4, explicit)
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


class SampleQueue:
    """The samples received and not yet fused, and each kind's newest time (module docstring). No I/O: the
    driver's clock snapshot at each sample's arrival is passed in.

    Parameters
    ----------
    reorder_us : the fusion horizon on a live link [us] (0: every sample is due at once, as in lockstep).
    """

    def __init__(self, reorder_us: int = 0) -> None:
        self.reorder_us = reorder_us
        self.pending: list = []
        #: the pending samples are in time order (each arrived no older than the newest before it)
        self.in_order = True
        #: sample kind -> (newest message timestamp [us, autopilot clock], its arrival snapshot [us])
        self.last_t_us: dict = {}
        #: (autopilot t_us, arrival snapshot [us]) of the newest sample (None before any): the telemetry clock
        #: is its time plus the time since it came (FlightSession.telemetry_clock_us)
        self.ap_clock = None

    def take(self, e, name: str, now_us: int) -> None:
        """A sample of kind ``name`` arrived at the snapshot now_us [us]: pending for the estimator; its kind's
        newest time and the telemetry clock (the newest sample time, with its arrival)."""
        t = e.t_us
        self.last_t_us[name] = (t, now_us)
        ap = self.ap_clock
        if ap is None or t >= ap[0]:
            self.ap_clock = (t, now_us)
        else:
            self.in_order = False      # older than a sample before it (:meth:`release`)
        self.pending.append(e)

    def release(self, every: bool) -> list:
        """Samples due for fusion: all of them when ``every`` (lockstep, or no horizon); else those older
        than the newest by the horizon, so that datagrams delayed by jitter are fused in timestamp order rather
        than dropped as late (the controller uses the estimate extrapolated to now)."""
        pending = self.pending
        if every or not pending:
            self.pending = []
            self.in_order = True
            return pending
        # the newest sample received is pending (with a horizon > 0 it is never due), so this is
        # max(t_us of pending) - horizon
        cutoff = self.ap_clock[0] - self.reorder_us
        if self.in_order:            # (the usual case, e.g. a replayed log): the due ones are a prefix
            k = bisect_right(pending, cutoff, key=_T_US)
            self.pending = pending[k:]
            return pending[:k]
        times = [e.t_us for e in pending]
        keep = [t for t in times if t > cutoff]
        self.in_order = keep == sorted(keep)
        self.pending = [e for e, t in zip(pending, times) if t > cutoff]
        return [e for e, t in zip(pending, times) if t <= cutoff]

    def drop_backlog(self) -> bool:
        """Drop the samples older than the newest by STALE_BACKLOG_US (a link's backlog: ArduPilot keeps writing
        a TCP/serial port while no client reads it, and a new client first gets those old bytes); True if any."""
        cutoff = self.ap_clock[0] - STALE_BACKLOG_US
        if not any(e.t_us < cutoff for e in self.pending):
            return False
        self.pending = [e for e in self.pending if e.t_us >= cutoff]
        self.in_order = all(a.t_us <= b.t_us for a, b in zip(self.pending, self.pending[1:]))
        return True

    def ages_s(self, kind_a: str, kind_b: str, ap_now_us: int | None, now_us: int, on_sim_time: bool) -> tuple:
        """Ages [s] of the newest samples of two kinds (None: none yet, or no autopilot clock): on simulation
        time (lockstep: against the autopilot's clock now, ``ap_now_us`` [us]), else since their arrival
        (against the snapshot now_us [us])."""
        if ap_now_us is None:
            return None, None
        last = self.last_t_us
        va, vb = last.get(kind_a), last.get(kind_b)
        if on_sim_time:
            return (None if va is None else max(0.0, (ap_now_us - va[0]) * 1e-6),
                    None if vb is None else max(0.0, (ap_now_us - vb[0]) * 1e-6))
        return None if va is None else (now_us - va[1]) * 1e-6, None if vb is None else (now_us - vb[1]) * 1e-6
