"""Unit tests of flightctl.control.mapping (docs/model.md §10: thrust, rate, attitude and actuator mappings, clamps)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightctl.control.mapping import (THRUST_SOURCES, ClampReport, SetpointLimits,
                                       ThrustCalibration, actuator_controls, actuator_setpoint,
                                       angular_accel_command, attitude_quaternion, attitude_setpoint,
                                       body_rate_setpoint, clamp_setpoint, measure_hover_thrust, rate_lead_s,
                                       rates_setpoint, thrust_normalized, tilt_rad)
from flightctl.frames import quaternion_to_euler, rotation_body_to_ned, wrap_pi
from flightctl.types import (SETPOINT_KINDS, SETPOINT_TYPES, ActuatorSetpoint, AttitudeSetpoint, RatesSetpoint,
                             Setpoint, SetpointError)

# docs/model.md §2, written out here so the tests do not depend on params/
M_KG, G = 1.5, 9.81
J = (0.04989, 0.04989, 0.24057)
J_R = 0.013
U1_MAX, U2_MAX, U4_MAX = 29.43, 4.12, 0.82

angle = st.floats(-1.2, 1.2)
rate = st.floats(-6.0, 6.0)
torque = st.floats(-4.0, 4.0)


# ------------------------------------------------------------------------------------------- thrust
def test_hover_force_maps_to_hover_thrust():
    for hover in (0.3, 0.5, 0.62):
        assert thrust_normalized(M_KG * G, hover, M_KG, G) == pytest.approx(hover, abs=1e-15)


def test_thrust_is_linear_through_zero_and_clipped():
    assert thrust_normalized(0.0, 0.4, M_KG, G) == 0.0
    assert thrust_normalized(0.5 * M_KG * G, 0.4, M_KG, G) == pytest.approx(0.2)
    assert thrust_normalized(-3.0, 0.4, M_KG, G) == 0.0
    assert thrust_normalized(10 * M_KG * G, 0.4, M_KG, G) == 1.0


def test_model_calibration_is_u1_over_u1_max():
    cal = ThrustCalibration.from_model(M_KG, G, U1_MAX)
    assert cal.source == "model m g / U1_max"
    assert cal.hover_thrust_norm == pytest.approx(M_KG * G / U1_MAX)
    for u1 in (0.0, 5.0, 14.7, 29.0):
        assert cal.normalize(u1) == pytest.approx(u1 / U1_MAX, rel=1e-12)
    assert cal.full_thrust_n == pytest.approx(U1_MAX)


def test_calibration_records_its_source():
    param = ThrustCalibration.from_param(0.42, M_KG, G)
    meas = ThrustCalibration.from_measurement(0.47, M_KG, G)
    assert (param.source, meas.source) == ("MPC_THR_HOVER param", "measured in hover")
    assert param.describe() == "hover thrust 0.420 (MPC_THR_HOVER param)"
    assert param.normalize(M_KG * G) == pytest.approx(0.42)
    assert set(THRUST_SOURCES) == {"MPC_THR_HOVER param", "measured in hover", "model m g / U1_max",
                                   "MOT_THST_HOVER param"}
    assert ThrustCalibration.from_param(0.3, M_KG, G, "MOT_THST_HOVER").source == "MOT_THST_HOVER param"
    with pytest.raises(ValueError, match="source"):
        ThrustCalibration(0.5, "guessed", M_KG, G)
    with pytest.raises(ValueError, match="hover thrust"):
        ThrustCalibration.from_param(1.3, M_KG, G)


def test_model_calibration_from_vehicle_config_is_half():
    from flightctl.config import load_config
    v = load_config().vehicle
    cal = ThrustCalibration.from_model(v.mass_kg, v.gravity_m_s2, v.u1_max_n)
    assert cal.hover_thrust_norm == pytest.approx(1.0 / v.thrust_to_weight)


def test_measure_hover_thrust_uses_only_hover_samples():
    thrust = [0.9] * 5 + [0.5] * 30 + [0.1] * 5
    climb = [2.0] * 5 + [0.02] * 30 + [-2.0] * 5
    assert measure_hover_thrust(thrust, climb) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="hover samples"):
        measure_hover_thrust(thrust[:10], climb[:10])


# ---------------------------------------------------------------------------------------- rate mode
def _first_order_rk4(w0: float, w_sp: float, tau: float, ts: float, n: int = 400) -> float:
    """Integrate w_dot = (w_sp - w) / tau over ts with RK4 (independent of the closed form)."""
    h, w = ts / n, w0
    f = lambda x: (w_sp - x) / tau  # noqa: E731
    for _ in range(n):
        k1 = f(w)
        k2 = f(w + 0.5 * h * k1)
        k3 = f(w + 0.5 * h * k2)
        k4 = f(w + h * k3)
        w += h * (k1 + 2 * k2 + 2 * k3 + k4) / 6
    return w


@settings(max_examples=60, deadline=None)
@given(p=rate, q=rate, r=rate, u2=torque, u3=torque, u4=st.floats(-0.8, 0.8), omega_r=st.floats(-300, 300),
       tau=st.floats(0.01, 0.2), spin=st.sampled_from([1.0, -1.0]))
def test_rate_setpoint_reaches_omega_plus_alpha_ts(p, q, r, u2, u3, u4, omega_r, tau, spin):
    ts = 0.005
    w_hat = (p, q, r)
    alpha = angular_accel_command(w_hat, (u2, u3, u4), omega_r, J, J_R, spin)
    w_sp = body_rate_setpoint(w_hat, (u2, u3, u4), omega_r, J, J_R, spin, tau, ts)
    for i in range(3):
        w_end = _first_order_rk4(w_hat[i], w_sp[i], tau, ts)
        assert w_end == pytest.approx(w_hat[i] + alpha[i] * ts, abs=1e-9)


def test_alpha_is_rigid_body_with_model_signs():
    """alpha = J^-1 (U - w x J w + tau_g), tau_g = (-J_r q W, +J_r p W, 0) for rotors 1, 3 CW (docs/model.md §3)."""
    w = (0.3, -0.7, 1.1)
    u = (0.2, -0.1, 0.05)
    omega_r = 120.0
    jw = tuple(j * x for j, x in zip(J, w))
    cross = (w[1] * jw[2] - w[2] * jw[1], w[2] * jw[0] - w[0] * jw[2], w[0] * jw[1] - w[1] * jw[0])
    tau_g = (-J_R * w[1] * omega_r, J_R * w[0] * omega_r, 0.0)
    expected = tuple((u[i] - cross[i] + tau_g[i]) / J[i] for i in range(3))
    assert angular_accel_command(w, u, omega_r, J, J_R, 1.0) == pytest.approx(expected, rel=1e-12)
    mirror = tuple((u[i] - cross[i] - tau_g[i]) / J[i] for i in range(3))
    assert angular_accel_command(w, u, omega_r, J, J_R, -1.0) == pytest.approx(mirror, rel=1e-12)
    # the gyroscopic terms really matter here (J_r is large): the roll/pitch rows move
    assert abs(expected[0] - mirror[0]) > 1.0 and abs(expected[1] - mirror[1]) > 1.0


def test_at_rest_the_rate_setpoint_is_tau_plus_half_ts_times_alpha():
    u = (0.4, -0.3, 0.1)
    sp = body_rate_setpoint((0, 0, 0), u, 0.0, J, J_R, 1.0, 0.05, 0.005)
    lead = 0.005 / (1 - math.exp(-0.005 / 0.05))
    assert sp == pytest.approx(tuple(u[i] / J[i] * lead for i in range(3)), rel=1e-12)
    assert rate_lead_s(0.05, 0.005) == pytest.approx(0.05 + 0.0025, rel=1e-3)
    assert rate_lead_s(0.0, 0.005) == 0.005


def test_rate_setpoint_clamps_per_axis():
    sp = body_rate_setpoint((0, 0, 0), (4.0, -4.0, 0.8), 0.0, J, J_R, 1.0, 0.1, 0.005, rate_max_rad_s=(1, 2, 0.2))
    assert sp == (1.0, -2.0, 0.2) and all(isinstance(w, float) for w in sp)
    free = body_rate_setpoint((0, 0, 0), (4.0, -4.0, 0.8), 0.0, J, J_R, 1.0, 0.1, 0.005)
    assert free[0] > 1.0 and free[1] < -2.0 and free[2] > 0.2


# ------------------------------------------------------------------------------------ attitude mode
@settings(max_examples=100, deadline=None)
@given(roll=st.floats(-1.5, 1.5), pitch=st.floats(-1.5, 1.5), yaw=st.floats(-math.pi, math.pi))
def test_attitude_quaternion_round_trips(roll, pitch, yaw):
    q = attitude_quaternion(roll, pitch, yaw)
    assert math.fsum(c * c for c in q) == pytest.approx(1.0, abs=1e-12)
    r2, p2, y2 = quaternion_to_euler(*q)
    assert r2 == pytest.approx(roll, abs=1e-9)
    assert p2 == pytest.approx(pitch, abs=1e-9)
    assert wrap_pi(y2 - yaw) == pytest.approx(0.0, abs=1e-9)


def test_attitude_quaternion_matches_model_formula():
    """docs/model.md §10c, written out: w = c c c + s s s, x = s c c - c s s, ..."""
    roll, pitch, yaw = 0.2, -0.3, math.radians(90)
    cf, sf = math.cos(roll / 2), math.sin(roll / 2)
    ct, st_ = math.cos(pitch / 2), math.sin(pitch / 2)
    cp, sp = math.cos(yaw / 2), math.sin(yaw / 2)
    expected = (cf * ct * cp + sf * st_ * sp, sf * ct * cp - cf * st_ * sp,
                cf * st_ * cp + sf * ct * sp, cf * ct * sp - sf * st_ * cp)
    assert attitude_quaternion(roll, pitch, yaw) == pytest.approx(expected, abs=1e-15)


def test_attitude_setpoint_with_and_without_yaw_feedforward():
    sp = attitude_setpoint((0.1, -0.1, 1.5), 0.5, 1234)
    assert sp.kind == "attitude" and sp.yaw_rate_ff_rad_s is None and sp.t_us == 1234
    sp_ff = attitude_setpoint((0.1, -0.1, 1.5), 0.5, 1234, yaw_rate_ff_rad_s=0.3)
    assert sp_ff.yaw_rate_ff_rad_s == 0.3 and sp_ff.q_wxyz == sp.q_wxyz


# ------------------------------------------------------------------------------------ actuator mode
def test_actuator_controls_are_normalised_frd_and_clipped():
    c = actuator_controls(14.715, 1.03, -2.06, 0.41, U1_MAX, U2_MAX, U2_MAX, U4_MAX)
    assert c == pytest.approx((0.25, -0.5, 0.5, 14.715 / U1_MAX, 0, 0, 0, 0))
    c = actuator_controls(40.0, 10.0, -10.0, -3.0, U1_MAX, U2_MAX, U2_MAX, U4_MAX)
    assert c == (1.0, -1.0, -1.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    c = actuator_controls(-1.0, 0, 0, 0, U1_MAX, U2_MAX, U2_MAX, U4_MAX)
    assert c[3] == 0.0
    assert len(actuator_setpoint(c, 0).controls) == 8


# ------------------------------------------------------------------------------------------ setpoint
def test_setpoint_validation_fails_loudly():
    with pytest.raises(SetpointError, match="thrust_norm"):
        RatesSetpoint(0, (0, 0, 0), None)
    with pytest.raises(SetpointError, match="finite"):
        rates_setpoint((0, float("nan"), 0), 0.5, 0)
    with pytest.raises(SetpointError, match="unit"):
        AttitudeSetpoint(0, (1, 1, 0, 0), 0.5)
    with pytest.raises(SetpointError, match="8"):
        ActuatorSetpoint(0, (0, 0, 0, 0))


# one type per kind: each takes only its own kind's fields, and requires them
def test_a_rates_setpoint_cannot_carry_another_kinds_field():
    for wrong in ({"q_wxyz": (1.0, 0.0, 0.0, 0.0)}, {"yaw_rate_ff_rad_s": 0.1}, {"controls": (0.0,) * 8}):
        with pytest.raises(TypeError, match="unexpected keyword"):
            RatesSetpoint(0, (0.0, 0.0, 0.0), 0.5, **wrong)
    with pytest.raises(SetpointError, match="needs body_rates_frd_rad_s"):
        RatesSetpoint(0, None, 0.5)
    assert RatesSetpoint(0, (0.0, 0.0, 0.0), 0.5).kind == "rates"


def test_an_attitude_setpoint_cannot_carry_another_kinds_field():
    for wrong in ({"body_rates_frd_rad_s": (0.0, 0.0, 0.0)}, {"controls": (0.0,) * 8}):
        with pytest.raises(TypeError, match="unexpected keyword"):
            AttitudeSetpoint(0, (1.0, 0.0, 0.0, 0.0), 0.5, **wrong)
    with pytest.raises(SetpointError, match="needs q_wxyz"):
        AttitudeSetpoint(0, None, 0.5)
    with pytest.raises(SetpointError, match="needs thrust_norm"):
        AttitudeSetpoint(0, (1.0, 0.0, 0.0, 0.0), None)
    with pytest.raises(SetpointError, match="yaw_rate_ff_rad_s must be finite"):
        AttitudeSetpoint(0, (1.0, 0.0, 0.0, 0.0), 0.5, float("inf"))
    assert AttitudeSetpoint(0, (1.0, 0.0, 0.0, 0.0), 0.5).kind == "attitude"


def test_an_actuator_setpoint_cannot_carry_another_kinds_field():
    for wrong in ({"thrust_norm": 0.5}, {"body_rates_frd_rad_s": (0.0, 0.0, 0.0)}, {"q_wxyz": (1.0, 0.0, 0.0, 0.0)}):
        with pytest.raises(TypeError, match="unexpected keyword"):
            ActuatorSetpoint(0, (0.0,) * 8, **wrong)
    with pytest.raises(SetpointError, match="needs controls"):
        ActuatorSetpoint(0, None)
    assert ActuatorSetpoint(0, (0.0,) * 8).kind == "actuator"


def test_every_kind_has_its_type_and_the_builders_make_it():
    assert SETPOINT_KINDS == ("rates", "attitude", "actuator")
    made = (rates_setpoint((0, 0, 0), 0.5, 0), attitude_setpoint((0, 0, 0), 0.5, 0), actuator_setpoint((0,) * 8, 0))
    for sp, kind in zip(made, SETPOINT_KINDS):
        assert type(sp) is SETPOINT_TYPES[kind] and sp.kind == kind and isinstance(sp, Setpoint)
    with pytest.raises(AttributeError):            # frozen
        made[0].thrust_norm = 0.4


# --------------------------------------------------------------------------------------------- clamps
LIMITS = SetpointLimits(thrust_min_norm=0.1, thrust_max_norm=0.9, max_tilt_rad=math.radians(30),
                        rate_max_rad_s=(2.0, 2.0, 1.0))


def test_nothing_fires_inside_the_limits():
    for sp in (rates_setpoint((0.5, -0.5, 0.2), 0.5, 0), attitude_setpoint((0.1, 0.1, 2.0), 0.5, 0, 0.3),
               actuator_setpoint((0.1, -0.1, 0.0, 0.5, 0, 0, 0, 0), 0)):
        out, rep = clamp_setpoint(sp, LIMITS)
        assert out is sp and rep == ClampReport() and not rep.any and rep.fired == ()


def test_rate_and_thrust_clamps_fire_and_are_reported():
    out, rep = clamp_setpoint(rates_setpoint((3.0, -0.5, -4.0), 0.95, 7), LIMITS)
    assert out.body_rates_frd_rad_s == (2.0, -0.5, -1.0) and out.thrust_norm == 0.9 and out.t_us == 7
    assert rep.thrust and rep.rates == (True, False, True) and rep.fired == ("thrust", "rate_p", "rate_r")
    out, rep = clamp_setpoint(rates_setpoint((0, 0, 0), 0.0, 0), LIMITS)
    assert out.thrust_norm == 0.1 and rep.fired == ("thrust",)


@settings(max_examples=80, deadline=None)
@given(roll=st.floats(-1.4, 1.4), pitch=st.floats(-1.4, 1.4), yaw=st.floats(-3.1, 3.1))
def test_tilt_clamp_scales_roll_and_pitch_and_keeps_yaw(roll, pitch, yaw):
    sp = attitude_setpoint((roll, pitch, yaw), 0.5, 0)
    out, rep = clamp_setpoint(sp, LIMITS)
    r2, p2, y2 = quaternion_to_euler(*out.q_wxyz)
    tilt_in = tilt_rad(roll, pitch)
    assert rep.tilt == (tilt_in > LIMITS.max_tilt_rad)
    if rep.tilt:
        assert tilt_rad(r2, p2) == pytest.approx(LIMITS.max_tilt_rad, abs=1e-9)
        assert tilt_rad(r2, p2) <= LIMITS.max_tilt_rad + 1e-12
        # same direction: a common scale factor on roll and pitch
        s = r2 / roll if abs(roll) > 1e-6 else p2 / pitch
        assert 0.0 < s < 1.0
        assert (r2, p2) == pytest.approx((s * roll, s * pitch), abs=1e-9)
        assert wrap_pi(y2 - yaw) == pytest.approx(0.0, abs=1e-9)
    else:
        assert out is sp
    # the tilt is the angle between body z and world z
    rmat = rotation_body_to_ned(r2, p2, y2)
    assert math.acos(min(1.0, rmat[2][2])) == pytest.approx(tilt_rad(r2, p2), abs=1e-9)


def test_yaw_feedforward_is_rate_clamped_in_attitude_mode():
    out, rep = clamp_setpoint(attitude_setpoint((0, 0, 0), 0.5, 0, yaw_rate_ff_rad_s=-5.0), LIMITS)
    assert out.yaw_rate_ff_rad_s == -1.0 and rep.rates == (False, False, True) and rep.fired == ("rate_r",)


def test_actuator_clamps_throttle_and_torques():
    sp = ActuatorSetpoint(0, (1.5, 0.0, 0.0, 0.95, 0, 0, 0, 0))
    out, rep = clamp_setpoint(sp, LIMITS)
    assert out.controls[:4] == (1.0, 0.0, 0.0, 0.9)
    assert rep.thrust and rep.controls and rep.fired == ("thrust", "controls")


def test_limits_validate():
    with pytest.raises(ValueError):
        SetpointLimits(thrust_min_norm=0.8, thrust_max_norm=0.2)
    with pytest.raises(ValueError):
        SetpointLimits(max_tilt_rad=2.0)
    with pytest.raises(ValueError):
        SetpointLimits(rate_max_rad_s=(1.0, 0.0, 1.0))
