"""The thrust scale k (flightctl.estimation.thrust_scale): its pure functions, the estimator learning it in flight,
the controller flying with it, and the closed loop with a vehicle 20 % lighter or heavier than the params say
(the robustness set of docs/results.md §3)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from flightctl.config import load_config
from flightctl.control.controller import SmcController
from flightctl.estimation import thrust_scale as ts
from flightctl.estimation.kalman import KalmanEstimator
from flightctl.metrics import compute_metrics
from flightctl.simulate import Scenario, simulate
from flightctl.types import AttitudeSample, BaroSample, Estimate, ImuSample, PositionSample, Reference

CFG = load_config()
G = CFG.vehicle.gravity_m_s2
M = CFG.vehicle.mass_kg


def _with_thrust_scale(cfg, on: bool = True, **extra):
    tt = replace(cfg.estimator.translational, thrust_scale=on, **extra)
    return replace(cfg, estimator=replace(cfg.estimator, translational=tt))


# ------------------------------------------------------------------------------------------------ pure functions
def test_update_learns_k_from_the_specific_force_within_a_tenth_of_a_second():
    """A vehicle 20 % lighter at hover thrust (m g): the accelerometer reads 1.25 g along -z; 20 samples of
    0.2 m/s^2 noise (0.1 s at 200 Hz) bring k from the prior 1 +- 0.3 to 1.25 within 1 %."""
    rng = np.random.default_rng(3)
    k, var = 1.0, 0.3 ** 2
    for _ in range(20):
        f_z = -1.25 * G + rng.normal(0.0, 0.2)
        k, var, used = ts.update(k, var, f_z, M * G, M, G, 0.0, 0.3 ** 2, 25.0)
        assert used
    assert abs(k - 1.25) < 0.0125
    assert math.sqrt(var) < 0.01


def test_update_refuses_idle_thrust_a_wild_sample_and_stays_bounded():
    k, var = 1.0, 0.01 ** 2
    # idle thrust (below 0.3 g per configured mass): nothing to learn from
    assert ts.update(k, var, -2.0, 0.2 * M * G, M, G, 0.0, 0.09, 25.0) == (k, var, False)
    # a 30 m/s^2 spike (an impact) against a prior of 1 % is far outside the gate
    assert ts.update(k, var, -G - 30.0, M * G, M, G, 0.0, 0.09, 25.0) == (k, var, False)
    # with the gate open, a sample saying k = 5 is clamped
    k2, _, used = ts.update(1.0, 1.0, -5.0 * G, M * G, M, G, 0.0, 1e-6, 1e12)
    assert used and k2 == ts.K_MAX


def test_update_removes_the_drag_along_body_z():
    """The specific force includes the linear drag's body-z share: with it given, k is unbiased."""
    drag_z = 0.4
    f_z = -1.1 * G + drag_z
    k, _, _ = ts.update(1.0, 0.09, f_z, M * G, M, G, drag_z, 1e-4, 25.0)
    assert k == pytest.approx(1.1, abs=1e-4)


def test_drag_along_the_body_z_axis():
    # level: body z is NED down, and the down drag acts on it alone
    assert ts.drag_along((0.0, 0.0, 1.0), (1.0, 2.0, 3.0), (-0.2, -0.1, -0.5)) == pytest.approx(-1.5)
    assert ts.drag_along((1.0, 0.0, 0.0), (1.0, 2.0, 3.0), (-0.2, -0.1, -0.5)) == pytest.approx(-0.2)


def test_lag_thrust_is_the_rotors_first_order_response():
    assert ts.lag_thrust(10.0, 20.0, 0.005, 0.0) == 20.0            # no lag: the command
    assert ts.lag_thrust(10.0, 20.0, 0.05, 0.05) == pytest.approx(10.0 + 10.0 * (1.0 - math.exp(-1.0)))
    assert ts.lag_thrust(10.0, 20.0, 0.0, 0.05) == 10.0             # no time: no change


def test_predict_variance_is_a_random_walk():
    assert ts.predict_variance(1e-4, 2.0, 0.0) == 1e-4
    assert ts.predict_variance(1e-4, 2.0, 0.01) == pytest.approx(1e-4 + 2e-4)


def test_transfer_keeps_the_model_acceleration_at_this_thrust():
    z_b = (0.1, -0.2, math.sqrt(1.0 - 0.05))
    w0, k0, h = (0.05, -0.02, 0.3), 1.0, 9.0
    w1 = ts.transfer_to_w(w0, 0.2, h, z_b)
    before = [-k0 * h * z + w for z, w in zip(z_b, w0)]
    after = [-(k0 + 0.2) * h * z + w for z, w in zip(z_b, w1)]
    assert after == pytest.approx(before, abs=1e-12)


# ------------------------------------------------------------------------------------------------ estimator
def _hover_flight(est, k_true: float, seconds: float, seed: int = 0):
    """Feed est a hover at 1 m: thrust m g commanded, the accelerometer reading k_true g (noise 0.2), attitude
    level, the position and barometer at 1 m (noise 0.02 / 0.05)."""
    rng = np.random.default_rng(seed)
    est.declare_airborne()
    est.set_actuators((M * G, 0.0, 0.0, 0.0), 0.0)
    for i in range(1, int(seconds * 200) + 1):
        t = i * 5000
        s = [ImuSample(t, tuple(rng.normal(0.0, 0.02, 3)), (0.0, 0.0, -k_true * G + rng.normal(0.0, 0.2))),
             AttitudeSample(t, tuple(rng.normal(0.0, 0.01, 3)))]
        if i % 4 == 0:
            s += [PositionSample(t, rng.normal(0.0, 0.02), rng.normal(0.0, 0.02)), BaroSample(t, 1.0 + rng.normal(0.0, 0.05))]
        est.process(s)
        est.predict_to(t)
    return est.estimate()


def test_estimator_learns_the_thrust_scale_in_flight_and_keeps_the_acceleration_model():
    cfg = _with_thrust_scale(CFG)
    est = KalmanEstimator(cfg.estimator, cfg.vehicle, (0.0, 0.0, -1.0), 0.0, 0, on_ground=False)
    e = _hover_flight(est, 1.25, 0.25)
    assert e.thrust_scale == pytest.approx(1.25, abs=0.01)
    # the model's vertical acceleration at this thrust, -k g + g + w_D, is the truth's -0.25 g: what k took, w gave
    # back, and w has learnt the rest
    a_model = -e.thrust_scale * G + G + e.accel_dist_ned_m_s2[2]
    assert a_model == pytest.approx(-0.25 * G, abs=0.1)


def test_estimator_without_the_thrust_scale_reports_one():
    est = KalmanEstimator(CFG.estimator, CFG.vehicle, (0.0, 0.0, -1.0), 0.0, 0, on_ground=False)
    assert _hover_flight(est, 1.25, 0.25).thrust_scale == 1.0


def test_estimator_learns_nothing_on_the_pad():
    """On the ground the specific force is the ground reaction (1 g whatever the thrust): k must stay 1."""
    cfg = _with_thrust_scale(CFG)
    est = KalmanEstimator(cfg.estimator, cfg.vehicle, (0.0, 0.0, 0.0), 0.0, 0, on_ground=True)
    est.set_actuators((0.9 * M * G, 0.0, 0.0, 0.0), 0.0)
    for i in range(1, 101):
        est.process([ImuSample(i * 5000, (0.0, 0.0, 0.0), (0.0, 0.0, -G))])
    assert est.landed() and est.estimate().thrust_scale == 1.0


# ------------------------------------------------------------------------------------------------ controller
def test_controller_flies_the_estimated_thrust_scale():
    ctrl = SmcController(CFG.controller, CFG.vehicle)
    ref = Reference(pos_ned_m=(0.0, 0.0, -1.0), vel_ned_m_s=(0.0, 0.0, 0.0), acc_ned_m_s2=(0.0, 0.0, 0.0),
                    yaw_rad=0.0, tilt_ff_rad=(0.0, 0.0), tilt_rate_ff_rad_s=(0.0, 0.0),
                    tilt_accel_ff_rad_s2=(0.0, 0.0), phase="goto", landing=False)
    base = dict(t_us=0, pos_ned_m=(0.0, 0.0, -0.98), vel_ned_m_s=(0.0, 0.0, 0.0), accel_dist_ned_m_s2=(0.0, 0.0, 0.0),
                euler_rad=(0.0, 0.0, 0.0), euler_rates_rad_s=(0.0, 0.0, 0.0))
    u_nominal = ctrl.update(Estimate(**base), ref, 0.0, 0.005).u1_n
    u_light = ctrl.update(Estimate(**base, thrust_scale=1.25), ref, 0.0, 0.005).u1_n
    assert u_light == pytest.approx(u_nominal / 1.25, rel=1e-12)
    assert ctrl.update(Estimate(**base), ref, 0.0, 0.005).u1_n == u_nominal     # back to k = 1: as before


# ------------------------------------------------------------------------------------------------ closed loop
def _worst_5pct(cfg, mass_scale: float, seed: int) -> float:
    rec = simulate(cfg, "kf", "sat", Scenario(seed=seed, mass_scale=mass_scale), "kf_sat")
    m = compute_metrics(rec, window_s=(0.0, 10.0))
    return max(v if v is not None else math.inf for v in m["settle_5pct_s"].values())


@pytest.mark.parametrize("mass_scale", [0.8, 1.2])
def test_mismatched_mass_settles_within_5pct_by_3s_with_the_thrust_scale(mass_scale):
    """Seed 1 (the study's): without the thrust scale the vehicle 20 % lighter settles within 5 % after 3.1 s and
    the one 20 % heavier after 8.7 s; with it, both by 2.0 s."""
    assert _worst_5pct(CFG, mass_scale, 1) > 3.0
    assert _worst_5pct(_with_thrust_scale(CFG), mass_scale, 1) <= 2.0
