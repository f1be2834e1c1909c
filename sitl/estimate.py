"""The emulated autopilot's fused position estimate, as it reports it (LOCAL_POSITION_NED, GLOBAL_POSITION_INT).

A real autopilot does not report its raw sensors as its position: LOCAL_POSITION_NED is its EKF's output, which
blends the IMU with GPS and the barometer. Recorded on ArduCopter SITL, that output is smooth: its position
moves by about 0.1 mm from one 50 Hz sample to the next beyond what its velocity explains, its velocity is
consistent with its position to a few mm/s, and on the pad it holds still to 0.03 mm. The barometer and the
position sensor of the simulator are noisier by two orders of magnitude (5 cm and 2 cm of white noise).

The model: the estimate is the truth plus the sensors' error low-passed twice, per axis (north, east, altitude),
each stage with half the time constant ``tau`` (a = 1 - exp(-2 dt / tau)),

    f_k = f_{k-1} + a (sensor_k - truth_k - f_{k-1}),     e_k = e_{k-1} + a (f_k - e_{k-1}),

and the reported velocity is the true velocity plus the rate of change of ``e``, so that position and velocity
agree as an EKF's do (two stages, so that this rate is smooth too: with one, it would be white noise of
a sigma / dt, ten times the velocity noise ArduCopter shows). The estimate therefore follows a sensor's bias
(slowly, as an EKF trusts its sensors over time) but not its white noise or its spikes. A sample that dropped
out (None) leaves the error where it was. Pure state machine: time is passed in; no randomness of its own.
"""

from __future__ import annotations

import math

__all__ = ["FusedEstimate"]


class FusedEstimate:
    """Low-passed sensor error on top of the truth (module docstring).

    Parameters
    ----------
    tau_s : float
        Time constant of the error's low pass [s] (> 0).
    """

    def __init__(self, tau_s: float) -> None:
        if not (tau_s > 0.0 and math.isfinite(tau_s)):
            raise ValueError("the estimate's time constant must be positive and finite")
        self.tau_s = float(tau_s)
        self._err = None                 # (north, east, up) error reported, second stage [m]
        self._f = None                   # first stage [m]
        self._t_us = None

    def update(self, t_us: int, truth_neu_m, truth_vel_ned_m_s, sensed_neu_m) -> tuple:
        """One estimate at ``t_us`` [us].

        Parameters
        ----------
        truth_neu_m : (north, east, up) [m]
            True position (up = altitude above the origin, positive up).
        truth_vel_ned_m_s : (vn, ve, vd) [m/s]
            True NED velocity.
        sensed_neu_m : (north or None, east or None, up or None) [m]
            The newest sensor samples (position sensor north/east, barometric altitude); None where a sample
            dropped out.

        Returns
        -------
        ((north, east, up) [m], (vn, ve, vd) [m/s])
            The reported position (NED north/east, altitude up) and NED velocity.
        """
        if self._err is None:
            # the estimate starts on the truth (the origin is where the EKF started) and then takes on the
            # sensors' error over tau
            self._err = self._f = (0.0, 0.0, 0.0)
            self._t_us = int(t_us)
            return self._output(truth_neu_m, truth_vel_ned_m_s, (0.0, 0.0, 0.0))
        dt_s = (int(t_us) - self._t_us) * 1e-6
        self._t_us = int(t_us)
        if dt_s <= 0.0:
            return self._output(truth_neu_m, truth_vel_ned_m_s, (0.0, 0.0, 0.0))
        a = 1.0 - math.exp(-2.0 * dt_s / self.tau_s)
        self._f = tuple(f if s is None else f + a * (s - tr - f)
                        for f, s, tr in zip(self._f, sensed_neu_m, truth_neu_m))
        new = tuple(e + a * (f - e) for e, f in zip(self._err, self._f))
        rate = tuple((n - e) / dt_s for n, e in zip(new, self._err))
        self._err = new
        return self._output(truth_neu_m, truth_vel_ned_m_s, rate)

    def _output(self, truth_neu_m, truth_vel_ned_m_s, err_rate) -> tuple:
        e = self._err
        pos = (truth_neu_m[0] + e[0], truth_neu_m[1] + e[1], truth_neu_m[2] + e[2])
        vel = (truth_vel_ned_m_s[0] + err_rate[0], truth_vel_ned_m_s[1] + err_rate[1],
               truth_vel_ned_m_s[2] - err_rate[2])           # (the up error's rate is a down velocity's minus)
        return pos, vel
