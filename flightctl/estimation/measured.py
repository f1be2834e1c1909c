"""The `measured` estimator, configuration (a) of the paper's study: the controller on the latest measurements
(docs/model.md §7).

Position, altitude and angles are the latest samples (zero-order hold); velocities are backward
finite differences of consecutive position/baro samples; Euler rates are W(eta) times the gyro.
There is no disturbance estimate (w = 0).
"""

from __future__ import annotations

from flightctl.frames import body_rates_to_euler_rates
from flightctl.types import AttitudeSample, BaroSample, Estimate, ImuSample, PositionSample


class MeasuredEstimator:
    """Latest-sample estimator (`measured`) with the same interface as KalmanEstimator."""

    def __init__(self, start_ned_m=(0.0, 0.0, 0.0), yaw0_rad: float = 0.0, t0_us: int = 0,
                 start_measured: bool = False) -> None:
        self.t_us = t0_us
        #: the start point is a measured position (a live vehicle's local position on the pad), not the
        #: profile's: the 'estimate' holds a real position from the first tick
        self._start_measured = bool(start_measured)
        self.pos = list(start_ned_m)
        self.vel = [0.0, 0.0, 0.0]
        self.euler = (0.0, 0.0, yaw0_rad)
        self.rates = (0.0, 0.0, 0.0)
        self._last_pos = None
        self._last_baro = None
        self.rejected: dict = {}
        self.late = 0
        self.duplicates = 0                    # (it keeps the newest of each kind: nothing is a duplicate)

    def set_actuators(self, u_applied, omega_r_rad_s, t_us=None) -> None:
        """Unused: raw measurements need no model input."""

    def process(self, samples) -> None:
        """Take the latest samples, in timestamp order."""
        for s in sorted(samples, key=lambda s: s.t_us):
            self.t_us = max(self.t_us, s.t_us)
            if isinstance(s, AttitudeSample):
                self.euler = s.euler_rad
            elif isinstance(s, ImuSample):
                p, q, r = s.gyro_frd_rad_s
                self.rates = body_rates_to_euler_rates(self.euler[0], self.euler[1], p, q, r)
            elif isinstance(s, PositionSample):
                if self._last_pos is not None and s.t_us > self._last_pos[0]:
                    dt = (s.t_us - self._last_pos[0]) * 1e-6
                    self.vel[0] = (s.north_m - self._last_pos[1]) / dt
                    self.vel[1] = (s.east_m - self._last_pos[2]) / dt
                self._last_pos = (s.t_us, s.north_m, s.east_m)
                self.pos[0], self.pos[1] = s.north_m, s.east_m
            elif isinstance(s, BaroSample):
                d = -s.alt_m
                if self._last_baro is not None and s.t_us > self._last_baro[0]:
                    self.vel[2] = (d - self._last_baro[1]) / ((s.t_us - self._last_baro[0]) * 1e-6)
                self._last_baro = (s.t_us, d)
                self.pos[2] = d

    def converged(self, in_flight: bool) -> bool:
        """Raw measurements have no convergence: ready once a position was seen (the measured start point
        counts: a filter rebuilt on the pad from the newest position must not read as 'not converged' for
        the few ticks until the next sample is due, which the failsafe lands)."""
        return self._last_pos is not None or self._start_measured or in_flight

    def estimate(self) -> Estimate:
        """The latest raw values as an Estimate."""
        return Estimate(self.t_us, tuple(self.pos), tuple(self.vel), (0.0, 0.0, 0.0), tuple(self.euler), tuple(self.rates))
