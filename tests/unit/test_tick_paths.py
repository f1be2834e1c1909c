"""The per-tick short cuts of the control path give exactly what the long way gives.

The clamps return early when every value is inside its range, the rate mapping is written out per axis,
the failsafe keeps its memory object while nothing changes, the mission reference and the idle
controller output are given back while they do not change. Each is checked here against the rule it
short-cuts, written out in the test, bit for bit (``tests.unit.bits``: -0.0 and 0.0 differ).
"""

from __future__ import annotations

from dataclasses import replace

from hypothesis import given, settings
from hypothesis import strategies as st

from flightctl.config import load_config
from flightctl.control import mapping
from flightctl.control.controller import SmcController
from flightctl.guidance.mission import MissionReference
from flightctl.safety.failsafe import LAND, FailsafeConfig, FailsafeInputs, FailsafeMemory, failsafe_step
from flightctl.types import ActuatorSetpoint, AttitudeSetpoint, ControlOutput, Estimate, SetpointError
from tests.unit.bits import bits

LIMITS = mapping.SetpointLimits(thrust_min_norm=0.05, thrust_max_norm=0.9, rate_max_rad_s=(3.8, 3.8, 3.5))


def _clip(x, lo, hi):
    y = float(min(max(x, lo), hi))
    return y, y != x


# values on, inside and outside the limits (the boundaries are where an early return could go wrong)
near = st.sampled_from([-4.0, -3.8, -3.5, -1.0, -0.0, 0.0, 0.05, 0.9, 1.0, 3.5, 3.8, 4.0]) | st.floats(-5.0, 5.0)


@settings(max_examples=300, deadline=None)
@given(near, near, near, near)
def test_rate_clamp_is_the_per_axis_clip(p, q, r, thrust):
    sp = mapping.rates_setpoint((p, q, r), thrust, 7)
    out, report = mapping.clamp_setpoint(sp, LIMITS)
    want = [_clip(w, -m, m) for w, m in zip((p, q, r), LIMITS.rate_max_rad_s)]
    want_thrust, thrust_fired = _clip(thrust, LIMITS.thrust_min_norm, LIMITS.thrust_max_norm)
    assert report == mapping.ClampReport(thrust=thrust_fired, rates=tuple(f for _, f in want))
    assert bits(out.body_rates_frd_rad_s) == bits(tuple(w for w, _ in want))
    assert bits(out.thrust_norm) == bits(want_thrust)
    assert (out is sp) == (not report.any)


@settings(max_examples=300, deadline=None)
@given(near, near, near, near)
def test_actuator_clamp_is_the_per_control_clip(c0, c1, c2, c3):
    sp = ActuatorSetpoint(7, (c0, c1, c2, c3, 0.0, 0.0, 0.0, 0.0))
    out, report = mapping.clamp_setpoint(sp, LIMITS)
    want = [_clip(c, -1.0, 1.0) for c in (c0, c1, c2)]
    throttle, throttle_fired = _clip(c3, LIMITS.thrust_min_norm, LIMITS.thrust_max_norm)
    assert report == mapping.ClampReport(thrust=throttle_fired, controls=any(f for _, f in want))
    assert bits(out.controls) == bits((*(c for c, _ in want), throttle, 0.0, 0.0, 0.0, 0.0))
    assert (out is sp) == (not report.any)


rate = st.floats(-6.0, 6.0)
torque = st.floats(-4.0, 4.0)


@settings(max_examples=200, deadline=None)
@given(rate, rate, rate, torque, torque, torque, st.floats(-900.0, 900.0), st.sampled_from([1.0, -1.0]),
       st.booleans())
def test_rate_setpoint_is_omega_plus_alpha_times_lead_per_axis(p, q, r, u2, u3, u4, omega_r, spin, clamp):
    inertia, j_r, tau, dt = (0.05, 0.05, 0.24), 0.013, 0.05, 0.005
    limit = (3.8, 3.8, 3.5) if clamp else None
    got = mapping.body_rate_setpoint((p, q, r), (u2, u3, u4), omega_r, inertia, j_r, spin, tau, dt, limit)
    alpha = mapping.angular_accel_command((p, q, r), (u2, u3, u4), omega_r, inertia, j_r, spin)
    lead = mapping.rate_lead_s(tau, dt)
    want = tuple(w + a * lead for w, a in zip((p, q, r), alpha))
    if clamp:
        want = tuple(float(min(max(w, -m), m)) for w, m in zip(want, limit))
    assert bits(got) == bits(want)


def test_setpoint_validation_still_refuses_non_finite_values():
    import pytest

    for bad in (float("nan"), float("inf")):
        with pytest.raises(SetpointError):
            mapping.rates_setpoint((0.0, bad, 0.0), 0.5, 0)
        with pytest.raises(SetpointError):
            mapping.rates_setpoint((0.0, 0.0, 0.0), bad, 0)
        with pytest.raises(SetpointError):
            mapping.actuator_setpoint((0.0, 0.0, bad, 0.5, 0, 0, 0, 0), 0)
        with pytest.raises(SetpointError):
            AttitudeSetpoint(0, (1.0, 0.0, 0.0, bad), 0.5)


# ------------------------------------------------------------------------------------------ mission
def _fresh_reference(mission: MissionReference, t_s: float):
    """The reference at t_s with the last-reference short cut out of play (the per-segment tilt cache kept)."""
    mission._rest_key = object()        # equal to no key
    return mission.reference(t_s)


def test_mission_reference_given_back_equals_the_one_computed():
    cfg = load_config()
    for name, profile in cfg.mission.profiles.items():
        a, b = MissionReference(profile, cfg.vehicle), MissionReference(profile, cfg.vehicle)
        ticks = int((profile.duration_s + 5.0) * 200)
        given_back = 0
        for k in range(-20, ticks):
            t = k * 0.005
            before = a._rest_ref
            ra, rb = a.reference(t), _fresh_reference(b, t)
            given_back += ra is before
            assert bits(tuple(getattr(ra, f) for f in ra.__slots__)) == \
                bits(tuple(getattr(rb, f) for f in rb.__slots__)), (name, t)
        assert given_back > ticks // 4, name       # holds and the finished landing are given back


# ------------------------------------------------------------------------------------------ controller
def test_idle_output_is_given_back_for_the_same_reference_only():
    cfg = load_config()
    ctrl = SmcController(cfg.controller, cfg.vehicle)
    mission = MissionReference(cfg.mission.profiles[cfg.mission.default], cfg.vehicle)
    est = Estimate(0, (0.0, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
    ref = replace(mission.reference(100.0), landing=True)
    first = ctrl.update(est, ref, 0.0, 0.005)
    assert first.idle and ctrl.update(est, ref, 0.0, 0.005) is first
    turned = replace(ref, yaw_rad=-0.0)
    out = ctrl.update(est, turned, 0.0, 0.005)
    assert out is not first and bits(out.euler_des_rad) == bits((0.0, 0.0, -0.0))
    assert out == ControlOutput(ctrl.model.u1_min_n, 0.0, 0.0, 0.0, (0.0, 0.0, -0.0), (0.0, 0.0, 0.0), True)


# ------------------------------------------------------------------------------------------ failsafe
inputs = st.builds(
    FailsafeInputs, now_us=st.integers(0, 10**9), attitude_age_s=st.none() | st.floats(0.0, 1.0),
    altitude_age_s=st.none() | st.floats(0.0, 1.0), estimator_converged=st.booleans(),
    mode=st.sampled_from(["OFFBOARD", "POSCTL", "AUTO.LAND"]), in_offboard=st.booleans(), armed=st.booleans(),
    landed=st.booleans(), pos_from_home_ned_m=st.none() | st.tuples(*[st.floats(-30.0, 30.0)] * 3),
    stop_requests=st.integers(0, 2), in_land_mode=st.booleans())


@settings(max_examples=200, deadline=None)
@given(st.lists(inputs, min_size=1, max_size=12))
def test_failsafe_memory_is_the_replaced_memory(seq):
    """The memory after each step is what ``replace(mem, ...)`` of the step's fields gives, and the same
    object when none of them changed."""
    cfg, mem = FailsafeConfig(), FailsafeMemory()
    for inp in seq:
        new, d = failsafe_step(mem, inp, cfg)
        # the landed report's start in LAND: from LAND's entry, and only while the report holds
        landed_since = None
        if d.state == LAND and inp.landed:
            landed_since = inp.now_us if d.changed or mem.landed_since_us is None else mem.landed_since_us
        want = replace(mem, state=d.state, reason=d.reason, engaged=d.engaged, land_mode_seen=new.land_mode_seen,
                       since_us=inp.now_us if d.changed else mem.since_us, landed_since_us=landed_since)
        assert new == want
        assert (new is mem) == (want == mem)
        assert d.changed == (d.state != mem.state)
        mem = new

