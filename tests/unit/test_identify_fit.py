"""flightctl.identify.fit and .plan: the fits recover known parameters from synthetic data; the
doublet schedule, the hold's limits and its phase logic."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightctl.identify import fit
from flightctl.identify.plan import HoldState, IdentifyPlan, Measured, check_limits, excitation, hold_step, schedule


def _doublets(t, amp, half, starts):
    return sum(fit.doublet(t, amp, half, s) for s in starts)


def test_doublet_shape_and_zero_integral():
    t = np.arange(0.0, 2.0, 0.001)
    d = fit.doublet(t, 0.5, 0.2, 0.5)
    assert d[(t >= 0.5) & (t < 0.7)].min() == 0.5 and d[(t >= 0.7) & (t < 0.9)].max() == -0.5
    assert np.all(d[(t < 0.5) | (t >= 0.9)] == 0.0)
    assert abs(d.sum() * 0.001) < 1e-9
    assert fit.doublet(0.6, 1.0, 0.2, 0.5) == 1.0
    with pytest.raises(ValueError):
        fit.doublet(0.0, 1.0, 0.0)


def test_fopdt_response_matches_the_step_response():
    t_in = np.arange(0.0, 1.0, 0.01)
    u = (t_in >= 0.1).astype(float)
    t_out = np.array([0.1, 0.15, 0.15 + 0.08, 0.15 + 0.4])
    y = fit.fopdt_response(t_in, u, t_out, 2.0, 0.08, 0.05)
    # before the delay has passed: nothing; then 2 (1 - exp(-(t - 0.15) / 0.08))
    assert y[0] == pytest.approx(0.0, abs=1e-9) and y[1] == pytest.approx(0.0, abs=0.03)
    assert y[2] == pytest.approx(2.0 * (1 - math.exp(-1.0)), abs=0.03)
    assert y[3] == pytest.approx(2.0 * (1 - math.exp(-5.0)), abs=0.03)


@pytest.mark.parametrize("gain,tau,delay,noise", [
    (1.0, 0.05, 0.0, 0.0),          # the bundled SITL's first-order loop
    (0.95, 0.10, 0.048, 0.02),      # a PX4-like loop with gyro noise
    (1.2, 0.25, 0.02, 0.05),        # slow yaw, noisy
])
def test_fit_fopdt_recovers_known_parameters(gain, tau, delay, noise):
    rng = np.random.default_rng(7)
    t_in = np.arange(0.0, 4.0, 0.01)                 # 100 Hz commands
    u = _doublets(t_in, 0.5, 0.2, (0.3, 1.6, 2.9))
    t_out = np.sort(rng.uniform(0.0, 4.0, 500))      # 125 Hz telemetry, jittered
    y = fit.fopdt_response(t_in, u, t_out, gain, tau, delay, offset=0.01) + rng.normal(0, noise, t_out.size)
    f = fit.fit_fopdt(t_in, u, t_out, y)
    assert f.gain == pytest.approx(gain, rel=0.05)
    assert f.tau_s == pytest.approx(tau, rel=0.12, abs=0.006)
    assert f.delay_s == pytest.approx(delay, abs=0.008)
    assert f.offset == pytest.approx(0.01, abs=0.01)
    assert f.r2 > (0.99 if noise == 0 else 0.7)
    assert f.n == 500


def test_fit_fopdt_tells_a_slow_loop_from_a_fast_one():
    """The fit is not a constant: a loop three times slower gives a tau three times longer."""
    t_in = np.arange(0.0, 3.0, 0.005)
    u = _doublets(t_in, 0.4, 0.25, (0.2, 1.4))
    t_out = np.arange(0.0, 3.0, 0.008)
    fast = fit.fit_fopdt(t_in, u, t_out, fit.fopdt_response(t_in, u, t_out, 1.0, 0.05, 0.0))
    slow = fit.fit_fopdt(t_in, u, t_out, fit.fopdt_response(t_in, u, t_out, 1.0, 0.15, 0.0))
    assert slow.tau_s / fast.tau_s == pytest.approx(3.0, rel=0.05)


def test_fit_fopdt_bad_input():
    t = np.arange(0.0, 1.0, 0.01)
    with pytest.raises(ValueError, match="does not vary"):
        fit.fit_fopdt(t, np.ones_like(t), t, t)
    with pytest.raises(ValueError, match="too few"):
        fit.fit_fopdt(t[:3], t[:3], t, t)
    with pytest.raises(ValueError, match="non-finite"):
        fit.fit_fopdt(t, np.where(t > 0.5, np.nan, t), t, t)


def test_thrust_curve_fit_gives_the_hover_thrust():
    """A linear thrust curve a = s (T - T_h): the fit's slope is s and its zero is T_h."""
    rng = np.random.default_rng(3)
    hover, slope = 0.42, 9.81 / 0.42
    t_in = np.arange(0.0, 5.0, 0.01)
    thrust = hover * (1.0 + _doublets(t_in, 0.08, 0.35, (0.5, 2.0, 3.5)))
    t_out = np.arange(0.0, 5.0, 0.008)
    a = fit.fopdt_response(t_in, thrust, t_out, slope, 0.03, 0.01, offset=-slope * hover)
    f = fit.fit_fopdt(t_in, thrust, t_out, a + rng.normal(0, 0.3, t_out.size), tau_bounds_s=(0.002, 0.5))
    assert fit.hover_thrust_from_fit(f) == pytest.approx(hover, abs=0.005)
    assert f.gain == pytest.approx(slope, rel=0.05)


def test_vertical_accel_up():
    # at rest, level: the accelerometer reads -g on body z; tilted 30 deg in roll while hovering, the
    # specific force along body z is g / cos(30), and the vertical acceleration is still 0
    assert fit.vertical_accel_up([(0, 0, -9.81)], [(0, 0, 1.0)])[0] == pytest.approx(0.0)
    phi = math.radians(30)
    assert fit.vertical_accel_up([(0, 0, -9.81 / math.cos(phi))], [(phi, 0, 0)])[0] == pytest.approx(0.0, abs=1e-9)
    assert fit.vertical_accel_up([(0, 0, -11.81)], [(0, 0, 0)])[0] == pytest.approx(2.0)


def test_stream_rate_and_percentiles():
    t = np.arange(0, 2_000_000, 8000)      # 125 Hz
    assert fit.stream_rate_hz(t) == pytest.approx(125.0)
    assert fit.stream_rate_hz([5]) is None
    p = fit.percentiles_ms([1000, 2000, 3000])
    assert p["p50"] == pytest.approx(2.0)
    assert fit.percentiles_ms([]) is None


# ------------------------------------------------------------------------------------------------ plan
def test_schedule_order_and_excitation():
    plan = IdentifyPlan()
    segs = schedule(plan)
    names = [s.name for s in segs]
    assert names == (["hold"] + ["thrust"] * 3 + ["roll"] * 3 + ["pitch"] * 3 + ["yaw"] * 3
                     + ["att_hold"] + ["roll_att"] * 2 + ["pitch_att"] * 2)
    assert all(a.end_s == pytest.approx(b.start_s) for a, b in zip(segs, segs[1:]))
    roll0 = segs[4]
    name, dthr, rates = excitation(segs, roll0.start_s + 0.01)
    assert name == "roll" and dthr == 0.0 and rates == (0.5, 0.0, 0.0)
    name, _, rates = excitation(segs, roll0.start_s + plan.rate_half_s[0] + 0.01)
    assert rates == (-0.5, 0.0, 0.0)
    assert excitation(segs, segs[-1].end_s + 0.1)[0] == "done"
    pitch_att = segs[names.index("pitch_att")]
    name, dthr, angles = excitation(segs, pitch_att.start_s + 0.01)
    assert name == "pitch_att" and dthr == 0.0 and angles == (0.0, plan.attitude_amp_rad, 0.0)


def test_an_attitude_doublet_is_flown_as_an_attitude_setpoint_on_the_level_hold():
    plan = IdentifyPlan()
    segs = schedule(plan)
    roll_att = next(s for s in segs if s.name == "roll_att")
    st = HoldState(phase="excite", t_phase_s=0.0, alt_ref_m=1.5)
    m = Measured((0.0, 0.0, -1.5), (0.0, 0.0, 0.0), (0.0, 0.0, 0.3))
    hold_step(plan, segs, st, 1.0, m, 0.5)
    assert not st.attitude_output and st.attitude_rad == pytest.approx((0.0, 0.0, 0.3))
    rates, _, name = hold_step(plan, segs, st, roll_att.start_s + 0.01, m, 0.5)
    assert name == "roll_att" and st.attitude_output
    assert st.attitude_rad == pytest.approx((plan.attitude_amp_rad, 0.0, 0.3))
    hold_step(plan, segs, st, roll_att.start_s + plan.attitude_half_s + 0.01, m, 0.5)
    assert st.attitude_rad[0] == pytest.approx(-plan.attitude_amp_rad)


def test_the_autopilot_flies_attitude_setpoints_for_a_second_before_the_first_attitude_doublet():
    # on PX4 SIH the first attitude doublet right after the switch from body-rate setpoints was answered slowly,
    # which spoilt the roll attitude fit: the switch now comes attitude_lead_in_s before it, with no doublet
    plan = IdentifyPlan()
    segs = schedule(plan)
    lead = next(s for s in segs if s.name == "att_hold")
    first = next(s for s in segs if s.name == "roll_att")
    assert lead.end_s == pytest.approx(first.start_s) and lead.end_s - lead.start_s == pytest.approx(1.0)
    assert segs[segs.index(lead) - 1].name == "yaw"
    st = HoldState(phase="excite", t_phase_s=0.0, alt_ref_m=1.5)
    m = Measured((0.0, 0.0, -1.5), (0.0, 0.0, 0.0), (0.0, 0.0, 0.3))
    hold_step(plan, segs, st, 1.0, m, 0.5)
    _, _, name = hold_step(plan, segs, st, lead.start_s + 0.01, m, 0.5)
    assert name == "att_hold" and st.attitude_output
    assert st.attitude_rad == pytest.approx((0.0, 0.0, 0.3))      # the level hold's attitude, no doublet
    # the fit's window opens 0.3 s before the first doublet: it must fall inside the lead-in
    with pytest.raises(ValueError, match="attitude_lead_in_s"):
        IdentifyPlan(attitude_lead_in_s=0.2)


def _m(alt=1.5, roll_deg=0.0, north=0.0, climb=0.0):
    return Measured((north, 0.0, -alt), (0.0, 0.0, -climb), (math.radians(roll_deg), 0.0, 0.0))


@pytest.mark.parametrize("phase,m,expect", [
    ("excite", _m(roll_deg=11.0), "tilt 11.0 deg > 10.0 deg"),
    ("excite", _m(alt=2.1), "altitude 2.10 m outside 1.50 +- 0.50 m"),
    ("excite", _m(alt=0.9), "altitude 0.90 m outside"),
    ("climb", _m(alt=2.05), "in the climb"),
    ("climb", _m(alt=0.5), None),
    ("excite", _m(north=2.5), "drift 2.50 m"),
    ("excite", _m(roll_deg=9.0, alt=1.9, north=1.0), None),
])
def test_limits(phase, m, expect):
    reason = check_limits(IdentifyPlan(), HoldState(phase=phase), m)
    if expect is None:
        assert reason is None
    else:
        assert reason is not None and expect in reason


def test_hold_aborts_to_land_on_a_limit_and_lands_after_the_schedule():
    plan = IdentifyPlan()
    segs = schedule(plan)
    st = HoldState()
    # spool up on the ground: thrust ramps from 0.6 x the prior
    _, thr0, _ = hold_step(plan, segs, st, 0.0, _m(alt=0.0), 0.5)
    _, thr1, _ = hold_step(plan, segs, st, 1.0, _m(alt=0.0), 0.5)
    assert thr0 == pytest.approx(0.3) and thr1 > thr0 and st.phase == "spool"
    hold_step(plan, segs, st, 1.1, _m(alt=0.2), 0.5)
    assert st.phase == "climb"
    # climbs through the reference ramp, then excites
    t = 1.1
    while st.phase == "climb" and t < 10:
        t += 0.01
        hold_step(plan, segs, st, t, _m(alt=1.4), 0.5)
    assert st.phase == "excite"
    rates, thr, seg = hold_step(plan, segs, st, t + 0.01, _m(alt=1.5, roll_deg=12.0), 0.5)
    assert st.phase == "land" and "tilt 12.0" in st.abort
    # a roll of 12 deg is levelled: the rate command is against it
    assert rates[0] < 0.0

    st2 = HoldState()
    hold_step(plan, segs, st2, 0.0, _m(alt=0.0), 0.5)
    assert st2.phase == "spool"
    hold_step(plan, segs, st2, plan.liftoff_timeout_s + 0.1, _m(alt=0.0), 0.5)
    assert st2.phase == "land" and "no lift-off" in st2.abort


def test_hold_levels_and_holds_altitude():
    plan = IdentifyPlan()
    segs = schedule(plan)
    st = HoldState(phase="excite", alt_ref_m=1.5, yaw_hold_rad=0.0)
    rates, thr_low, _ = hold_step(plan, segs, st, 0.0, _m(alt=1.3), 0.5)
    st = HoldState(phase="excite", alt_ref_m=1.5, yaw_hold_rad=0.0)
    _, thr_high, _ = hold_step(plan, segs, st, 0.0, _m(alt=1.7), 0.5)
    assert thr_low > 0.5 > thr_high
    st = HoldState(phase="excite", alt_ref_m=1.5, yaw_hold_rad=0.0)
    rates, _, _ = hold_step(plan, segs, st, 0.0, _m(roll_deg=5.0), 0.5)
    assert rates[0] == pytest.approx(-plan.att_kp_per_s * math.radians(5.0))


def test_the_climb_reference_never_runs_far_ahead_of_the_vehicle():
    """A vehicle that climbs slowly (or has not left the ground, its altitude estimate having drifted) is
    never left far below a reference that has already reached the hover altitude."""
    from flightctl.identify.plan import ALT_LEAD_M

    plan = IdentifyPlan()
    segs = schedule(plan)
    st = HoldState(phase="climb", alt_ref_m=0.2)
    for k in range(1000):                                 # 10 s at 0.3 m
        hold_step(plan, segs, st, k * 0.01, _m(alt=0.3), 0.5)
    assert st.phase == "climb" and st.alt_ref_m == pytest.approx(0.3 + ALT_LEAD_M)
