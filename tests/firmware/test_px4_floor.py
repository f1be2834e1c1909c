"""The horizontal estimation floor's computation (tests/firmware/px4_floor.py) against cases with a closed form.
No firmware needed."""

from __future__ import annotations

import math

import pytest

from tests.firmware.px4_floor import displacement_floor


def test_a_perfect_accelerometer_knows_the_displacement_exactly():
    # the fix's error is common to the start and to now: with the motion known exactly it cancels
    r = displacement_floor(0.0, 125.0, 0.2, 0.06, pad_s=2.0, t_end_s=5.0, window_s=(1.0, 5.0), n_mc=200)
    assert max(r["std_m"]) < 1e-6
    assert r["p_in_band"] == 1.0


def test_without_a_fix_the_error_is_the_accelerometer_noise_integrated_twice():
    # a still start, then only the accelerometer: var = sigma^2 dt t^3 / 3 (continuous limit)
    acc, hz, t = 0.19, 125.0, 2.0
    r = displacement_floor(acc, hz, 1e6, None, pad_s=1.0, t_end_s=t, window_s=(0.0, t), n_mc=4000, seed=3)
    expect = math.sqrt(acc ** 2 / hz * t ** 3 / 3.0)
    assert r["std_m"][-1] == pytest.approx(expect, rel=0.02)
    # and the Monte Carlo's errors have that spread: P(|N(0, s)| <= 5 cm at t) bounds the whole window's
    p_end = math.erf(0.05 / (expect * math.sqrt(2.0)))
    assert r["p_in_band"] <= p_end + 0.03


def test_the_fix_bounds_the_error_and_more_noise_makes_the_band_rarer():
    quiet = displacement_floor(0.05, 125.0, 0.196, 0.057, n_mc=1000)
    noisy = displacement_floor(0.19, 125.0, 0.196, 0.057, n_mc=1000)
    assert quiet["std_m"][-1] < noisy["std_m"][-1] < 0.06
    assert noisy["p_in_band"] < quiet["p_in_band"] < 1.0
    # knowing the future too helps, but not to certainty
    for r in (quiet, noisy):
        assert r["p_in_band"] <= r["p_in_band_smoothed"] < 1.0


def test_the_smoother_of_a_still_vehicle_is_the_average_of_every_fix():
    # no motion information at all but a still vehicle (no accelerometer noise, velocity known 0 on the pad and
    # no fix velocity): the displacement is exactly 0, whatever the fixes say, so the smoother knows it exactly
    r = displacement_floor(0.0, 50.0, 0.2, None, pad_s=1.0, t_end_s=2.0, window_s=(0.5, 2.0), n_mc=300)
    assert r["p_in_band_smoothed"] == 1.0
