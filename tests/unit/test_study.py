"""Study helpers: seed parsing, target checks and the per-seed report (synthetic metrics)."""

from __future__ import annotations

import copy

import pytest

from flightctl.study import TARGETS, best_kf, chattering_ratio, parse_seeds, seeds_report

GOOD = {
    "settle_2pct_s": {"north": 2.0, "east": 2.1, "alt": 2.2},
    "overshoot_pct": {"north": 1.0, "east": 1.5, "alt": 0.5},
    "rms_ss_m": {"north": 0.005, "east": 0.006, "alt": 0.009},
    "tv_rate": {"U1": 8.0, "U2": 1.0, "U3": 1.0, "U4": 1.0},
    "sat_frac": 0.0,
    "crashed": False,
}


def _with(**changes):
    m = copy.deepcopy(GOOD)
    for key, value in changes.items():
        if isinstance(value, dict):
            m[key].update(value)
        else:
            m[key] = value
    return m


def test_parse_seeds():
    assert parse_seeds("1-8") == list(range(1, 9))
    assert parse_seeds("1,3, 5") == [1, 3, 5]
    assert parse_seeds("4") == [4]
    with pytest.raises(ValueError):
        parse_seeds(" , ")


def test_targets_pass_and_fail():
    assert all(t.check(GOOD) for t in TARGETS)
    failing = {
        "settle_2pct<=3.0s": _with(settle_2pct_s={"alt": None}),
        "overshoot<=2%": _with(overshoot_pct={"east": 2.01}),
        "rms_ss<=1cm": _with(rms_ss_m={"north": 0.0101}),
        "U1_tv<=10N/s": _with(tv_rate={"U1": 10.5}),
        "no_saturation": _with(sat_frac=0.0005),
        "not_crashed": _with(crashed=True),
    }
    for t in TARGETS:
        assert not t.check(failing[t.name]), t.name
        assert all(o.check(failing[t.name]) for o in TARGETS if o.name != t.name), t.name


def test_best_kf_prefers_more_targets_met():
    metrics = {"kf_sat": _with(rms_ss_m={"alt": 0.02}), "kf_sta": GOOD}
    assert best_kf(metrics) == "kf_sta"
    assert best_kf({"raw_sign": GOOD}) is None


def test_report_counts_and_chattering():
    raw = _with(tv_rate={"U1": 800.0})
    per_seed = {1: {"raw_sign": raw, "kf_sat": GOOD},
                2: {"raw_sign": _with(tv_rate={"U1": 300.0}), "kf_sat": _with(rms_ss_m={"alt": 0.02})}}
    assert chattering_ratio(per_seed[1], "kf_sat") == pytest.approx(100.0)
    text = seeds_report(per_seed)
    assert "rms_ss<=1cm 1/2" in text
    assert "chatter>=50x 1/2" in text          # 300 / 8 = 37.5x on seed 2
    assert text.rstrip().endswith("seeds meeting every target: 1/2")


def test_the_study_states_the_altitude_estimation_floor_beside_the_altitude_rms():
    from flightctl.config import load_config
    from flightctl.simulate import Scenario
    from flightctl.study import format_floor_table, run_study

    metrics, _ = run_study(load_config(), ["kf_sat"], Scenario(seed=1))
    f = metrics["kf_sat"]["estimation_floor"]
    assert 0.1 < f["liftoff_s"] < 0.5
    # the estimate's error over the steady window is at or above the bound, and the bound is near 5.7 mm
    assert f["alt_bound_ss_m"] == pytest.approx(0.0057, abs=0.0003)
    assert f["alt_est_rms_ss_m"] >= f["alt_bound_ss_m"]
    lines = format_floor_table(metrics).splitlines()
    assert lines[2].startswith("steady RMS alt [mm]")
    assert lines[4].startswith("alt Cramer-Rao bound [mm]")
    assert f"{1000 * f['alt_bound_ss_m']:.2f}" in lines[4]
