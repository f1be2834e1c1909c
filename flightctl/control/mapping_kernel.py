"""The rate-mode mapping of a tick as one compiled call (docs/architecture.md, "Tick kernels").

:func:`rate_command` turns the estimate's Euler angles and rates and the controller's U1..U4 into the
body-rate setpoint and the normalised thrust: :func:`flightctl.frames.euler_rates_to_body_rates`,
:func:`flightctl.control.mapping.body_rate_setpoint` (with its per-axis rate clamp) and
:func:`flightctl.control.mapping.thrust_normalized`, compiled by numba from their own source
(:func:`flightctl.jit.jit_calling`), so the formulas stay written once. numba compiles without fast-math
and calls the same libm, so the values are CPython's bit for bit (``tests/unit/test_tick_kernels.py``).
The Setpoint is still built, validated and clamped by :mod:`flightctl.control.mapping` as before.

Non-finite inputs (CPython's ``math.cos(inf)`` raises, compiled code returns NaN) and invalid loop
constants (:func:`~flightctl.control.mapping.rate_lead_s` raises): the plain functions are run instead,
so they raise where they always did.
"""

from __future__ import annotations

import math

from flightctl import frames
from flightctl.compiled import euler_rates_to_body_rates as _euler_rates_to_body_rates
from flightctl.control import mapping
from flightctl.control.smc_kernel import finite3
from flightctl.jit import jit, jit_calling

_body_rate_setpoint = jit_calling(mapping.body_rate_setpoint,
                                  angular_accel_command=jit(mapping.angular_accel_command),
                                  rate_lead_s=jit(mapping.lead_time_s))   # the check is _rate_command's
_thrust_normalized = jit(mapping.thrust_normalized)


@jit
def _rate_command(euler, euler_rates, u1, u_torque, omega_r, hover, mass, g, inertia, rotor_inertia, spin, tau,
                  dt, rate_max):
    ok = (math.isfinite(euler[0]) and math.isfinite(euler[1]) and finite3(euler_rates) and math.isfinite(u1)
          and finite3(u_torque) and math.isfinite(omega_r) and dt > 0.0 and tau >= 0.0)
    if not ok:
        return False, (0.0, 0.0, 0.0), 0.0
    body = _euler_rates_to_body_rates(euler[0], euler[1], euler_rates[0], euler_rates[1], euler_rates[2])
    rates = _body_rate_setpoint(body, u_torque, omega_r, inertia, rotor_inertia, spin, tau, dt, rate_max)
    return True, rates, _thrust_normalized(u1, hover, mass, g)


def rate_command(euler_rad, euler_rates_rad_s, u1_n: float, u_torque_nm, omega_r: float,
                 thrust: mapping.ThrustCalibration, inertia, rotor_inertia: float, spin_sign: float,
                 tau_rate_s: float, dt_s: float, rate_max_rad_s) -> tuple:
    """The rates-mode setpoint values of one tick (docs/model.md §10a, §10b).

    Parameters
    ----------
    euler_rad, euler_rates_rad_s : the estimate's ZYX Euler angles [rad] and Euler rates [rad/s].
    u1_n : U1 [N]; u_torque_nm : (U2, U3, U4), FRD [N m]; omega_r : Omega_r [rad/s].
    thrust : the ThrustCalibration (hover thrust, m, g).
    inertia, rotor_inertia, spin_sign, tau_rate_s, dt_s, rate_max_rad_s : as
        :func:`flightctl.control.mapping.body_rate_setpoint` (J [kg m^2], J_r [kg m^2], +-1, tau [s],
        Ts [s], per-axis limits [rad/s]).

    Returns
    -------
    (body-rate setpoint (p, q, r), FRD [rad/s], normalised thrust [-])
    """
    ok, rates, thrust_norm = _rate_command(euler_rad, euler_rates_rad_s, float(u1_n), u_torque_nm,
                                           float(omega_r), thrust.hover_thrust_norm, thrust.mass_kg,
                                           thrust.g_m_s2, inertia, rotor_inertia, spin_sign, tau_rate_s, dt_s,
                                           rate_max_rad_s)
    if ok:
        return rates, thrust_norm
    thrust_norm = thrust.normalize(u1_n)
    body = frames.euler_rates_to_body_rates(euler_rad[0], euler_rad[1], *euler_rates_rad_s)
    return mapping.body_rate_setpoint(body, u_torque_nm, omega_r, inertia, rotor_inertia, spin_sign, tau_rate_s,
                                      dt_s, rate_max_rad_s), thrust_norm


def warm_up() -> None:
    """Compile :func:`rate_command`'s kernel (or load it from numba's disk cache)."""
    z = (0.0, 0.0, 0.0)
    _rate_command(z, z, 10.0, z, 0.0, 0.5, 1.5, 9.81, (0.05, 0.05, 0.2), 0.01, 1.0, 0.05, 0.005, (4.0, 4.0, 3.0))
