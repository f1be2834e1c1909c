"""Frame conventions, stated once (docs/model.md, docs/model.md §1).

* World frame NED: x north, y east, z down. Gravity is +g e_z. Altitude h = -z.
* Body frame FRD: x forward, y right, z down. Thrust acts along -z_b.
* Euler angles ZYX (yaw psi, pitch theta, roll phi): R = Rz(psi) Ry(theta) Rx(phi) rotates FRD body
  vectors into NED. +phi = right side down, +theta = nose up, +psi = clockwise from above, psi = 0 north.
* Quaternions are (w, x, y, z) and rotate FRD body vectors into NED (MAVLink ATTITUDE_QUATERNION).
* A world acceleration at a heading maps to the roll and pitch that produce it (:func:`tilt_from_accel`).

All functions use plain floats and ``math`` because they sit in the 1 kHz loop.
"""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to (-pi, pi] [rad]."""
    a = math.fmod(angle_rad + math.pi, TWO_PI)
    if a <= 0.0:
        a += TWO_PI
    return a - math.pi


def rotation_body_to_ned(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple:
    """R = Rz(yaw) Ry(pitch) Rx(roll) as a row-major 3x3 tuple of tuples (FRD -> NED)."""
    cf, sf = math.cos(roll_rad), math.sin(roll_rad)
    ct, st = math.cos(pitch_rad), math.sin(pitch_rad)
    cp, sp = math.cos(yaw_rad), math.sin(yaw_rad)
    return (
        (cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf),
        (sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf),
        (-st, ct * sf, ct * cf),
    )


def body_rates_to_euler_rates(roll_rad: float, pitch_rad: float, p: float, q: float, r: float) -> tuple:
    """ZYX Euler rates (phi_dot, theta_dot, psi_dot) [rad/s] from FRD body rates (p, q, r) [rad/s].

    phi_dot = p + s_phi t_theta q + c_phi t_theta r, theta_dot = c_phi q - s_phi r,
    psi_dot = (s_phi q + c_phi r) / c_theta (docs/model.md §3). Singular at pitch = +-90 deg.
    """
    cf, sf = math.cos(roll_rad), math.sin(roll_rad)
    ct = math.cos(pitch_rad)
    tt = math.sin(pitch_rad) / ct
    return (p + sf * tt * q + cf * tt * r, cf * q - sf * r, (sf * q + cf * r) / ct)


def euler_rates_to_body_rates(roll_rad: float, pitch_rad: float, droll: float, dpitch: float, dyaw: float) -> tuple:
    """FRD body rates (p, q, r) [rad/s] from ZYX Euler rates [rad/s] (the inverse of the map above)."""
    cf, sf = math.cos(roll_rad), math.sin(roll_rad)
    ct, st = math.cos(pitch_rad), math.sin(pitch_rad)
    return (droll - st * dyaw, cf * dpitch + sf * ct * dyaw, -sf * dpitch + cf * ct * dyaw)


def euler_to_quaternion(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple:
    """Quaternion (w, x, y, z) of ZYX Euler angles, rotating FRD into NED (docs/model.md §10c)."""
    cf, sf = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    ct, st = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cp, sp = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (
        cf * ct * cp + sf * st * sp,
        sf * ct * cp - cf * st * sp,
        cf * st * cp + sf * ct * sp,
        cf * ct * sp - sf * st * cp,
    )


def quaternion_multiply(p: tuple, q: tuple) -> tuple:
    """Hamilton product p (x) q of two (w, x, y, z) quaternions (applied right to left as rotations)."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw)


def quaternion_to_euler(w: float, x: float, y: float, z: float) -> tuple:
    """ZYX Euler angles (roll, pitch, yaw) [rad] of a (w, x, y, z) quaternion (docs/model.md §10)."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def tilt_from_accel(a_n_m_s2: float, a_e_m_s2: float, a_up_m_s2: float, yaw_rad: float,
                    max_tilt_rad: float = math.pi / 2, min_up_m_s2: float = 0.0) -> tuple:
    """Desired (roll, pitch) [rad] for a horizontal NED acceleration [m/s^2] and upward specific
    force a_up = a_z' [m/s^2] (floored at ``min_up_m_s2``) at heading yaw_rad [rad] (docs/model.md §6).

    The thrust-vector inversion: with the thrust along -z_b, the rotors must produce the specific force
    (a_N, a_E, -a_z') in NED. At heading psi, with a_fwd = a_N cos psi + a_E sin psi and
    a_rgt = -a_N sin psi + a_E cos psi::

        theta_d = atan2(-a_fwd, a_z')                 (nose down to accelerate forward)
        phi_d   = atan2(a_rgt, sqrt(a_fwd^2 + a_z'^2))  (right side down to accelerate right)

    This is the exact inversion of -(U1/m) R e_z = (a_N, a_E, -a_z'): no division by U1 and no asin
    domain problem. Both angles are clamped to +-max_tilt_rad. Used by the controller (the desired
    attitude) and by guidance (the reference's tilt feed-forward), so it lives with the frames.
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
