"""Gust rejection apart from settling (flightctl.campaign.gust): settled before the gust, pushed how far, back
in the band how soon after it; on hand-made trajectories whose answers are known."""

import numpy as np

from flightctl.campaign.gust import gust_metrics
from flightctl.campaign.summary import summarise

T = np.round(np.arange(0.0, 10.0 + 1e-9, 0.005), 6)
START, TARGET = np.zeros(3), np.array([1.0, 1.0, -1.0])


def _path(push_n_m: float, back_at_s: float):
    """Settled at the target from 1.5 s; the gust (6-8 s) pushes north by ``push_n_m`` until ``back_at_s``."""
    pos = np.tile(TARGET, (T.size, 1))
    pos[T < 1.5] = 0.0
    pos[(T >= 6.2) & (T < back_at_s), 0] += push_n_m
    return pos


def test_a_gust_after_settling_is_rejection_not_settling():
    g = gust_metrics(T, _path(0.12, 9.1), START, TARGET, (0.0, 10.0), 6.0, 2.0)
    assert g["settle_5pct_before_s"] == {"north": 1.5, "east": 1.5, "alt": 1.5}
    assert abs(g["peak_dev_m"]["north"] - 0.12) < 1e-12 and g["peak_dev_m"]["east"] == 0.0
    assert abs(g["recover_5pct_s"]["north"] - 1.1) < 1e-9           # back in the band at 9.1 s: 1.1 s after 8 s
    assert g["recover_5pct_s"]["east"] == 0.0
    not_back = gust_metrics(T, _path(0.12, 11.0), START, TARGET, (0.0, 10.0), 6.0, 2.0)
    assert not_back["recover_5pct_s"]["north"] is None
    inside = gust_metrics(T, _path(0.04, 9.1), START, TARGET, (0.0, 10.0), 6.0, 2.0)   # within 5 cm: never left
    assert inside["recover_5pct_s"]["north"] == 0.0
    assert gust_metrics(T, _path(0.1, 9.0), START, TARGET, (0.0, 10.0), 12.0, 2.0) == {}  # after the window


def test_the_gust_targets_and_percentiles_show_for_gust_scenarios_only():
    from flightctl.campaign.runner import flatten

    base = {"spec.kind": "study", "spec.config": "kf_sat", "spec.mass_scale": 1.0, "spec.noise_scale": 1.0,
            "error": None}
    rows = [{**base, "spec.wind": "gust:4",
             **flatten({"gust": gust_metrics(T, _path(0.12, back), START, TARGET, (0.0, 10.0), 6.0, 2.0)})}
            for back in (9.1, 11.0)] + [{**base, "spec.wind": "none"}]
    s = summarise(rows)
    gust = s["kf_sat wind=gust:4"]
    assert gust["targets"]["gust: settle_5pct<=3s before it"]["k"] == 2
    assert gust["targets"]["gust: back in 5% band by window end"]["k"] == 1
    assert abs(gust["percentiles"]["gust: peak deviation (worst axis)"]["p50"] - 120.0) < 1e-9
    assert "gust: back in 5% band by window end" not in s["kf_sat"]["targets"]
    assert "gust: peak deviation (worst axis)" not in s["kf_sat"]["percentiles"]


def test_a_run_that_ends_before_the_gust_has_no_gust_metrics():
    short = T < 2.0                                     # `--duration 2`: the record stops before the 6 s onset
    assert gust_metrics(T[short], _path(0.12, 9.1)[short], START, TARGET, (0.0, 10.0), 6.0, 2.0) == {}
