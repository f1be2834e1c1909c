"""FlightCore: estimator + guidance + sliding-mode controller, with no I/O.

The one core every way of running uses (in-process study, SITL over MAVLink, live, replay): it takes
typed samples with their timestamps and the actuator feedback, and on each control tick returns the
estimate, the reference and U1..U4. Time is passed in (``t_us``), never read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightctl.control.controller import SmcController
from flightctl.estimation.kalman import KalmanEstimator
from flightctl.estimation.measured import MeasuredEstimator
from flightctl.estimation.names import canonical
from flightctl.estimation.protocols import Extrapolating, Predicting
from flightctl.frozen import maker
from flightctl.guidance.mission import MissionReference
from flightctl.types import ControlOutput, Estimate, Reference



def _shifted(profile, origin_ned_m):
    """The profile moved so that its start point is origin_ned_m (NED [m]); None = unchanged."""
    if origin_ned_m is None:
        return profile
    from dataclasses import replace

    delta = tuple(o - s for o, s in zip(origin_ned_m, profile.start_ned_m))
    segs = tuple(replace(seg, target_ned_m=tuple(t + d for t, d in zip(seg.target_ned_m, delta)))
                 if seg.target_ned_m is not None else seg for seg in profile.segments)
    return replace(profile, start_ned_m=tuple(origin_ned_m), segments=segs)


@dataclass(frozen=True, slots=True)
class Tick:
    """One control tick's result: mission time [s], estimate, reference and controller output."""

    t_s: float
    est: Estimate
    ref: Reference
    out: ControlOutput


_make_tick = maker(Tick)        # Tick(t_s, est, ref, out), at half the cost (flightctl.frozen)


class FlightCore:
    """The control stack for one mission.

    Parameters
    ----------
    cfg : Config (flightctl.config) — vehicle, controller, estimator, mission.
    estimator : 'kf' (the paper's Kalman filters on the autopilot's attitude and position), 'measured'
        (the latest measurements, the paper's configuration (a)) or 'sensor_ekf' (raw sensors: an attitude EKF
        on gyro, accelerometer and magnetometer, altitude from barometer plus accelerometer;
        :mod:`flightctl.estimation.sensor_ekf`); the old names 'none' and 'raw' with a FutureWarning
        (:mod:`flightctl.estimation.names`).
    switching : override of the controller's switching law (None = params).
    profile : mission profile name (None = the params' default).
    t0_us : timestamp of mission time 0 [us] (see :meth:`start_mission`).
    origin_ned_m : where the mission's start point really is, NED [m] (a live vehicle's local
        position on the pad); the whole profile is shifted by origin - profile start. None = as
        written in the profile.
    yaw0_rad : the vehicle's heading at the start [rad] (None = the profile's heading).
    """

    def __init__(self, cfg, estimator: str = "kf", switching: str | None = None,
                 profile: str | None = None, t0_us: int = 0, origin_ned_m=None, yaw0_rad: float | None = None) -> None:
        estimator = canonical(estimator)
        self.cfg = cfg
        self.profile = _shifted(cfg.mission.profiles[profile or cfg.mission.default], origin_ned_m)
        ctrl_cfg = cfg.controller
        if switching is not None:
            from dataclasses import replace
            ctrl_cfg = replace(ctrl_cfg, switching=switching)
        self.mission = MissionReference(self.profile, cfg.vehicle, yaw0_rad)
        yaw0 = math.radians(self.profile.heading_deg) if yaw0_rad is None else yaw0_rad
        start = tuple(self.profile.start_ned_m)
        if estimator == "kf":
            self.estimator = KalmanEstimator(cfg.estimator, cfg.vehicle, start, yaw0, t0_us, on_ground=True)
        elif estimator == "sensor_ekf":
            from flightctl.estimation.sensor_ekf import SensorEstimator

            self.estimator = SensorEstimator(cfg.estimator.sensor_ekf, start, yaw0, t0_us)
        else:
            self.estimator = MeasuredEstimator(start, yaw0, t0_us, start_measured=origin_ned_m is not None)
        #: what the estimator can do besides estimate(): propagate itself, extrapolate its estimate
        self._predicts = isinstance(self.estimator, Predicting)
        self._extrapolates = isinstance(self.estimator, Extrapolating)
        land = [s for s in self.profile.segments if s.kind == "land"]
        idle_below = land[0].idle_below_m if land else 0.05
        self.controller = SmcController(ctrl_cfg, cfg.vehicle, idle_below, use_disturbance=(estimator != "measured"),
                                        ground_down_m=start[2])
        self.t0_us = t0_us
        self.dt_s = 1.0 / cfg.sim.control_rate_hz
        self.omega_r = 0.0

    def start_mission(self, t0_us: int) -> None:
        """Set mission time 0 to t0_us [us] (e.g. when the autopilot enters offboard)."""
        self.t0_us = int(t0_us)
        self.controller.reset()

    def on_samples(self, samples) -> None:
        """Feed sensor samples (ImuSample, AttitudeSample, PositionSample, BaroSample)."""
        self.estimator.process(samples)

    def on_actuators(self, u_applied: tuple, omega_r_rad_s: float, t_us: int | None = None) -> None:
        """Feed the applied (U1 [N], U2..U4 [N m]) and Omega_r [rad/s] (actuator feedback), in force from
        t_us [us] on (None: from the filter time; a live link passes the tick's time, which is ahead of
        a filter held at its fusion horizon)."""
        self.estimator.set_actuators(u_applied, omega_r_rad_s, t_us)
        self.omega_r = omega_r_rad_s

    def step(self, t_us: int, predict: bool = True) -> Tick:
        """Run one control tick at time t_us [us].

        With ``predict`` the filter itself is propagated to t_us. A live link passes False: the
        filter then stays at its fusion horizon (so that telemetry delayed by jitter can still be
        fused in timestamp order) and the controller acts on the estimate extrapolated to t_us."""
        estimator = self.estimator
        if predict:
            if self._predicts:
                estimator.predict_to(t_us)
            est = estimator.estimate()
        elif self._extrapolates:
            est = estimator.estimate_at(t_us)
        else:
            est = estimator.estimate()
        t_s = (t_us - self.t0_us) * 1e-6
        ref = self.mission.reference(t_s)
        out = self.controller.update(est, ref, self.omega_r, self.dt_s)
        return _make_tick(t_s, est, ref, out)
