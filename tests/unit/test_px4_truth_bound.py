"""The PX4 SIH truth figures (tests/firmware/px4_truth.py) on made-up records: the wander in the targets'
window and the targets on the truth come out as constructed (no firmware needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.firmware.px4_truth import EARTH_RADIUS_M, truth_metrics, wander_in_window

LAT0, LON0 = 47.397742, 8.545594


def _records(wander_north_m, true_north_m, t_end_s=12.0, boot0_s=20.0, host0_s=1000.0):
    """Truth and LOCAL_POSITION_NED rows at 50 Hz and flight.csv rows at 100 Hz over mission time [0, t_end]:
    the vehicle's true north ``true_north_m(t)``, PX4's estimate that plus ``wander_north_m(t)``; the
    reference a 1 m north step done by 2 s; east and down still."""
    t = np.arange(0.0, t_end_s, 0.02)
    lat = (LAT0 + np.degrees(true_north_m(t) / EARTH_RADIUS_M)) * 1e7
    truth = [(host0_s + ti, la, LON0 * 1e7, 500_000.0) for ti, la in zip(t, lat)]
    lpos = [(host0_s + ti, boot0_s + ti, true_north_m(ti) + wander_north_m(ti), 0.0, 0.0, 0.0, 0.0, 0.0)
            for ti in t]
    rows = [{"t_s": str(ti), "t_autopilot_us": str(int((boot0_s + ti) * 1e6)),
             "ref_north_m": str(min(ti / 2.0, 1.0)), "ref_east_m": "0.0", "ref_down_m": "0.0"}
            for ti in np.arange(0.0, t_end_s, 0.01)]
    return truth, lpos, rows


def test_wander_in_window_is_the_estimates_largest_move_against_the_truth_over_3_to_10_s():
    truth, lpos, rows = _records(lambda t: 0.02 * t, lambda t: np.minimum(np.asarray(t) / 2.0, 1.0))
    w = wander_in_window(truth, lpos, rows)
    assert w["north"]["max_m"] == pytest.approx(0.20, abs=0.005)     # 0.02 m/s for 10 s
    assert w["east"]["max_m"] == pytest.approx(0.0, abs=1e-3) and w["alt"]["max_m"] == pytest.approx(0.0, abs=1e-3)


def test_truth_metrics_judge_the_vehicle_not_the_estimate():
    # the vehicle stops 8 cm short: on the truth north never settles in the 5 % band, whatever the estimate says
    truth, lpos, rows = _records(lambda t: 0.08 * min(t / 2.0, 1.0),
                                 lambda t: 0.92 * np.minimum(np.asarray(t) / 2.0, 1.0))
    m = truth_metrics(truth, lpos, rows)
    assert m["north"]["settle_5pct_s"] is None
    assert m["north"]["overshoot_pct"] == 0.0
    # on target: settled when the step ends (2 s), no overshoot
    truth, lpos, rows = _records(lambda t: 0.0, lambda t: np.minimum(np.asarray(t) / 2.0, 1.0))
    m = truth_metrics(truth, lpos, rows)
    assert m["north"]["settle_5pct_s"] == pytest.approx(1.9, abs=0.05)
    assert m["east"]["settle_5pct_s"] == 0.0 and math.isclose(m["alt"]["overshoot_pct"], 0.0)


def test_too_short_records_give_none():
    truth, lpos, rows = _records(lambda t: 0.0, lambda t: 0.0 * t, t_end_s=1.0)
    assert wander_in_window(truth, lpos, rows) is None and truth_metrics(truth, lpos, rows) is None
