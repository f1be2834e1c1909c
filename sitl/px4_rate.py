"""Closed-loop body-rate response of real PX4 (SIH quadrotor), as the PX4 personality's rate loop.

Real PX4's rate loop, seen from a companion, is slower than the first-order τ = 0.05 s loop of the imitation and
has a dead time: its PID at the gyro rate, the control allocation, the motors' spin-up, the gyro filters and the
estimator all lie between a SET_ATTITUDE_TARGET and the rate the vehicle then reports. Flown on PX4 main with SIH,
a 0.5 rad/s roll-rate step started to answer after about 48 ms (ATTITUDE, over the link) and overshot to about
0.68 rad/s; fitted end to end on the companion's clock with first-order-plus-dead-time doublets, roll and pitch
came out at τ 56-65 ms, dead time 32-40 ms, gain 1.10-1.13, and yaw at τ 0.33 s, dead time 0.12 s.

The model here reproduces that shape per axis: the rate setpoint goes through a pure delay (a FIFO of rate-loop
ticks), then through a second-order reference model

    r'' = w_n^2 (w_sp(t - D) - r) - 2 zeta w_n r'

whose output ``r`` the body is then made to follow: the rate loop's rigid-body inverse
(:func:`sitl.loops.rate_loop_torque_nm`) with a fast first-order tracking lag ``tau_track`` on the setpoint
``r + tau_track r'`` (the reference's own acceleration as feed-forward, so the body follows ``r`` closely and a
rate it cannot reach, held on the ground, asks for no more than a first-order loop would; the mixer's saturation
still limits what is achieved). The
reference model is discretised exactly (zero-order hold of the delayed setpoint over a tick). Pure state machine:
no clock (ticks are counted by the caller), no messaging.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

__all__ = ["Px4RateResponse", "equivalent_lag_s", "mapping_lag_s"]


class Px4RateResponse:
    """Delay plus second-order reference model of the body rates, per axis (module docstring).

    Parameters
    ----------
    dt_s : float
        Rate-loop period [s] (> 0).
    delay_s : sequence of 3 float
        Dead time D per axis roll, pitch, yaw [s] (>= 0; rounded to whole ticks).
    natural_freq_rad_s : sequence of 3 float
        w_n per axis [rad/s] (> 0).
    damping : sequence of 3 float
        zeta per axis [-] (> 0).
    """

    def __init__(self, dt_s: float, delay_s, natural_freq_rad_s, damping) -> None:
        if not dt_s > 0.0:
            raise ValueError("the rate-loop period must be positive")
        self.dt_s = float(dt_s)
        self._n_delay = [max(0, int(round(float(d) / dt_s))) for d in delay_s]
        self._phi = []
        self._gam = []
        for wn, z in zip(natural_freq_rad_s, damping):
            wn, z = float(wn), float(z)
            if not (wn > 0.0 and z > 0.0 and math.isfinite(wn) and math.isfinite(z)):
                raise ValueError("natural frequency and damping must be positive")
            # x = (r, r'), x' = A x + B u; exact ZOH discretisation via the augmented exponential
            m = np.zeros((3, 3))
            m[0, 1] = 1.0
            m[1, 0], m[1, 1], m[1, 2] = -wn * wn, -2.0 * z * wn, wn * wn
            e = expm(m * dt_s)
            self._phi.append((float(e[0, 0]), float(e[0, 1]), float(e[1, 0]), float(e[1, 1])))
            self._gam.append((float(e[0, 2]), float(e[1, 2])))
        self._fifo: list[list[float]] = [[], [], []]
        self._x = [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]

    @property
    def delay_ticks(self) -> tuple:
        """Dead time per axis in rate-loop ticks."""
        return tuple(self._n_delay)

    def reset(self, rates_rad_s) -> None:
        """Start from rest at the given body rates (p, q, r) [rad/s]: the FIFO holds them, no acceleration."""
        for i in range(3):
            w = float(rates_rad_s[i])
            self._fifo[i] = [w] * self._n_delay[i]
            self._x[i] = [w, 0.0]

    def step(self, rates_sp_rad_s, lead_s: float = 0.0) -> tuple:
        """Advance one rate-loop tick with the setpoint (p, q, r) [rad/s]; returns the reference rates at the
        end of the tick plus ``lead_s`` times their derivative, FRD [rad/s] (``lead_s`` = 0: the reference)."""
        out = []
        for i in range(3):
            fifo = self._fifo[i]
            u = float(rates_sp_rad_s[i])
            if fifo:
                fifo.append(u)
                u = fifo.pop(0)
            a, b, c, d = self._phi[i]
            g0, g1 = self._gam[i]
            r, rd = self._x[i]
            r, rd = a * r + b * rd + g0 * u, c * r + d * rd + g1 * u
            self._x[i] = [r, rd]
            out.append(r + lead_s * rd)
        return tuple(out)


def equivalent_lag_s(delay_s: float, natural_freq_rad_s: float, damping: float) -> float:
    """First-order lag with the same mean response time as dead time + second order [s]: D + 2 zeta / w_n
    (the mean of the second-order impulse response is 2 zeta / w_n)."""
    return float(delay_s) + 2.0 * float(damping) / float(natural_freq_rad_s)


def mapping_lag_s(sitl_cfg) -> float:
    """The rate-loop lag a companion's rate mapping should assume for the bundled SITL [s].

    The PX4 personality with ``sitl.px4.rate_model`` 'px4': :func:`equivalent_lag_s` averaged over roll and
    pitch (yaw is slower and matters less to the position loops); otherwise the first-order
    ``inner_loops.rate_time_constant_s``.
    """
    px = sitl_cfg.px4
    if sitl_cfg.autopilot == "px4" and px.rate_model == "px4":
        return 0.5 * sum(equivalent_lag_s(px.rate_delay_s[i], px.rate_natural_freq_rad_s[i], px.rate_damping[i])
                         for i in (0, 1))
    return sitl_cfg.inner_loops.rate_time_constant_s
