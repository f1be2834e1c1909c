"""flightctl tune (flightctl.campaign.tune): the search space, the objective, seeds apart, resume, output files."""

import optuna
import pytest

from flightctl.campaign.tune import (NOMINAL_TARGETS, defaults, objective, search_space, trial_overrides, tune,
                                     tuning_specs)
from flightctl.config import load_config, with_overrides


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.mark.parametrize("config", ["kf_sat", "kf_sta"])
def test_the_defaults_as_overrides_give_back_the_params(cfg, config):
    space = search_space(config)
    again = with_overrides(cfg, trial_overrides(defaults(cfg, space), space))
    assert again.controller == cfg.controller and again.estimator == cfg.estimator
    moved = with_overrides(cfg, trial_overrides({**defaults(cfg, space), "ne_k": 3.5, "w_rate_d": 0.001}, space))
    assert moved.controller.axes.north.k == moved.controller.axes.east.k == 3.5
    assert moved.estimator.translational.w_rate_noise_m_s3[2] == 0.001
    assert all(p.lo <= defaults(cfg, space)[p.name] <= p.hi for p in space)   # the defaults are in the space


def _row(seed, ok, **spec):
    r = {"spec.wind": "none", "spec.mass_scale": 1.0, "spec.noise_scale": 1.0, "error": None, "crashed": False,
         "sat_frac": 0.0, "tv_rate.U1": 8.0, **spec}
    for ax in ("north", "east", "alt"):
        r.update({f"settle_2pct_s.{ax}": 2.0 if ok else None, f"settle_5pct_s.{ax}": 1.9 if ok else 4.0,
                  f"overshoot_pct.{ax}": 1.0, f"rms_ss_m.{ax}": 0.005})
    return r


def test_the_objective_counts_misses_and_prefers_the_better_runs():
    good = [_row(s, True) for s in range(4)] + [_row(s, True, **{"spec.wind": "gust:4"}) for s in range(4)]
    worse = [_row(s, s > 0) for s in range(4)] + [_row(s, s > 1, **{"spec.wind": "gust:4"}) for s in range(4)]
    c_good, parts = objective(good)
    c_worse, parts_w = objective(worse)
    assert parts["robust_miss"] == 0 and all(v == 0 for v in parts["miss"].values())
    assert c_good == pytest.approx(0.1 * 2.0 + 0.02 * 8.0)
    assert parts_w["robust_miss"] == 0.5 and parts_w["miss"]["settle_2pct<=3s alt"] == 0.25
    assert c_worse > c_good
    assert set(parts["miss"]) == set(NOMINAL_TARGETS)


def test_specs_cover_the_robustness_set_on_every_seed():
    specs = tuning_specs("kf_sat", [1, 2, 3], ["controller.axes.north.k=2.0"], 10.0)
    assert len(specs) == 15
    assert {(s["wind"], s["mass_scale"], s["noise_scale"]) for s in specs} == {
        ("none", 1.0, 1.0), ("gust:4", 1.0, 1.0), ("none", 0.8, 1.0), ("none", 1.2, 1.0), ("none", 1.0, 2.0)}
    assert all(s["set"] == ["controller.axes.north.k=2.0"] for s in specs)


def test_tune_keeps_seeds_apart_resumes_and_writes_params_files(cfg, tmp_path):
    with pytest.raises(ValueError, match="overlap"):
        tune(cfg, "kf_sat", [1, 2], [2, 3], 1, tmp_path / "t.db", tmp_path, study_name="s")
    kw = dict(study_name="s", robust=False, duration_s=2.5, say=lambda line: None)
    seen = []
    res = tune(cfg, "kf_sat", [1], [5], 2, tmp_path / "t.db", tmp_path, on_trial=lambda n, c: seen.append(n), **kw)
    assert res.trials == 2 and seen == [0, 1]
    assert res.default_cost is not None and res.best_cost <= res.default_cost
    # a rerun with more trials resumes the stored study: trials 0 and 1 are not run again
    res = tune(cfg, "kf_sat", [1], [5], 3, tmp_path / "t.db", tmp_path, on_trial=lambda n, c: seen.append(n), **kw)
    assert res.trials == 3 and seen == [0, 1, 2]
    study = optuna.load_study(study_name="s", storage=f"sqlite:///{tmp_path / 't.db'}")
    assert len(study.trials) == 3
    # the output files are whole section files that --params-file takes, holding the best trial's values
    tuned = load_config(files={"controller": tmp_path / "controller.yaml", "estimator": tmp_path / "estimator.yaml"})
    best = study.best_trial.params
    assert tuned.controller.axes.altitude.k == pytest.approx(best["alt_k"])
    assert tuned.estimator.translational.accel_noise_m_s2 == pytest.approx(best["accel_noise"])
    report = (tmp_path / "report.txt").read_text()
    assert "training seeds 1-1, validation seeds 5-5 (disjoint)" in report and "verdict:" in report
    assert "training pass rates of the best trial (1 seeds" in report and "validation pass rates" in report
    # another seed range under the same study name is refused (its trials were judged on other seeds)
    with pytest.raises(ValueError, match="other seeds"):
        tune(cfg, "kf_sat", [2], [5], 3, tmp_path / "t.db", tmp_path, **kw)
