"""Mixer: U1..U4 <-> rotor speeds for the '+' quad, with docs/model.md §5's saturation order.

Rotors: 1 front, 2 right, 3 rear, 4 left (FRD). With ``front_rear_spin_cw`` (the paper's vehicle,
docs/model.md §1) rotors 1 and 3 turn CW seen from above, and the yaw row of the mixer is
K_d(-w1^2 + w2^2 - w3^2 + w4^2); the mirror spin set negates it. U1 [N] is the total thrust,
U2..U4 [N m] are FRD body torques (+ = right side down, nose up, clockwise from above).

Saturation (docs/model.md §5): clamp U1 to [4 K_T w_min^2, 4 K_T w_max^2]; scale the yaw torque by the
largest alpha in [0, 1] that keeps every w_i^2 inside [w_min^2, w_max^2]; clip each w_i^2; report
the *applied* U = M w^2 and Omega_r = w1 - w2 + w3 - w4 for the next controller/estimator step.
"""

from __future__ import annotations

import math
from typing import NamedTuple

_TORQUE_BOUND_NM = 1e6


class MixResult(NamedTuple):
    """One mixer evaluation.

    rotor_rad_s : (w1..w4) rotor speed commands [rad/s].
    u_applied : (U1 [N], U2, U3, U4 [N m]) that these speeds produce.
    omega_r_rad_s : w1 - w2 + w3 - w4 [rad/s] (the paper's Omega_r bar, A#24).
    rotor_sat : per-rotor flag, w_i^2 was clipped to a limit this tick.
    yaw_desat : the yaw torque was scaled down (alpha < 1).
    """

    rotor_rad_s: tuple
    u_applied: tuple
    omega_r_rad_s: float
    rotor_sat: tuple
    yaw_desat: bool


class Mixer:
    """Allocation between (U1..U4) and rotor speeds for one vehicle (see module docstring)."""

    def __init__(self, vehicle) -> None:
        self.kt = vehicle.thrust_coeff_n_s2_per_rad2
        self.kd = vehicle.drag_torque_coeff_nm_s2_per_rad2
        self.arm_m = vehicle.arm_length_m
        self.spin = 1.0 if vehicle.front_rear_spin_cw else -1.0
        self.w2_min = vehicle.min_speed_rad_s ** 2
        self.w2_max = vehicle.max_speed_rad_s ** 2
        self.u1_min_n = 4.0 * self.kt * self.w2_min
        self.u1_max_n = 4.0 * self.kt * self.w2_max

    def forward(self, w_sq: tuple) -> tuple:
        """(U1 [N], U2, U3, U4 [N m]) produced by squared rotor speeds w_sq [rad^2/s^2]."""
        s1, s2, s3, s4 = w_sq
        kt, lkt = self.kt, self.arm_m * self.kt
        return (
            kt * (s1 + s2 + s3 + s4),
            lkt * (s4 - s2),
            lkt * (s1 - s3),
            self.spin * self.kd * (-s1 + s2 - s3 + s4),
        )

    def inverse(self, u: tuple) -> tuple:
        """Unsaturated squared rotor speeds [rad^2/s^2] for (U1, U2, U3, U4) (docs/model.md §5 inverse)."""
        u1, u2, u3, u4 = u
        a = u1 / (4.0 * self.kt)
        b = u2 / (2.0 * self.arm_m * self.kt)
        c = u3 / (2.0 * self.arm_m * self.kt)
        d = self.spin * u4 / (4.0 * self.kd)
        return (a + c - d, a - b + d, a - c - d, a + b + d)

    def mix(self, u1_n: float, u2_nm: float, u3_nm: float, u4_nm: float) -> MixResult:
        """Saturating allocation of a commanded (U1, U2, U3, U4) to rotor speeds (module docstring)."""
        lo, hi = self.w2_min, self.w2_max
        # A non-finite command idles that channel; huge torques are bounded before the inverse so
        # that nothing overflows (the bound is far beyond any feasible torque).
        u1 = u1_n if math.isfinite(u1_n) else self.u1_min_n
        u2_nm = _bounded_torque(u2_nm)
        u3_nm = _bounded_torque(u3_nm)
        u4_nm = _bounded_torque(u4_nm)
        u1 = min(max(u1, self.u1_min_n), self.u1_max_n)
        base = self.inverse((u1, u2_nm, u3_nm, 0.0))
        dy = self.spin * u4_nm / (4.0 * self.kd)
        alpha = 1.0
        if dy != 0.0:
            # largest alpha in [0, 1] keeping every w_i^2 = base_i + alpha (-dy, dy, -dy, dy)_i in [lo, hi]
            for b, c in zip(base, (-dy, dy, -dy, dy)):
                alpha = min(alpha, ((hi if c > 0.0 else lo) - b) / c)
            alpha = max(alpha, 0.0)
            ay = alpha * dy
            w_sq = [base[0] - ay, base[1] + ay, base[2] - ay, base[3] + ay]
        else:
            w_sq = list(base)
        sat = [False, False, False, False]
        for i in range(4):
            v = w_sq[i]
            if v < lo:
                w_sq[i], sat[i] = lo, True
            elif v > hi:
                w_sq[i], sat[i] = hi, True
        w = (math.sqrt(w_sq[0]), math.sqrt(w_sq[1]), math.sqrt(w_sq[2]), math.sqrt(w_sq[3]))
        return MixResult(
            rotor_rad_s=w,
            u_applied=self.forward(w_sq),
            omega_r_rad_s=w[0] - w[1] + w[2] - w[3],
            rotor_sat=tuple(sat),
            yaw_desat=alpha < 1.0,
        )


def _bounded_torque(u: float) -> float:
    """A torque command [N m] bounded to +-1e6 N m; a non-finite one becomes 0."""
    return min(max(u, -_TORQUE_BOUND_NM), _TORQUE_BOUND_NM) if math.isfinite(u) else 0.0
