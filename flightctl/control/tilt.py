"""Thrust-vector inversion: desired world acceleration -> desired roll and pitch (docs/model.md §6, A#28).

With the thrust along -z_b, the specific force the rotors must produce is (a_N, a_E, -a_z') in NED,
where a_z' >= 0 is the required *upward* specific force. At heading psi, with
a_fwd = a_N cos psi + a_E sin psi and a_rgt = -a_N sin psi + a_E cos psi:

    theta_d = atan2(-a_fwd, a_z')                 (nose down to accelerate forward)
    phi_d   = atan2(a_rgt, sqrt(a_fwd^2 + a_z'^2))  (right side down to accelerate right)

This is the exact inversion of -(U1/m) R e_z = (a_N, a_E, -a_z'); it has no division by U1 and no
asin domain problem.
"""

from __future__ import annotations

import math


def tilt_from_accel(a_n_m_s2: float, a_e_m_s2: float, a_up_m_s2: float, yaw_rad: float,
                    max_tilt_rad: float = math.pi / 2, min_up_m_s2: float = 0.0) -> tuple:
    """Desired (roll, pitch) [rad] for a horizontal NED acceleration [m/s^2] and upward specific
    force a_up = a_z' [m/s^2] (floored at ``min_up_m_s2``) at heading yaw_rad [rad].

    Both angles are clamped to +-max_tilt_rad.
    """
    a_up = max(a_up_m_s2, min_up_m_s2)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    a_fwd = a_n_m_s2 * c + a_e_m_s2 * s
    a_rgt = -a_n_m_s2 * s + a_e_m_s2 * c
    pitch = math.atan2(-a_fwd, a_up)
    roll = math.atan2(a_rgt, math.sqrt(a_fwd * a_fwd + a_up * a_up))
    pitch = min(max(pitch, -max_tilt_rad), max_tilt_rad)
    roll = min(max(roll, -max_tilt_rad), max_tilt_rad)
    return roll, pitch
