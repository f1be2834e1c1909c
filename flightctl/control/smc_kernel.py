"""The sliding-mode laws of one tick as one compiled call (docs/architecture.md, "Tick kernels").

:func:`smc_laws` runs :func:`flightctl.control.smc.position_law` and then
:func:`flightctl.control.smc.attitude_law`, compiled by numba from their own source
(:func:`flightctl.jit.jit_calling`: the laws call the compiled ``axis_law``, ``switching``,
``tilt_from_accel`` and ``wrap_pi``), so the mathematics stays written once, in ``smc.py``. In CPython
the two laws with their six axis laws cost about 7 us per tick in function calls and tuple building;
compiled they are one call. numba compiles without fast-math (no reassociation, no fused multiply-add)
and calls the same libm for cos, sin, atan2 and fmod, so the results are bit-identical with CPython's
(``tests/unit/test_tick_kernels.py``).

The laws read their arguments by attribute (``est.pos_ned_m``, ``gains.north.k``, ``model.a1``); the
kernel builds named tuples with those fields from plain tuples, which is what numba can take.

Non-finite inputs (and an unknown law name): CPython's ``math.cos(inf)`` and ``math.fmod(inf, ...)`` raise ValueError, compiled
code returns NaN. The kernel therefore computes nothing when an input is not finite and says so
(``ok`` False): the caller then runs the plain laws, which raise or return what they always did.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from flightctl.compiled import tilt_from_accel as _tilt_from_accel
from flightctl.compiled import wrap_pi as _wrap_pi
from flightctl.control import smc
from flightctl.jit import JIT, jit, jit_calling
from flightctl.model import DesignModel

# the fields the laws read, as named tuples numba can type
_Estimate = namedtuple("_Estimate", "pos_ned_m vel_ned_m_s accel_dist_ned_m_s2 euler_rad euler_rates_rad_s")
_Reference = namedtuple("_Reference", "pos_ned_m vel_ned_m_s acc_ned_m_s2")
_Gains = namedtuple("_Gains", "lambda_per_s k boundary_layer sta_k1 sta_k2")
_Axes = namedtuple("_Axes", "north east altitude roll pitch yaw")
_Model = namedtuple("_Model", "mass_kg g_m_s2 inertia_kg_m2 a1 a2 a3 a4 a5 a6 a7 a8 a9 a10 a11 u1_min_n u1_max_n")

_GAIN_FIELDS = _Gains._fields
#: the order of the axes in :func:`constants`
AXES = _Axes._fields

# the laws and what they call, compiled from their one source
_switching = jit(smc.switching)
_axis_law = jit_calling(smc.axis_law, switching=_switching)
_position_law = jit_calling(smc.position_law, axis_law=_axis_law, tilt_from_accel=_tilt_from_accel)
_attitude_law = jit_calling(smc.attitude_law, axis_law=_axis_law, wrap_pi=_wrap_pi)


def constants(axes, model: DesignModel, max_tilt_rad: float, min_up_g: float):
    """The laws' constants as :func:`smc_laws` takes them: one float64 array (numba takes it faster than
    tuples), or a tuple of floats when the kernel runs as Python (numpy scalars would reach the laws, and
    ``(s > 0) - (s < 0)`` does not work on numpy booleans).

    0-29: the six axes' gains (an AxesConfig), per axis in :data:`AXES` order lambda [1/s], k, boundary
    layer, super-twisting k1 and k2 (units of the axis, :func:`flightctl.control.smc.axis_law`); 30-47: the
    DesignModel, m [kg], g [m/s^2], J_x, J_y, J_z [kg m^2], a1..a11, U1 min and max [N]; 48: the tilt limit
    [rad]; 49: the floor on the upward specific force [g]."""
    gains = [getattr(getattr(axes, a), f) for a in AXES for f in _GAIN_FIELDS]
    mdl = [model.mass_kg, model.g_m_s2, *model.inertia_kg_m2, *(getattr(model, f"a{i}") for i in range(1, 12)),
           model.u1_min_n, model.u1_max_n]
    values = [float(v) for v in (*gains, *mdl, max_tilt_rad, min_up_g)]
    return np.array(values, dtype=np.float64) if JIT else tuple(values)


def law_code(law: str) -> int:
    """The index of a switching law in ``smc.SWITCHING_LAWS`` (how :func:`smc_laws` takes it), -1 for
    any other name (the kernel then computes nothing, and the plain laws treat it as they always did)."""
    return smc.SWITCHING_LAWS.index(law) if law in smc.SWITCHING_LAWS else -1


@jit
def finite3(v):
    """All three values of a 3-tuple are finite (the tick kernels' input check)."""
    return math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])


@jit
def _gains(c, i):
    return _Gains(c[i], c[i + 1], c[i + 2], c[i + 3], c[i + 4])


@jit
def _axes(c):
    return _Axes(_gains(c, 0), _gains(c, 5), _gains(c, 10), _gains(c, 15), _gains(c, 20), _gains(c, 25))


@jit
def _model(c):
    return _Model(c[30], c[31], (c[32], c[33], c[34]), c[35], c[36], c[37], c[38], c[39], c[40], c[41], c[42],
                  c[43], c[44], c[45], c[46], c[47])


@jit
def _law(code):
    if code == 0:
        return "sign"
    return "sat" if code == 1 else "super_twisting"


@jit
def smc_laws(pos, vel, w, eul, rates, ref_pos, ref_vel, ref_acc, yaw_d, rate_d, acc_d, consts, law, sta_pos,
             sta_att, omega_r, dt_s, use_dist, tilt_at_heading):
    """One tick of the outer and inner sliding-mode laws (docs/model.md §6).

    Parameters
    ----------
    pos, vel, w, eul, rates : the estimate: NED position [m], velocity [m/s], disturbance [m/s^2], ZYX
        Euler angles [rad] and Euler rates [rad/s] (3-tuples of float).
    ref_pos, ref_vel, ref_acc : the reference trajectory, NED [m, m/s, m/s^2]; yaw_d : psi_d [rad].
    rate_d, acc_d : desired Euler rates [rad/s] and accelerations [rad/s^2] (the attitude feed-forward).
    consts : :func:`constants` (gains, design model, tilt limit, upward floor); law : :func:`law_code`.
    sta_pos, sta_att : super-twisting states (north, east, down; roll, pitch, yaw).
    omega_r : last applied Omega_r [rad/s]; dt_s : tick period [s].
    use_dist : as :func:`flightctl.control.smc.position_law`.
    tilt_at_heading : resolve the tilt at psi_d (True) or at the estimated heading.

    Returns
    -------
    (ok, u1 [N], u2, u3, u4 [N m], roll_d, pitch_d [rad], nu (3) [rad/s^2], sta_pos', sta_att')
        ``ok`` False (and zeros) when an input is not finite or the law unknown: nothing was computed.
    """
    zero3 = (0.0, 0.0, 0.0)
    ok = (law >= 0 and finite3(pos) and finite3(vel) and finite3(w) and finite3(eul) and finite3(rates)
          and finite3(ref_pos) and finite3(ref_vel) and finite3(ref_acc) and finite3(rate_d)
          and finite3(acc_d) and finite3(sta_pos) and finite3(sta_att) and math.isfinite(omega_r)
          and math.isfinite(yaw_d - eul[2]))     # the yaw error (wrap_pi's fmod raises on inf)
    if not ok:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, zero3, zero3, zero3
    est = _Estimate(pos, vel, w, eul, rates)
    ref = _Reference(ref_pos, ref_vel, ref_acc)
    axes, mdl, name = _axes(consts), _model(consts), _law(law)
    max_tilt_rad, min_up_g = consts[48], consts[49]
    if tilt_at_heading:
        u1, roll_d, pitch_d, sta_p = _position_law(est, ref, axes, name, mdl, sta_pos, dt_s, max_tilt_rad,
                                                   min_up_g, use_dist, yaw_d)
    else:
        u1, roll_d, pitch_d, sta_p = _position_law(est, ref, axes, name, mdl, sta_pos, dt_s, max_tilt_rad,
                                                   min_up_g, use_dist, None)
    u2, u3, u4, nu, sta_a = _attitude_law(est, (roll_d, pitch_d, yaw_d), rate_d, acc_d, axes, name, mdl, omega_r,
                                          sta_att, dt_s)
    return True, u1, u2, u3, u4, roll_d, pitch_d, nu, sta_p, sta_a


def warm_up() -> None:
    """Compile :func:`smc_laws` (or load it from numba's disk cache) for every switching law and both tilt
    headings, so that no flight stalls at its first tick."""
    z = (0.0, 0.0, 0.0)
    consts = np.ones(50) if JIT else (1.0,) * 50
    for code in range(len(smc.SWITCHING_LAWS)):
        for at_heading in (False, True):
            smc_laws(z, z, z, z, z, z, z, z, 0.0, z, z, consts, code, z, z, 0.0, 0.005, True, at_heading)
