"""The truth-against-estimate analysis of tests/firmware/px4_truth.py on synthetic records (no firmware)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.firmware.px4_truth import best_hold, estimate_error, loop_margins


def _records(err_north_m, t_s, noise_m=0.0, seed=0):
    """A vehicle still at the origin (truth), and an estimate that reads err_north_m(t) north of it."""
    rng = np.random.default_rng(seed)
    lat0 = 47.3977 * 1e7
    truth = [(t, lat0, 8.5456 * 1e7, 489_400.0) for t in t_s]
    lpos = [(t, 10.0 + t, e + rng.normal(0, noise_m) if noise_m else e, 0.0, 0.0, 0.0, 0.0, 0.0)
            for t, e in zip(t_s, err_north_m)]
    return truth, lpos


def test_estimate_error_measures_the_wander_its_rate_and_the_noise():
    t = np.arange(0.0, 8.0, 0.02)
    wander = 0.05 * np.sin(2 * math.pi * t / 4.0)          # 10 cm peak to peak, at most 7.9 cm/s
    truth, lpos = _records(wander, t, noise_m=0.003)
    e = estimate_error(truth, lpos, 10.0, 18.0)["north"]
    assert e["error_p2p_m"] == pytest.approx(0.10, abs=0.015)
    assert e["error_rate_max_m_s"] == pytest.approx(0.05 * 2 * math.pi / 4.0, rel=0.15)
    assert e["noise_std_m"] == pytest.approx(0.003, rel=0.25)
    assert estimate_error(truth, lpos, 30.0, 40.0) is None            # no samples in the window


def test_a_stiff_fast_loop_has_margins_and_a_delayed_one_loses_them():
    gm, pm = loop_margins(3.0, 3.0, 1.0, 0.05, 0.0, 1.0)
    assert gm > 5 and pm > 50
    gm, pm = loop_margins(3.0, 3.0, 1.0, 0.25, 0.3, 1.0)
    assert gm < 2 or pm < 30


def test_best_hold_follows_a_slow_wander_and_not_a_fast_one():
    t = np.arange(0.0, 10.0, 0.02)
    slow = best_hold(t, 0.2 * np.sin(2 * math.pi * t / 10.0), 1.0, 0.15, 0.1, 1.0)
    fast = best_hold(t, 0.2 * np.sin(2 * math.pi * t / 1.0), 1.0, 0.15, 0.1, 1.0)
    assert slow["peak_m"] < 0.05 < fast["peak_m"]
    assert slow["gain_margin"] >= 2.0 and slow["phase_margin_deg"] >= 45.0


def test_the_model_step_overshoots_without_the_lead_and_a_wander_can_defeat_every_loop():
    from tests.firmware.px4_truth import best_step, model_step

    settle, over = model_step(3.0, 3.0, 1.0, 0.153, 0.095)            # flightctl's PX4 north/east gains
    assert 2.0 < settle < 3.0 and over > 8.0
    settle, over = model_step(3.0, 3.0, 1.0, 0.153, 0.095, lead_s=0.25)
    assert settle < 2.0 and over < 2.0
    t = np.arange(0.0, 10.0, 0.02)
    calm = best_step((t, 0.01 * np.sin(t)), 1.0, 0.153, 0.095)
    assert calm["score"] <= 1.0 and calm["gain_margin"] >= 2.0
    rough = best_step((t, 0.15 * np.sin(2 * math.pi * t / 3.0)), 1.0, 0.153, 0.095)   # 15 cm at 0.3 m/s
    assert rough["score"] > 1.0
