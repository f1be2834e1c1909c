"""Unit tests of sitl.mixer (docs/model.md §5: allocation matrix, inverse, saturation order)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightctl.config import load_config
from sitl.mixer import Mixer

VEHICLE = load_config().vehicle
KT = VEHICLE.thrust_coeff_n_s2_per_rad2
KD = VEHICLE.drag_torque_coeff_nm_s2_per_rad2
ARM = VEHICLE.arm_length_m
W_MIN = VEHICLE.min_speed_rad_s
W_MAX = VEHICLE.max_speed_rad_s
W2_MIN, W2_MAX = W_MIN ** 2, W_MAX ** 2
W_HOVER = VEHICLE.hover_speed_rad_s
HOVER_N = VEHICLE.mass_kg * VEHICLE.gravity_m_s2
# full-scale of each channel, for "relative" comparisons of components that may be ~0
FULL_SCALE = (4 * KT * W2_MAX, ARM * KT * W2_MAX, ARM * KT * W2_MAX, 2 * KD * W2_MAX)

#: docs/model.md §5 allocation matrix, written out independently of the code (default spin set)
M_DEFAULT = np.array([
    [KT, KT, KT, KT],
    [0.0, -ARM * KT, 0.0, ARM * KT],
    [ARM * KT, 0.0, -ARM * KT, 0.0],
    [-KD, KD, -KD, KD],
])

SET = settings(max_examples=150, deadline=None, derandomize=True)


@pytest.fixture(scope="module")
def mixer():
    return Mixer(VEHICLE)


def _close(a, b, rel=1e-9):
    """Component-wise |a - b| <= rel * max(|b|, full scale of the channel)."""
    for i, (x, y) in enumerate(zip(a, b)):
        assert abs(x - y) <= rel * max(abs(y), FULL_SCALE[i]), (i, x, y)


def _within_limits(w):
    for wi in w:
        assert math.isfinite(wi)
        assert W_MIN * (1 - 1e-12) <= wi <= W_MAX * (1 + 1e-12), w


# interior fraction of the feasible squared-speed box, so nothing sits on a limit by rounding
_frac = st.floats(min_value=1e-3, max_value=1 - 1e-3, allow_nan=False)
feasible_w_sq = st.tuples(_frac, _frac, _frac, _frac).map(
    lambda f: tuple(W2_MIN + fi * (W2_MAX - W2_MIN) for fi in f))


# --------------------------------------------------------------------------- matrix and inverse
def test_forward_matches_model_md_matrix(mixer):
    rng = np.random.default_rng(3)
    for _ in range(20):
        w_sq = rng.uniform(W2_MIN, W2_MAX, 4)
        np.testing.assert_allclose(mixer.forward(tuple(w_sq)), M_DEFAULT @ w_sq, rtol=1e-12, atol=1e-15)


@SET
@given(feasible_w_sq)
def test_inverse_round_trip(w_sq):
    mx = Mixer(VEHICLE)
    u = mx.forward(w_sq)                      # a U inside the feasible set
    w_back = mx.inverse(u)
    np.testing.assert_allclose(w_back, w_sq, rtol=1e-9)
    np.testing.assert_allclose(w_back, np.linalg.solve(M_DEFAULT, np.array(u)), rtol=1e-9)
    _close(mx.forward(w_back), u)


@SET
@given(feasible_w_sq)
def test_feasible_command_is_applied_unchanged(w_sq):
    mx = Mixer(VEHICLE)
    u = mx.forward(w_sq)
    res = mx.mix(*u)
    _close(res.u_applied, u)
    np.testing.assert_allclose(np.square(res.rotor_rad_s), w_sq, rtol=1e-9)
    assert res.rotor_sat == (False, False, False, False)
    assert res.yaw_desat is False


# --------------------------------------------------------------------------- saturation order
def test_u1_clamped_to_limits_first(mixer):
    lo = mixer.mix(-50.0, 0.0, 0.0, 0.0)
    assert lo.u_applied[0] == pytest.approx(4 * KT * W2_MIN, rel=1e-12)
    assert all(w == pytest.approx(W_MIN, rel=1e-12) for w in lo.rotor_rad_s)
    hi = mixer.mix(1e4, 0.0, 0.0, 0.0)
    assert hi.u_applied[0] == pytest.approx(4 * KT * W2_MAX, rel=1e-12)
    assert all(w == pytest.approx(W_MAX, rel=1e-12) for w in hi.rotor_rad_s)
    # The clamp happens before the torques are allocated: an over-large U1 together with a
    # torque demand gives exactly the allocation of U1_max with that torque demand.
    u1_max = 4 * KT * W2_MAX
    for torques in [(0.5, 0.0, 0.0), (0.0, -0.7, 0.1), (0.3, 0.3, -0.2)]:
        a = mixer.mix(3 * u1_max, *torques)
        b = mixer.mix(u1_max, *torques)
        assert a.rotor_rad_s == b.rotor_rad_s
        assert a.u_applied[0] <= u1_max * (1 + 1e-12)
    # and likewise at the bottom: U1 below idle is raised to U1_min before allocation
    u1_min = 4 * KT * W2_MIN
    assert mixer.mix(-3.0, 0.05, 0.0, 0.0).rotor_rad_s == mixer.mix(u1_min, 0.05, 0.0, 0.0).rotor_rad_s


@pytest.mark.parametrize("u4", [5.0, -5.0, 2.0, -1.5])
@pytest.mark.parametrize("u23", [(0.0, 0.0), (1.0, -0.8), (-1.2, 0.6)])
def test_yaw_is_lowest_priority(mixer, u4, u23):
    u1 = HOVER_N
    res = mixer.mix(u1, u23[0], u23[1], u4)
    ua = res.u_applied
    # U1..U3 are kept exactly (to rounding) ...
    assert ua[0] == pytest.approx(u1, rel=1e-9)
    assert ua[1] == pytest.approx(u23[0], rel=1e-9, abs=1e-9 * FULL_SCALE[1])
    assert ua[2] == pytest.approx(u23[1], rel=1e-9, abs=1e-9 * FULL_SCALE[2])
    # ... and the yaw torque is scaled down, keeping its sign
    assert res.yaw_desat is True
    alpha = ua[3] / u4
    assert 0.0 < alpha < 1.0
    _within_limits(res.rotor_rad_s)
    # alpha is the *largest* feasible one: some rotor sits on a limit (to rounding)
    w_sq = np.square(res.rotor_rad_s)
    gap = np.minimum(np.abs(w_sq - W2_MIN), np.abs(w_sq - W2_MAX)).min()
    assert gap <= 1e-9 * W2_MAX
    # analytic alpha: base rotors plus alpha times the yaw column, largest alpha within the box
    base = np.linalg.solve(M_DEFAULT, [u1, u23[0], u23[1], 0.0])
    col = np.linalg.solve(M_DEFAULT, [0.0, 0.0, 0.0, u4])
    limits = np.where(col > 0, (W2_MAX - base) / col, (W2_MIN - base) / col)
    assert alpha == pytest.approx(min(1.0, limits.min()), rel=1e-9)


def test_small_yaw_is_not_desaturated(mixer):
    res = mixer.mix(HOVER_N, 0.2, -0.1, 0.3)
    assert res.yaw_desat is False
    assert res.u_applied[3] == pytest.approx(0.3, rel=1e-9)


def test_huge_roll_demand_clips_rotors(mixer):
    res = mixer.mix(HOVER_N, 50.0, 0.0, 0.0)
    # +roll needs the left rotor (4) fast and the right one (2) slow: both clip
    assert res.rotor_sat == (False, True, False, True)
    assert res.rotor_rad_s[3] == pytest.approx(W_MAX, rel=1e-12)
    assert res.rotor_rad_s[1] == pytest.approx(W_MIN, rel=1e-12)
    assert res.rotor_rad_s[0] == pytest.approx(W_HOVER, rel=1e-9)
    assert res.rotor_rad_s[2] == pytest.approx(W_HOVER, rel=1e-9)
    # the applied torque is what the clipped rotors make, positive but far below the demand
    assert res.u_applied[1] == pytest.approx(ARM * KT * (W2_MAX - W2_MIN), rel=1e-9)
    assert res.yaw_desat is False
    neg = mixer.mix(HOVER_N, -50.0, 0.0, 0.0)
    assert neg.rotor_sat == (False, True, False, True)
    assert neg.u_applied[1] == pytest.approx(-ARM * KT * (W2_MAX - W2_MIN), rel=1e-9)


def test_omega_r_definition(mixer):
    res = mixer.mix(HOVER_N, 0.1, -0.2, 0.3)
    w = res.rotor_rad_s
    assert res.omega_r_rad_s == w[0] - w[1] + w[2] - w[3]
    # +U4 (default spin set) speeds up rotors 2 and 4, so Omega_r < 0, and vice versa
    assert res.omega_r_rad_s < -1.0
    assert mixer.mix(HOVER_N, 0.1, -0.2, -0.3).omega_r_rad_s > 1.0
    assert mixer.mix(HOVER_N, 0.0, 0.0, 0.0).omega_r_rad_s == pytest.approx(0.0, abs=1e-9)


_any = st.one_of(
    st.floats(min_value=-1e12, max_value=1e12, allow_nan=False),
    st.sampled_from([0.0, -0.0, 1e12, -1e12, 1e-300, -1e-300, 29.43, 0.66, 4.12, -4.12, 0.82, -0.82]),
)


@settings(max_examples=400, deadline=None, derandomize=True)
@given(_any, _any, _any, _any)
def test_rotor_speeds_within_limits_for_any_input(u1, u2, u3, u4):
    res = Mixer(VEHICLE).mix(u1, u2, u3, u4)
    _within_limits(res.rotor_rad_s)
    assert all(math.isfinite(v) for v in res.u_applied)
    w = res.rotor_rad_s
    assert res.omega_r_rad_s == w[0] - w[1] + w[2] - w[3]
    assert 4 * KT * W2_MIN * (1 - 1e-12) <= res.u_applied[0] <= 4 * KT * W2_MAX * (1 + 1e-12)
    # a rotor that is not flagged as saturated is strictly inside the limits
    for wi, sat in zip(w, res.rotor_sat):
        if not sat:
            assert W2_MIN * (1 - 1e-12) <= wi * wi <= W2_MAX * (1 + 1e-12)


@pytest.mark.parametrize("u", [(HOVER_N, 1e308, 0.0, 1e308), (HOVER_N, 0.0, 0.0, math.inf),
                               (1e308, -1e308, 1e308, -1e308), (math.nan, 0.1, 0.1, 0.1),
                               (HOVER_N, math.nan, -math.inf, math.nan), (math.inf, math.inf, math.inf, math.inf),
                               (-math.inf, 0.0, 0.0, 0.0)])
def test_rotor_speeds_within_limits_for_overflowing_or_non_finite_input(mixer, u):
    # huge finite torques used to overflow to inf in inverse() and give NaN rotor speeds
    res = mixer.mix(*u)
    _within_limits(res.rotor_rad_s)
    assert all(math.isfinite(v) for v in res.u_applied)
    assert math.isfinite(res.omega_r_rad_s)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.floats(), st.floats(), st.floats(), st.floats())
def test_rotor_speeds_within_limits_for_any_float(u1, u2, u3, u4):
    res = Mixer(VEHICLE).mix(u1, u2, u3, u4)
    _within_limits(res.rotor_rad_s)
    assert all(math.isfinite(v) for v in res.u_applied)


# --------------------------------------------------------------------------- spin set
def test_mirror_spin_set_flips_yaw_row(mixer):
    mirror = Mixer(replace(VEHICLE, front_rear_spin_cw=False))
    m_default = np.column_stack([mixer.forward(tuple(e)) for e in np.eye(4)])
    m_mirror = np.column_stack([mirror.forward(tuple(e)) for e in np.eye(4)])
    np.testing.assert_allclose(m_default, M_DEFAULT, rtol=1e-12)
    np.testing.assert_allclose(m_mirror[:3], M_DEFAULT[:3], rtol=1e-12)
    np.testing.assert_allclose(m_mirror[3], KD * np.array([1.0, -1.0, 1.0, -1.0]), rtol=1e-12)
    # +U4 speeds up 2 and 4 for the default set, 1 and 3 for the mirror set
    a = mixer.mix(HOVER_N, 0.0, 0.0, 0.3).rotor_rad_s
    b = mirror.mix(HOVER_N, 0.0, 0.0, 0.3).rotor_rad_s
    assert a[1] > a[0] and a[3] > a[2]
    assert b[0] > b[1] and b[2] > b[3]
    assert mirror.mix(HOVER_N, 0.0, 0.0, 0.3).u_applied[3] == pytest.approx(0.3, rel=1e-9)
    # the mirror set's inverse still round-trips
    u = (HOVER_N, 0.4, -0.3, 0.2)
    _close(mirror.forward(mirror.inverse(u)), u)
