"""The thrust scale: how much more (or less) the vehicle accelerates per newton of thrust than the design model says.

A vehicle whose true mass (or thrust coefficient) differs from the configured one by a factor accelerates by
k * U1 / m along its thrust axis, with m the configured mass and k = m / m_true (times the thrust coefficient's
error). The translational filter's unmodelled acceleration w cannot stand in for it: w is a slow random walk,
while the error k U1 / m - U1 / m moves with the thrust (10 to 21 N in the climb), so w lags it on every change of
thrust, the lag goes into the velocity estimate, and the estimate then runs centimetres off the truth for
seconds (20 % lighter: 2-3 cm above it from 1 to 3 s; 20 % heavier: 4-7 cm for 8 s).

k itself is observable directly and fast: the accelerometer measures the specific force, and along the body z
axis that is the thrust per mass plus the small body-z share of the linear drag, whatever the attitude:

    f_z = -k U1 / m + (drag acceleration)_z + noise          [m/s^2, FRD]

so a scalar Kalman filter with a wide prior and no (or little) process noise learns k from the thrust the
companion applies and the accelerometer, within about a tenth of a second of flight (each 200 Hz sample with a
0.2-0.3 m/s^2 accelerometer at hover thrust carries k to about 3 %). It runs only in flight: on the pad the
ground reaction is part of the specific force. The thrust is passed through the rotors' first-order lag
(the vehicle's ``motor_time_constant_s``) before it is compared with the accelerometer, so that a thrust step
is not read as a mass change.

Every function here is pure (numbers in, numbers out). Units: k [-], its variance [-], specific force and
accelerations [m/s^2], thrust [N], mass [kg], time [s]; frames: NED world, FRD body.
"""

from __future__ import annotations

import math

#: below this thrust per configured mass (a fraction of g) the sample says too little about k (idle, landing)
MIN_THRUST_FRACTION_G = 0.3
#: k is kept within these bounds: a vehicle outside them is not one this controller can fly, and a runaway
#: estimate must not command five times the thrust
K_MIN, K_MAX = 0.5, 2.0


def drag_along(axis_ned, vel_ned_m_s, drag_per_s) -> float:
    """Component [m/s^2] along the unit vector axis_ned (NED; for the body z axis, the third column of the
    body -> NED rotation) of the linear drag acceleration c_i v_i of each
    NED axis i (c = drag_per_s [1/s], v = vel_ned_m_s [m/s])."""
    return (axis_ned[0] * drag_per_s[0] * vel_ned_m_s[0] + axis_ned[1] * drag_per_s[1] * vel_ned_m_s[1]
            + axis_ned[2] * drag_per_s[2] * vel_ned_m_s[2])


def lag_thrust(lagged_n: float, u1_n: float, dt_s: float, tau_s: float) -> float:
    """The thrust [N] the rotors deliver after dt_s [s] of the command u1_n [N], from lagged_n [N], for a
    first-order rotor lag tau_s [s] (0: no lag, the command itself)."""
    if tau_s <= 0.0 or dt_s <= 0.0:
        return u1_n if tau_s <= 0.0 else lagged_n
    return lagged_n + (1.0 - math.exp(-dt_s / tau_s)) * (u1_n - lagged_n)


def predict_variance(var: float, dt_s: float, rate_noise_per_sqrt_s: float) -> float:
    """k's variance after dt_s [s] of a random walk with density rate_noise_per_sqrt_s [1/sqrt(s)] (0: k constant)."""
    return var + rate_noise_per_sqrt_s * rate_noise_per_sqrt_s * max(dt_s, 0.0)


def update(k: float, var: float, f_z_m_s2: float, u1_n: float, m_kg: float, g_m_s2: float, drag_z_m_s2: float,
           r_var: float, gate2: float) -> tuple:
    """One accelerometer sample's update of the thrust scale k (prior k, variance var).

    Measurement: z = drag_z - f_z = k h + v, h = u1_n / m_kg [m/s^2], v ~ N(0, r_var) [m^2/s^4]; f_z the body-z
    specific force [m/s^2, FRD], drag_z the model's drag acceleration along body z [m/s^2] (:func:`drag_along`),
    u1_n the thrust the rotors deliver [N], m_kg the configured mass, g_m_s2 gravity. A sample is not used when
    the thrust is below ``MIN_THRUST_FRACTION_G`` of the configured weight, or when its normalised innovation
    squared exceeds gate2 (an impact, a sensor glitch). The estimate is kept within [K_MIN, K_MAX].

    Returns (k', var', used) with used False where the sample was not applied (k and var as given)."""
    h = u1_n / m_kg
    if not (h > MIN_THRUST_FRACTION_G * g_m_s2) or not (math.isfinite(f_z_m_s2) and math.isfinite(drag_z_m_s2)):
        return k, var, False
    y = (drag_z_m_s2 - f_z_m_s2) - k * h
    s = h * h * var + r_var
    if y * y > gate2 * s:
        return k, var, False
    gain = var * h / s
    one = 1.0 - gain * h
    k_new = min(max(k + gain * y, K_MIN), K_MAX)
    return k_new, one * one * var + gain * gain * r_var, True


def transfer_to_w(w_ned_m_s2, dk: float, h_m_s2: float, body_z_ned) -> tuple:
    """The unmodelled acceleration w [m/s^2, NED] after k changes by dk [-] at the thrust per configured mass
    h_m_s2 [m/s^2], such that the model's acceleration -k h z_b + w (z_b = body_z_ned, the body z axis in NED)
    is unchanged at this thrust: w + dk h z_b. The joint filter's w has learnt, with the barometer and the
    position fixes, what the accelerometer alone cannot give k; this keeps that when k moves, and k changes only
    how the model's acceleration follows a change of thrust."""
    s = dk * h_m_s2
    return (w_ned_m_s2[0] + s * body_z_ned[0], w_ned_m_s2[1] + s * body_z_ned[1], w_ned_m_s2[2] + s * body_z_ned[2])
