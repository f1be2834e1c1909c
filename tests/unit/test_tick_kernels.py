"""The compiled tick kernels equal the plain functions they are compiled from, to rounding (1e-12 relative): the
sliding-mode laws (flightctl.control.smc_kernel), the mission reference (flightctl.guidance.segments) and the
rate-mode mapping (flightctl.control.mapping_kernel).

They are kept compiled because the companion tick's p99 and the study's speed need them (docs/performance.md);
the plain functions are what a non-finite input takes (CPython's math raises where compiled code gives NaN,
and the companion refuses that setpoint) and what an install without numba runs. What could differ is
numba's arithmetic and libm calls (cos, sin, atan2, fmod, sqrt), the typing of mixed int/float expressions,
and the handling of non-finite inputs: the floats are compared with a tolerance, the raising and NaN cases
exactly. With NUMBA_DISABLE_JIT=1 the kernel runs as Python and the comparison is trivially true.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightctl import frames
from flightctl.config import load_config
from flightctl.control import mapping, mapping_kernel, smc, smc_kernel
from flightctl.control.controller import SmcController
from flightctl.model import DesignModel
from flightctl.types import Estimate, Reference
from tests.unit.bits import assert_close


CFG = load_config()
small = st.floats(-3.0, 3.0)
vec = st.tuples(small, small, small)
angle = st.floats(-1.4, 1.4)
yaw = st.floats(-12.0, 12.0)          # beyond +-pi: the yaw error is wrapped
att = st.tuples(angle, angle, yaw)


@settings(max_examples=200, deadline=None)
@given(pos=vec, vel=vec, w=vec, eul=att, rates=vec, rpos=vec, rvel=vec, racc=vec, yaw_d=yaw, rate_d=vec,
       acc_d=vec, sta_pos=vec, sta_att=vec, omega_r=st.floats(-900.0, 900.0),
       law=st.sampled_from(smc.SWITCHING_LAWS), use_dist=st.booleans(), at_heading=st.booleans())
def test_kernel_equals_the_plain_laws(pos, vel, w, eul, rates, rpos, rvel, racc, yaw_d, rate_d, acc_d, sta_pos,
                                      sta_att, omega_r, law, use_dist, at_heading):
    c = CFG.controller
    model = DesignModel.from_vehicle(CFG.vehicle)
    max_tilt = math.radians(c.max_tilt_deg)
    dt = 0.005
    est = Estimate(0, pos, vel, w, eul, rates)
    ref = Reference(rpos, rvel, racc, yaw_d, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), "goto", False)
    u1, roll_d, pitch_d, sp = smc.position_law(est, ref, c.axes, law, model, sta_pos, dt, max_tilt,
                                               c.min_vertical_accel_g, use_dist, yaw_d if at_heading else None)
    u2, u3, u4, nu, sa = smc.attitude_law(est, (roll_d, pitch_d, yaw_d), rate_d, acc_d, c.axes, law, model, omega_r,
                                          sta_att, dt)
    got = smc_kernel.smc_laws(pos, vel, w, eul, rates, rpos, rvel, racc, yaw_d, rate_d, acc_d,
                              smc_kernel.constants(c.axes, model, max_tilt, c.min_vertical_accel_g),
                              smc_kernel.law_code(law), sta_pos, sta_att, omega_r, dt, use_dist, at_heading)
    assert_close(got, (True, u1, u2, u3, u4, roll_d, pitch_d, nu, sp, sa))


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12)
       | st.sampled_from([0.0, -0.0, math.pi, -math.pi, 3 * math.pi, 1e300, -1e300]))
def test_compiled_wrap_pi_equals_cpythons(a):
    assert_close(smc_kernel._wrap_pi(a), frames.wrap_pi(a), rtol=0.0, atol=1e-15)


def test_compiled_fmod_raises_where_cpython_does():
    for bad in (math.inf, -math.inf):
        with pytest.raises(ValueError):
            frames.wrap_pi(bad)
        with pytest.raises(ValueError):
            smc_kernel._wrap_pi(bad)
    assert math.isnan(smc_kernel._wrap_pi(math.nan)) and math.isnan(frames.wrap_pi(math.nan))


def _fly(ctrl, est, ref, n=5):
    return [ctrl.update(est, ref, 0.0, 0.005) for _ in range(n)] + [(ctrl.sta_pos, ctrl.sta_att)]


@pytest.mark.parametrize("law", smc.SWITCHING_LAWS)
@pytest.mark.parametrize("at_heading", [False, True])
def test_controller_with_the_kernel_equals_the_controller_without(law, at_heading):
    """SmcController.update (the kernel) and its plain-law path give the same outputs and integral states."""
    c = replace(CFG.controller, switching=law)
    est = Estimate(0, (0.1, -0.2, -0.9), (0.3, 0.0, -0.1), (0.05, 0.0, 0.1), (0.02, -0.03, 1.4), (0.1, 0.2, -0.3))
    ref = Reference((0.5, 0.5, -1.0), (0.2, 0.1, 0.0), (0.1, -0.1, 0.05), 1.5707963267948966, (0.01, 0.02),
                    (0.1, -0.2), (1.0, 2.0), "goto", False)
    a, b = SmcController(c, CFG.vehicle), SmcController(c, CFG.vehicle)
    a.tilt_at_commanded_heading = b.tilt_at_commanded_heading = at_heading
    b.update = lambda e, r, om, dt: b._update_python(e, r, *_ff(b, r), om, dt)
    assert_close(_flat(_fly(a, est, ref)), _flat(_fly(b, est, ref)))


def _ff(ctrl, ref):
    if ctrl.cfg.attitude_feedforward:
        return ((ref.tilt_rate_ff_rad_s[0], ref.tilt_rate_ff_rad_s[1], 0.0),
                (ref.tilt_accel_ff_rad_s2[0], ref.tilt_accel_ff_rad_s2[1], 0.0))
    return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)


def _flat(outs):
    return [tuple(getattr(o, f) for f in o.__slots__) if hasattr(o, "__slots__") else o for o in outs]


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_non_finite_estimate_takes_the_plain_laws(bad):
    """An infinite angle makes CPython's math raise: the controller raises as before; a NaN position gives
    what the plain laws give (the companion then refuses the setpoint)."""
    ctrl = SmcController(CFG.controller, CFG.vehicle)
    ref = Reference((0.5, 0.5, -1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0),
                    "goto", False)
    est = Estimate(0, (0.0, 0.0, -1.0), (0.0,) * 3, (0.0,) * 3, (bad, 0.0, 0.0), (0.0,) * 3)
    if math.isinf(bad):
        with pytest.raises(ValueError):
            ctrl.update(est, ref, 0.0, 0.005)
    else:
        out = ctrl.update(est, ref, 0.0, 0.005)
        assert math.isnan(out.u1_n)
    nan_pos = replace(est, pos_ned_m=(0.0, bad, -1.0), euler_rad=(0.0, 0.0, 0.0))
    ctrl, plain = SmcController(CFG.controller, CFG.vehicle), SmcController(CFG.controller, CFG.vehicle)
    want = plain._update_python(nan_pos, ref, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.005)
    assert_close(_flat([ctrl.update(nan_pos, ref, 0.0, 0.005)]), _flat([want]))


# ------------------------------------------------------------------------------------------ mission reference
def _plain(x):
    """numpy scalars (what the table functions give when CPython runs them) as Python floats and ints."""
    if isinstance(x, tuple):
        return tuple(_plain(v) for v in x)
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    return float(x)


@pytest.mark.parametrize("yaw0", [None, -2.9])
@pytest.mark.parametrize("name", sorted(CFG.mission.profiles))
def test_compiled_reference_equals_the_plain_functions(name, yaw0):
    """Every tick of every profile, from before the start to past the end (transitions, holds, the
    descent, the ground), and the per-segment tilt kept at rest; with the profile's heading and with a
    turn to it from another (-2.9 rad to 90 deg: the shorter way crosses +-pi)."""
    from flightctl.guidance import segments
    from flightctl.guidance.mission import _FF_STEP_S, MissionReference

    m = MissionReference(CFG.mission.profiles[name], CFG.vehicle, yaw0)
    rest_c, rest_p = np.zeros_like(m._rest_tilt), np.zeros_like(m._rest_tilt)
    for k in range(-40, int((m.profile.duration_s + 5.0) * 200)):
        t = k * 0.005 + 1e-4 * (k % 7)
        args = (m._table, t, _FF_STEP_S, m.drag_per_kg, m.g, m._heading)
        got = segments.compiled_reference_values(*args, rest_c)
        want = _plain(segments.reference_values(*args, rest_p))
        assert_close(got, want, where=t)
    assert_close(tuple(rest_c.ravel()), tuple(rest_p.ravel()))


# ------------------------------------------------------------------------------------------ rate mapping
def _plain_rate_command(eul, rates, u1, u_t, omega_r, thrust, inertia, j_r, spin, tau, dt, limit):
    body = frames.euler_rates_to_body_rates(eul[0], eul[1], *rates)
    return (mapping.body_rate_setpoint(body, u_t, omega_r, inertia, j_r, spin, tau, dt, limit),
            thrust.normalize(u1))


@settings(max_examples=300, deadline=None)
@given(att, vec, st.floats(0.0, 40.0), vec, st.floats(-900.0, 900.0), st.sampled_from([1.0, -1.0]),
       st.sampled_from([0.0, 0.02, 0.05]), st.booleans())
def test_compiled_rate_command_equals_the_plain_functions(eul, rates, u1, u_t, omega_r, spin, tau, tight):
    thrust = mapping.ThrustCalibration.from_param(0.46, 1.5, 9.81)
    limit = (0.5, 0.5, 0.4) if tight else (3.8, 3.8, 3.5)      # tight: the clamp fires
    args = (eul, rates, u1, u_t, omega_r, thrust, (0.05, 0.05, 0.24), 0.013, spin, tau, 0.005, limit)
    assert_close(mapping_kernel.rate_command(*args), _plain_rate_command(*args))


def test_rate_command_raises_where_the_plain_functions_do():
    thrust = mapping.ThrustCalibration.from_param(0.46, 1.5, 9.81)
    z = (0.0, 0.0, 0.0)
    with pytest.raises(ValueError):          # math.cos(inf)
        mapping_kernel.rate_command((math.inf, 0.0, 0.0), z, 10.0, z, 0.0, thrust, (0.05,) * 3, 0.01, 1.0, 0.05,
                                    0.005, (4.0,) * 3)
    with pytest.raises(ValueError):          # rate_lead_s: tau < 0
        mapping_kernel.rate_command(z, z, 10.0, z, 0.0, thrust, (0.05,) * 3, 0.01, 1.0, -0.05, 0.005, (4.0,) * 3)
    rates, _ = mapping_kernel.rate_command((0.0, 0.0, 0.0), (math.nan, 0.0, 0.0), 10.0, z, 0.0, thrust,
                                           (0.05,) * 3, 0.01, 1.0, 0.05, 0.005, (4.0,) * 3)
    assert math.isnan(rates[0])              # NaN: what the plain functions give (the Setpoint refuses it)
