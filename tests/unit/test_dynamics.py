"""Unit tests of sitl.dynamics (docs/model.md §3: NED/FRD truth model, RK4, ground contact, crash)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightctl.config import load_config
from sitl.dynamics import QuadDynamics
from tests.unit.bits import assert_close

VEHICLE = load_config().vehicle
M = VEHICLE.mass_kg
G = VEHICLE.gravity_m_s2
KT = VEHICLE.thrust_coeff_n_s2_per_rad2
KD = VEHICLE.drag_torque_coeff_nm_s2_per_rad2
ARM = VEHICLE.arm_length_m
JX, JY, JZ = VEHICLE.inertia_kg_m2
W_H = VEHICLE.hover_speed_rad_s
W_MIN = VEHICLE.min_speed_rad_s
W_MAX = VEHICLE.max_speed_rad_s
NO_WIND = (0.0, 0.0, 0.0)
DT = 1e-3


def _dyn(pos=(0.0, 0.0, -10.0), euler=(0.0, 0.0, 0.0)):
    d = QuadDynamics(VEHICLE)
    d.reset(pos, euler)
    return d


def _run(d, rotors, seconds, dt=DT):
    for _ in range(int(round(seconds / dt))):
        d.step(rotors, NO_WIND, dt)


def _speeds(s1, s2, s3, s4):
    return [math.sqrt(s) for s in (s1, s2, s3, s4)]


# --------------------------------------------------------------------------- equilibrium
@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, -2.0])
def test_hover_equilibrium(yaw):
    d = _dyn((1.0, -2.0, -5.0), (0.0, 0.0, yaw))
    _run(d, [W_H] * 4, 1.0)
    np.testing.assert_allclose(d.pos_ned_m, (1.0, -2.0, -5.0), atol=1e-9, rtol=0)
    np.testing.assert_allclose(d.vel_ned_m_s, 0.0, atol=1e-9)
    np.testing.assert_allclose(d.euler_rad, (0.0, 0.0, yaw), atol=1e-12)
    np.testing.assert_allclose(d.rates_frd_rad_s, 0.0, atol=1e-12)
    assert not d.on_ground and not d.crashed


# --------------------------------------------------------------------------- torques
DELTA = 0.05 * W_H ** 2


def test_roll_torque_gives_right_side_down():
    d = _dyn()
    s = W_H ** 2
    rotors = _speeds(s, s - DELTA, s, s + DELTA)          # left (4) faster than right (2)
    tau = ARM * KT * 2 * DELTA
    x0 = list(d.x)
    om = rotors[0] - rotors[1] + rotors[2] - rotors[3]
    deriv = d.derivative(x0, s, s - DELTA, s, s + DELTA, om, NO_WIND)
    assert deriv[9] == pytest.approx(tau / JX, rel=1e-12)
    assert deriv[10] == pytest.approx(0.0, abs=1e-12) and deriv[11] == pytest.approx(0.0, abs=1e-12)
    d.step(rotors, NO_WIND, DT)
    assert d.rates_frd_rad_s[0] == pytest.approx(tau / JX * DT, rel=1e-6)
    _run(d, rotors, 0.099)
    phi, theta, _ = d.euler_rad
    assert phi > 0.0
    assert phi == pytest.approx(0.5 * tau / JX * 0.1 ** 2, rel=0.02)
    assert abs(theta) < 0.01 * phi
    # at heading north, right side down accelerates the vehicle east
    _run(d, [W_H] * 4, 0.3)
    assert d.vel_ned_m_s[1] > 0.0


def test_pitch_torque_gives_nose_up():
    d = _dyn()
    s = W_H ** 2
    rotors = _speeds(s + DELTA, s, s - DELTA, s)          # front (1) faster than rear (3)
    tau = ARM * KT * 2 * DELTA
    om = rotors[0] - rotors[1] + rotors[2] - rotors[3]
    deriv = d.derivative(list(d.x), s + DELTA, s, s - DELTA, s, om, NO_WIND)
    assert deriv[10] == pytest.approx(tau / JY, rel=1e-12)
    assert deriv[9] == pytest.approx(0.0, abs=1e-12)
    d.step(rotors, NO_WIND, DT)
    assert d.rates_frd_rad_s[1] == pytest.approx(tau / JY * DT, rel=1e-6)
    _run(d, rotors, 0.099)
    phi, theta, _ = d.euler_rad
    assert theta > 0.0
    assert theta == pytest.approx(0.5 * tau / JY * 0.1 ** 2, rel=0.02)
    assert abs(phi) < 0.01 * theta


def test_yaw_torque_sign_default_spin_set():
    d = _dyn()
    s = W_H ** 2
    # +U4 = K_d(-s1 + s2 - s3 + s4) > 0: rotors 2 and 4 faster (docs/model.md §1, §3)
    rotors = _speeds(s - DELTA, s + DELTA, s - DELTA, s + DELTA)
    tau = KD * 4 * DELTA
    om = rotors[0] - rotors[1] + rotors[2] - rotors[3]
    deriv = d.derivative(list(d.x), s - DELTA, s + DELTA, s - DELTA, s + DELTA, om, NO_WIND)
    assert deriv[11] == pytest.approx(tau / JZ, rel=1e-12)
    _run(d, rotors, 0.2)
    assert d.rates_frd_rad_s[2] == pytest.approx(tau / JZ * 0.2, rel=1e-6)
    assert d.euler_rad[2] > 0.0                              # clockwise from above


def test_gyroscopic_term_signs():
    # docs/model.md §3: tau_g = (-J_r q Omega_r, +J_r p Omega_r, 0) for the default spin set
    d = _dyn()
    x = list(d.x)
    x[9], x[10] = 0.3, -0.2
    s = W_H ** 2
    om = 40.0
    deriv = d.derivative(x, s, s, s, s, om, NO_WIND)
    p, q = 0.3, -0.2
    jr = VEHICLE.rotor_inertia_kg_m2
    assert deriv[9] == pytest.approx(-jr * q * om / JX, rel=1e-9)
    assert deriv[10] == pytest.approx(jr * p * om / JY, rel=1e-9)
    assert deriv[11] == pytest.approx((JX - JY) * p * q / JZ, abs=1e-12)


# --------------------------------------------------------------------------- translation
def test_free_fall_with_idle_rotors():
    d = _dyn((0.0, 0.0, -200.0))
    t = 1.0
    _run(d, [W_MIN] * 4, t)
    a = G - 4 * KT * W_MIN ** 2 / M          # d_D = 0 in the default params
    assert VEHICLE.linear_drag_n_s_per_m[2] == 0.0
    assert d.vel_ned_m_s[2] == pytest.approx(a * t, rel=1e-9)
    assert d.pos_ned_m[2] == pytest.approx(-200.0 + 0.5 * a * t * t, rel=1e-9)
    assert d.accel_ned_m_s2[2] == pytest.approx(a, rel=1e-6)
    assert abs(d.vel_ned_m_s[0]) < 1e-12 and abs(d.vel_ned_m_s[1]) < 1e-12


def test_resting_on_ground_at_idle():
    d = _dyn((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    assert d.on_ground
    _run(d, [W_MIN] * 4, 1.0)
    assert d.pos_ned_m == (0.0, 0.0, 0.0)
    assert d.vel_ned_m_s == (0.0, 0.0, 0.0)
    assert d.rates_frd_rad_s == (0.0, 0.0, 0.0)
    assert d.euler_rad[:2] == (0.0, 0.0)
    assert d.on_ground and not d.crashed
    # roll torque while resting below weight does not tip it over
    s = (0.9 * W_H) ** 2
    _run(d, _speeds(s, s - 0.1 * s, s, s + 0.1 * s), 0.5)
    assert d.euler_rad[:2] == (0.0, 0.0) and d.pos_ned_m[2] == 0.0


def test_lift_off_once_thrust_exceeds_weight():
    d = _dyn((0.0, 0.0, 0.0))
    _run(d, [0.999 * W_H] * 4, 0.5)             # just below the weight: stays
    assert d.pos_ned_m[2] == 0.0 and d.on_ground
    _run(d, [1.05 * W_H] * 4, 0.5)              # above the weight: climbs (d < 0, up)
    assert d.pos_ned_m[2] < -0.05
    assert d.vel_ned_m_s[2] < 0.0
    assert not d.on_ground and not d.crashed
    a = 4 * KT * (1.05 * W_H) ** 2 / M - G
    assert -d.pos_ned_m[2] == pytest.approx(0.5 * a * 0.5 ** 2, rel=0.02)


def test_pitch_down_at_heading_east_moves_east():
    # attitude given directly: nose down 0.1 rad, heading 90 deg (East)
    d = _dyn((0.0, 0.0, -10.0), (0.0, -0.1, math.pi / 2))
    deriv = d.derivative(list(d.x), *([W_H ** 2] * 4), 0.0, NO_WIND)
    assert deriv[4] == pytest.approx(G * math.sin(0.1), rel=1e-9)   # + east
    assert abs(deriv[3]) < 1e-9                                      # no north
    # commanded: a nose-down pitch torque (rear faster), then hover speeds
    d = _dyn((0.0, 0.0, -10.0), (0.0, 0.0, math.pi / 2))
    s = W_H ** 2
    _run(d, _speeds(s - DELTA, s, s + DELTA, s), 0.1)
    _run(d, _speeds(s + DELTA, s, s - DELTA, s), 0.1)     # stop the rotation again
    assert d.euler_rad[1] < -0.03
    assert abs(d.rates_frd_rad_s[1]) < 0.01
    _run(d, [W_H] * 4, 0.5)
    n, e, _ = d.pos_ned_m
    assert e > 0.05
    assert abs(n) < 0.05 * e          # a little roll from the gyroscopic coupling only


def test_wind_drag_pushes_along_wind():
    d = _dyn()
    for _ in range(500):
        d.step([W_H] * 4, (2.0, -1.0, 0.0), DT)
    dn, de, _ = VEHICLE.linear_drag_n_s_per_m
    assert d.vel_ned_m_s[0] > 0.0 and d.vel_ned_m_s[1] < 0.0
    deriv = d.derivative([0.0] * 12, *([W_H ** 2] * 4), 0.0, (2.0, -1.0, 0.0))
    assert deriv[3] == pytest.approx(dn * 2.0 / M, rel=1e-9)
    assert deriv[4] == pytest.approx(-de * 1.0 / M, rel=1e-9)


# --------------------------------------------------------------------------- integrator
def _manoeuvre(dt):
    d = _dyn((0.0, 0.0, -50.0), (0.2, -0.1, 0.5))
    d.x[3:6] = [1.0, -0.5, 0.3]
    d.x[9:12] = [0.3, -0.2, 0.5]
    rotors = [1.005 * W_H, 0.995 * W_H, 0.998 * W_H, 1.002 * W_H]
    _run(d, rotors, 1.0, dt)
    assert not d.crashed and not d.on_ground
    return np.array(d.x)


def test_rk4_is_fourth_order():
    x1, x2, x3 = _manoeuvre(0.02), _manoeuvre(0.01), _manoeuvre(0.005)
    d12 = np.abs(x1 - x2).max()
    d23 = np.abs(x2 - x3).max()
    assert d23 > 1e-12                      # above rounding, so the ratio means something
    ratio = d12 / d23
    assert ratio > 8.0, ratio
    assert ratio < 32.0, ratio


# --------------------------------------------------------------------------- crash
def test_crash_flag_when_tilted_beyond_90_deg():
    d = _dyn((0.0, 0.0, -50.0))
    rotors = [W_H, W_MIN, W_H, W_MAX]      # full roll torque
    crossed_at = None
    for k in range(1000):
        d.step(rotors, NO_WIND, DT)
        if abs(d.euler_rad[0]) > math.pi / 2:
            crossed_at = k
            break
        assert not d.crashed, (k, d.euler_rad)
    assert crossed_at is not None
    assert d.crashed


def test_not_crashed_at_80_deg_and_crash_on_hard_touchdown():
    d = _dyn((0.0, 0.0, -50.0), (math.radians(80), 0.0, 0.0))
    _run(d, [W_H] * 4, 0.01)
    assert not d.crashed
    # a drop from 1 m at idle lands at ~4 m/s, beyond the 2 m/s crash speed
    d = _dyn((0.0, 0.0, -1.0))
    _run(d, [W_MIN] * 4, 1.0)
    assert d.on_ground and d.crashed
    # a slow touchdown is not a crash
    d = _dyn((0.0, 0.0, -0.05))
    _run(d, [0.95 * W_H] * 4, 1.0)
    assert d.on_ground and not d.crashed


def test_mirror_spin_set_flips_yaw_torque_and_gyroscopic_terms():
    from dataclasses import replace

    d = QuadDynamics(replace(VEHICLE, front_rear_spin_cw=False))
    d.reset((0.0, 0.0, -10.0), (0.0, 0.0, 0.0))
    s = W_H ** 2
    x = list(d.x)
    x[9], x[10] = 0.3, -0.2
    om = 40.0
    jr = VEHICLE.rotor_inertia_kg_m2
    deriv = d.derivative(x, s - DELTA, s + DELTA, s - DELTA, s + DELTA, om, NO_WIND)
    # docs/model.md §3, mirror set: tau_psi = K_d(s1 - s2 + s3 - s4), tau_g = (+J_r q Om, -J_r p Om, 0)
    assert deriv[11] == pytest.approx((-KD * 4 * DELTA + (JX - JY) * 0.3 * -0.2) / JZ, rel=1e-9)
    assert deriv[9] == pytest.approx(jr * -0.2 * om / JX, rel=1e-9)
    assert deriv[10] == pytest.approx(-jr * 0.3 * om / JY, rel=1e-9)


def test_jit_matches_python(monkeypatch):
    """The numba-compiled RK4 step and the same functions run by CPython agree to 1e-12 (a twin is compared with
    a tolerance: LLVM may contract or reorder floating-point operations, tests.unit.bits.assert_close)."""
    import random

    from sitl import dynamics

    if not dynamics.JIT:
        pytest.skip("numba not in use (not installed, or NUMBA_DISABLE_JIT): the step runs as plain Python only")
    cfg = load_config()
    c = QuadDynamics(cfg.vehicle)._c
    compiled = dynamics.rk4_step
    monkeypatch.setattr(dynamics, "accel", dynamics.accel.py_func)   # the Python step calls Python accel
    rng = random.Random(7)
    for _ in range(200):
        x = tuple(rng.uniform(-1.0, 1.0) for _ in range(12))
        args = (x, rng.uniform(1e5, 4e5), rng.uniform(-1e4, 1e4), rng.uniform(-1e4, 1e4), rng.uniform(-1e4, 1e4),
                rng.uniform(-100.0, 100.0), rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-1, 1), c, 0.001)
        assert_close(compiled(*args), compiled.py_func(*args))


def test_compiled_hold_loop_matches_python(monkeypatch):
    """The compiled control-period loop (motor lag, RK4, ground contact, yaw wrap, crash test) and the same
    function run by CPython agree to 1e-12 (the ground and crash flags exactly), on the ground, in flight, with
    and without motor lag."""
    import random

    import numpy as np

    from sitl import dynamics

    if not dynamics.JIT:
        pytest.skip("numba not in use (not installed, or NUMBA_DISABLE_JIT): the loop runs as plain Python only")
    cfg = load_config()
    d = QuadDynamics(cfg.vehicle)
    compiled = dynamics.hold_steps
    monkeypatch.setattr(dynamics, "accel", dynamics.accel.py_func)
    monkeypatch.setattr(dynamics, "rk4_step", dynamics.rk4_step.py_func)
    rng = random.Random(11)
    for k in range(100):
        x = tuple(rng.uniform(-0.5, 0.5) for _ in range(12))
        if k % 3 == 0:
            x = x[:2] + (0.0,) + x[3:]                       # on the ground
        x = x[:8] + (rng.uniform(3.0, 3.14159),) + x[9:]     # yaw near +pi: the wrap is exercised
        w = tuple(rng.uniform(300.0, 550.0) for _ in range(4))
        cmd = tuple(rng.uniform(0.0, 550.0) for _ in range(4))
        winds = np.array([[rng.uniform(-3, 3) for _ in range(3)] for _ in range(5)])
        args = (x, w, cmd, 0.02 if k % 2 else 0.0, winds, d._c, 1e-3, d.kt, d.m * d.g, 2.0, k % 3 == 0, False)
        assert_close(compiled(*args), compiled.py_func(*args), where=f"case {k}")
