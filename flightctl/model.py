"""The vehicle model that control and estimation share: the control-design model (docs/model.md §4).

The controller (:mod:`flightctl.control.smc`) inverts it and the Kalman filter (:mod:`flightctl.estimation.kalman`)
predicts with it, so it lives below both: neither imports the other. Built once from the nominal vehicle
(:class:`flightctl.config.VehicleConfig`); pure, no I/O. Units: SI, Euler rates [rad/s], torques [N m] (FRD).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DesignModel:
    """Coefficients of the control-design model (docs/model.md §4), from the nominal vehicle."""

    mass_kg: float
    g_m_s2: float
    inertia_kg_m2: tuple
    a1: float
    a2: float
    a3: float
    a4: float
    a5: float
    a6: float
    a7: float
    a8: float
    a9: float
    a10: float
    a11: float
    u1_min_n: float
    u1_max_n: float

    @classmethod
    def from_vehicle(cls, v) -> "DesignModel":
        """Build from a VehicleConfig (docs/model.md §4; a3/a6 signs follow the spin set)."""
        jx, jy, jz = v.inertia_kg_m2
        k4, k5, k6 = v.rotational_drag_nm_s2_per_rad2
        dn, de, dd = v.linear_drag_n_s_per_m
        spin = 1.0 if v.front_rear_spin_cw else -1.0
        m = v.mass_kg
        return cls(
            mass_kg=m, g_m_s2=v.gravity_m_s2, inertia_kg_m2=(jx, jy, jz),
            a1=(jy - jz) / jx, a2=-k4 / jx, a3=-spin * v.rotor_inertia_kg_m2 / jx,
            a4=(jz - jx) / jy, a5=-k5 / jy, a6=spin * v.rotor_inertia_kg_m2 / jy,
            a7=(jx - jy) / jz, a8=-k6 / jz,
            a9=-dn / m, a10=-de / m, a11=-dd / m,
            u1_min_n=v.u1_min_n, u1_max_n=v.u1_max_n,
        )

    def angular_accel(self, rates: tuple, u_torque: tuple, omega_r: float) -> tuple:
        """Design-model Euler accelerations (phi, theta, psi)_ddot [rad/s^2] (docs/model.md §4)
        for Euler rates ``rates`` [rad/s], torques U2..U4 [N m] and Omega_r [rad/s]."""
        dphi, dth, dpsi = rates
        jx, jy, jz = self.inertia_kg_m2
        return (
            self.a1 * dth * dpsi + self.a3 * omega_r * dth + self.a2 * dphi * abs(dphi) + u_torque[0] / jx,
            self.a4 * dphi * dpsi + self.a6 * omega_r * dphi + self.a5 * dth * abs(dth) + u_torque[1] / jy,
            self.a7 * dphi * dth + self.a8 * dpsi * abs(dpsi) + u_torque[2] / jz,
        )
