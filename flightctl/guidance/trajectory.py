"""Smooth point-to-point reference: the 7th-order (minimum-snap rest-to-rest) polynomial.

s(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7, tau = t/T in [0, 1], has zero velocity,
acceleration and jerk at both ends (docs/model.md §13, item 1). A duration T = 0 gives the paper's step.
"""

from __future__ import annotations

import math

#: the largest |s_ddot| * T^2 of the transition, at tau = (5 - sqrt 5) / 10 (where s_dddot = 0)
PEAK_ACCEL = (lambda u: 420.0 * u ** 2 - 1680.0 * u ** 3 + 2100.0 * u ** 4 - 840.0 * u ** 5)((5.0 - math.sqrt(5.0)) / 10.0)
#: the largest s_dot * T of the transition, at tau = 1/2
PEAK_RATE = 35.0 / 16.0


def duration_for_accel(distance: float, max_accel: float) -> float:
    """The shortest transition time T [s] over ``distance`` (any unit u) whose acceleration stays within
    ``max_accel`` [u/s^2]: sqrt(|distance| * PEAK_ACCEL / max_accel)."""
    if not max_accel > 0.0:
        raise ValueError(f"need a positive acceleration limit, got {max_accel!r}")
    return math.sqrt(abs(distance) * PEAK_ACCEL / max_accel)


#: a transition shorter than this [s] is a step (its s_ddot would overflow; at 200 Hz ticks it is one anyway)
MIN_DURATION_S = 1e-6


def smooth_step(t_s: float, duration_s: float) -> tuple:
    """(s, s_dot [1/s], s_ddot [1/s^2]) of the normalised 0 -> 1 transition at time t_s [s] (a step when
    duration_s < MIN_DURATION_S)."""
    if duration_s < MIN_DURATION_S:
        return (1.0 if t_s >= 0.0 else 0.0), 0.0, 0.0
    if t_s <= 0.0:
        return 0.0, 0.0, 0.0
    if t_s >= duration_s:
        return 1.0, 0.0, 0.0
    u = t_s / duration_s
    u2 = u * u
    u3 = u2 * u
    u4 = u3 * u
    s = u4 * (35.0 - 84.0 * u + 70.0 * u2 - 20.0 * u3)
    ds = u3 * (140.0 - 420.0 * u + 420.0 * u2 - 140.0 * u3) / duration_s
    dds = u2 * (420.0 - 1680.0 * u + 2100.0 * u2 - 840.0 * u3) / (duration_s * duration_s)
    return s, ds, dds
