"""Closed-loop flights of the bundled simulator (flightctl.simulate) on the paper's mission
(docs/model.md §9, default params): the Kalman-filter configuration tracks the 1 m step tightly, the raw
configuration is poor by design but stays up."""

from __future__ import annotations

import numpy as np
import pytest

from flightctl.config import load_config, with_overrides
from flightctl.simulate import CONFIGS, Scenario, simulate

DURATION_S = 10.0
SEED = 1

# docs/model.md §6 default gains, the paper's raw step and no attitude feed-forward (the §12 setting)
PAPER_SETTING = [
    "controller.axes.north={lambda_per_s: 1.2, k: 1.0, boundary_layer: 0.3, sta_k1: 1.5, sta_k2: 1.0}",
    "controller.axes.east={lambda_per_s: 1.2, k: 1.0, boundary_layer: 0.3, sta_k1: 1.5, sta_k2: 1.0}",
    "controller.axes.altitude={lambda_per_s: 2.0, k: 2.0, boundary_layer: 0.3, sta_k1: 1.5, sta_k2: 1.0}",
    "controller.axes.roll={lambda_per_s: 8.0, k: 8.0, boundary_layer: 0.5, sta_k1: 8.0, sta_k2: 20.0}",
    "controller.axes.pitch={lambda_per_s: 8.0, k: 8.0, boundary_layer: 0.5, sta_k1: 8.0, sta_k2: 20.0}",
    "controller.attitude_feedforward=false",
    "mission.profiles.paper.segments[0].smooth_s=0",
]


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def runs(cfg):
    cache = {}

    def get(name, noise_scale=1.0, config=None):
        key = (name, noise_scale, config is not None)
        if key not in cache:
            est, sw = CONFIGS[name]
            cache[key] = simulate(config or cfg, est, sw,
                                  Scenario(seed=SEED, duration_s=DURATION_S, noise_scale=noise_scale), name=name)
        return cache[key]

    return get


def _err(rec, t0, t1=DURATION_S):
    """|true position - final target| (N, E, D) over t0 <= t <= t1 [m]."""
    m = (rec.t_s >= t0 - 1e-9) & (rec.t_s <= t1 + 1e-9)
    assert m.sum() > 0.9 * (t1 - t0) * rec.control_rate_hz
    return np.abs(rec.pos_ned_m[m] - rec.target_ned_m)


@pytest.mark.parametrize("name", ["kf_sat", "raw_sat"])
def test_no_crash(runs, name):
    rec = runs(name)
    assert not rec.crashed
    assert len(rec.t_s) == int(round(DURATION_S * rec.control_rate_hz))
    assert np.all(np.isfinite(rec.pos_ned_m))
    assert np.all(np.abs(rec.euler_rad[:, :2]) < np.radians(45))


def test_target_is_the_paper_step(runs):
    rec = runs("kf_sat")
    np.testing.assert_allclose(rec.target_ned_m, (1.0, 1.0, -1.0))
    np.testing.assert_allclose(rec.pos_ned_m[0], (0.0, 0.0, 0.0))


def test_kf_sat_reaches_and_holds_target(runs):
    rec = runs("kf_sat")
    e = _err(rec, 4.0)
    h = -rec.pos_ned_m[rec.t_s >= 4.0, 2]
    assert np.all(np.abs(h - 1.0) < 0.05), np.abs(h - 1.0).max()
    assert e[:, 0].max() < 0.05, e[:, 0].max()
    assert e[:, 1].max() < 0.05, e[:, 1].max()
    assert rec.meta["estimator"] == "kf" and rec.meta["switching"] == "sat"



def test_raw_sat_is_poor_but_bounded(runs):
    raw, kf = runs("raw_sat"), runs("kf_sat")
    e = _err(raw, 5.0)
    assert np.linalg.norm(e, axis=1).max() < 2.5
    # poor by design: far worse than the Kalman-filter configuration in steady state
    rms_raw = np.sqrt((_err(raw, 6.0) ** 2).mean())
    rms_kf = np.sqrt((_err(kf, 6.0) ** 2).mean())
    assert rms_raw > 5 * rms_kf, (rms_raw, rms_kf)
    assert raw.meta["estimator"] == "measured"


def test_raw_sat_paper_gains_within_0p6m(runs, cfg):
    rec = runs("raw_sat", config=with_overrides(cfg, PAPER_SETTING))
    assert not rec.crashed
    e = _err(rec, 5.0)
    assert np.linalg.norm(e, axis=1).max() < 0.6, np.linalg.norm(e, axis=1).max()


def test_kf_sat_noise_free_tracks_within_5mm(runs):
    rec = runs("kf_sat", noise_scale=0.0)
    assert not rec.crashed
    e = _err(rec, 3.0)
    assert e.max() < 0.005, e.max(axis=0)
    # noise-free, the estimate the controller used is the truth to well below the tracking error
    m = rec.t_s >= 3.0
    assert np.abs(rec.est_pos_ned_m[m] - rec.pos_ned_m[m]).max() < 0.005
