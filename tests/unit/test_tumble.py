"""The tumble rule (flightctl.estimation.tumble): one test per row of its table, and the raw-sensor estimator
re-initialising on it (a spin past the gyro's range, then rest upside down)."""

from __future__ import annotations

import math

from flightctl.config import load_config
from flightctl.estimation.sensor_ekf import SensorEstimator
from flightctl.estimation.tumble import TumbleConfig, TumbleState, tumble_step
from flightctl.types import BaroSample, ImuSample

CFG = TumbleConfig()
G = 9.80665


def test_row_spin_is_remembered_and_reinitialises_nothing_yet():
    s, why = tumble_step(TumbleState(), 1_000, 30.0, 2.0, 15.0)
    assert why is None and s.spun
    s, why = tumble_step(s, 2_000, 25.0, 0.0, 0.1)        # still spinning, even if the force looks like gravity
    assert why is None and s.spun


def test_row_settled_after_a_spin_reinitialises_and_resets():
    s, _ = tumble_step(TumbleState(), 1_000, 30.0, 2.0, 15.0)
    s, why = tumble_step(s, 2_000, 2.0, 0.1, 0.2)        # slowing, not calm yet
    assert why is None and s.spun
    s, why = tumble_step(s, 3_000, 3.0, 0.1, 5.0)        # calm rates but accelerating: not yet
    assert why is None
    s, why = tumble_step(s, 4_000, 0.1, 0.1, 0.2)
    assert why is not None and "spun" in why and s == TumbleState()


def test_row_tilt_lost_needs_the_disagreement_for_hold_s():
    s, why = tumble_step(TumbleState(), 0, 0.2, 1.2, 0.1)
    assert why is None and s.disagree_since_us == 0
    s, why = tumble_step(s, 400_000, 0.2, 1.2, 0.1)
    assert why is None
    s, why = tumble_step(s, int(CFG.hold_s * 1e6), 0.2, 1.2, 0.1)
    assert why is not None and "tilt 69 deg" in why and s == TumbleState()


def test_row_otherwise_a_break_in_the_disagreement_restarts_the_timer():
    s, _ = tumble_step(TumbleState(), 0, 0.2, 1.2, 0.1)
    s, why = tumble_step(s, 300_000, 0.2, 0.1, 0.1)       # agrees again
    assert why is None and s.disagree_since_us is None
    s, _ = tumble_step(s, 400_000, 0.2, 1.2, 0.1)
    s, why = tumble_step(s, 800_000, 0.2, 1.2, 0.1)       # 0.4 s since it began again: not yet
    assert why is None and s.disagree_since_us == 400_000


def test_a_tilt_disagreement_while_accelerating_or_turning_or_under_60_deg_is_the_gates_business():
    """(log171, 9 s before its crash: 32 deg for half a second in flight, with a good estimate)"""
    for rate, err, dev in ((0.2, 1.2, 3.0), (1.0, 1.2, 0.1), (0.2, 0.56, 0.1)):
        s = TumbleState()
        for k in range(20):
            s, why = tumble_step(s, k * 100_000, rate, err, dev)
            assert why is None
        assert s.disagree_since_us is None


def test_nan_never_reinitialises():
    s, why = tumble_step(TumbleState(True), 0, 0.1, math.nan, math.nan)
    assert why is None


def _imu(t_us, gyro, f):
    return ImuSample(t_us, tuple(gyro), tuple(f))


def test_the_estimator_reinitialises_after_a_saturated_spin():
    """Level at rest, then a roll spin at 60 rad/s read by a gyro clipped at 35 rad/s (the integrated roll is
    wrong by about 180 deg of the true 1.5 turns), then rest upside down: the tilt is taken again from the
    accelerometer, and the altitude from the barometer."""
    est = SensorEstimator(load_config().estimator.sensor_ekf)
    t = 0
    dt = 4_000
    samples = []
    for _ in range(500):                       # 2 s level at rest
        t += dt
        samples.append(_imu(t, (0.0, 0.0, 0.0), (0.0, 0.0, -G)))
        if t % 40_000 == 0:
            samples.append(BaroSample(t, 0.0))
    est.process(samples)
    roll_true = 0.0
    samples = []
    for _ in range(int(0.5 * 9.42 / 60.0 * 1e6 / dt) * 2):       # 1.5 turns at 60 rad/s, gyro clipped
        t += dt
        roll_true += 60.0 * dt * 1e-6
        c, s = math.cos(roll_true), math.sin(roll_true)
        samples.append(_imu(t, (35.0, 0.0, 0.0), (0.0, -G * s, -G * c)))
    est.process(samples)
    samples = []
    for _ in range(750):                       # 3 s at rest, upside down, 1 m up on a table
        t += dt
        samples.append(_imu(t, (0.0, 0.0, 0.0), (0.0, 0.0, G)))
        if t % 40_000 == 0:
            samples.append(BaroSample(t, 1.0))
    est.process(samples)
    e = est.estimate()
    tilt = math.degrees(math.acos(math.cos(e.euler_rad[0]) * math.cos(e.euler_rad[1])))
    assert tilt > 177.0
    assert abs(-e.pos_ned_m[2] - 1.0) < 0.2
    assert est.tumbles == 1 and "spun" in est.reinit_reason
