"""``flightctl tune``: gains and estimator noise tuned by optuna over campaigns on Dask, judged on other seeds.

* **Search space** (:func:`search_space`): the translational sliding-mode gains (λ, k, Φ; north and east
  share theirs, the vehicle is symmetric), for super-twisting also k1, k2, and the translational filter's Q
  (velocity noise, w rate noise horizontal and down). Each trial is a list of ``--set`` overrides.
* **Objective** (:func:`objective`, minimised), over a trial's runs on the *training* seeds: the nominal runs'
  miss rate summed over the targets (5 % by 2 s, 2 % by 3 s per axis, overshoot, RMS, U1 TV, saturation,
  crash), plus the robustness set's miss rate of 5 % by 3 s (a 4 m/s gust, mass 0.8 and 1.2, noise x 2),
  plus 0.1 x the p95 worst-axis 2 % settling time [s] (capped at the window) and 0.02 x the p95 U1 TV rate
  [N/s].
* **Optimiser**: optuna's TPE (or CMA-ES), seeded; ``parallel`` trials are asked at once (TPE with the
  constant liar, so they differ) and their runs go to the cluster together. The study lives in a SQLite
  database: a rerun with the same database resumes; trials interrupted are marked failed.
* **Seeds**: training and validation ranges must not overlap; the tuner only sees the training seeds. The
  report compares the best trial with the defaults on the validation seeds (pass rates with Wilson
  intervals), beside the training figures.
* **Output**: ``controller.yaml`` (and ``estimator.yaml``) in ``out``, whole section files that
  ``--params-file controller=...`` takes, and ``report.txt`` / ``report.json``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from flightctl.campaign import runner
from flightctl.campaign.spec import run_key
from flightctl.campaign.summary import TARGETS, summarise, worst_axis

__all__ = ["ROBUSTNESS", "NOMINAL_TARGETS", "search_space", "trial_overrides", "tuning_specs", "objective",
           "evaluate", "TuneResult", "tune"]

#: the robustness set: (label, wind, mass_scale, noise_scale)
ROBUSTNESS = (("gust:4", "gust:4", 1.0, 1.0), ("mass 0.8", "none", 0.8, 1.0), ("mass 1.2", "none", 1.2, 1.0),
              ("noise x2", "none", 1.0, 2.0))
NOMINAL_TARGETS = ("settle_5pct<=2s", "settle_2pct<=3s north", "settle_2pct<=3s east", "settle_2pct<=3s alt",
                   "overshoot<=2%", "rms_ss<=1cm", "U1_tv<=10N/s", "no_saturation", "not_crashed")
ROBUST_TARGET = "settle_5pct<=3s"


@dataclass(frozen=True)
class Param:
    """One tuned quantity: its name, range, log scale, and the params keys it sets."""

    name: str
    lo: float
    hi: float
    log: bool
    keys: tuple[str, ...]


def search_space(config: str, estimator: bool = True) -> list[Param]:
    """The tuned quantities for ``config`` (kf_sat, kf_sign or kf_sta); ``estimator``: the filter's Q too."""
    ax = "controller.axes"
    ne = lambda p: (f"{ax}.north.{p}", f"{ax}.east.{p}")  # noqa: E731
    space = [Param("ne_lambda", 1.0, 5.0, False, ne("lambda_per_s")), Param("ne_k", 0.5, 5.0, True, ne("k")),
             Param("ne_phi", 0.05, 0.5, True, ne("boundary_layer")),
             Param("alt_lambda", 2.0, 10.0, False, (f"{ax}.altitude.lambda_per_s",)),
             Param("alt_k", 0.5, 5.0, True, (f"{ax}.altitude.k",)),
             Param("alt_phi", 0.1, 0.6, True, (f"{ax}.altitude.boundary_layer",))]
    if config == "kf_sta":
        space += [Param("ne_sta_k1", 0.3, 5.0, True, ne("sta_k1")), Param("ne_sta_k2", 0.1, 5.0, True, ne("sta_k2")),
                  Param("alt_sta_k1", 0.3, 5.0, True, (f"{ax}.altitude.sta_k1",)),
                  Param("alt_sta_k2", 0.1, 5.0, True, (f"{ax}.altitude.sta_k2",))]
    if estimator:
        space += [Param("accel_noise", 0.001, 0.05, True, ("estimator.translational.accel_noise_m_s2",)),
                  Param("w_rate_ne", 0.003, 0.1, True, ("estimator.translational.w_rate_noise_m_s3[ne]",)),
                  Param("w_rate_d", 0.0003, 0.02, True, ("estimator.translational.w_rate_noise_m_s3[d]",))]
    return space


def defaults(cfg, space: list[Param]) -> dict[str, float]:
    """The params' current value of each tuned quantity (the first key's)."""
    out = {}
    for p in space:
        key = p.keys[0]
        if key.endswith("[ne]") or key.endswith("[d]"):
            vec = cfg.estimator.translational.w_rate_noise_m_s3
            out[p.name] = float(vec[0] if key.endswith("[ne]") else vec[2])
            continue
        obj = cfg
        for part in key.split("."):
            obj = getattr(obj, part)
        out[p.name] = float(obj)
    return out


def trial_overrides(values: dict[str, float], space: list[Param]) -> list[str]:
    """The ``--set`` overrides of one point of the space (sorted, so a point has one spelling)."""
    out = []
    w = {}
    for p in space:
        v = float(values[p.name])
        for key in p.keys:
            if key.endswith("[ne]"):
                w["ne"] = v
            elif key.endswith("[d]"):
                w["d"] = v
            else:
                out.append(f"{key}={v!r}")
    if w:
        out.append(f"estimator.translational.w_rate_noise_m_s3=[{w['ne']!r}, {w['ne']!r}, {w['d']!r}]")
    return sorted(out)


def tuning_specs(config: str, seeds, overrides: list[str], duration_s: float | None, robust: bool = True) -> list[dict]:
    """The run specs of one evaluation: the nominal scenario and (``robust``) the robustness set, each on
    every seed."""
    scen = [("nominal", "none", 1.0, 1.0)] + (list(ROBUSTNESS) if robust else [])
    return [{"kind": "study", "config": config, "seed": int(s), "wind": wind, "mass_scale": mass, "noise_scale": noise,
             "duration_s": duration_s, "profile": None, "set": list(overrides)}
            for _, wind, mass, noise in scen for s in seeds]


def _split(rows: list[dict]) -> tuple[list[dict], list[dict]]:
    nominal = [r for r in rows if r["spec.wind"] == "none" and r["spec.mass_scale"] == 1.0
               and r["spec.noise_scale"] == 1.0]
    return nominal, [r for r in rows if r not in nominal]


def objective(rows: list[dict], window_s: float = 10.0) -> tuple[float, dict]:
    """The tuning cost of one evaluation's rows (module docstring) and its parts."""
    nominal, robust = _split(rows)
    checks = {t.name: t.check for t in TARGETS}
    ok = lambda r: r.get("error") is None  # noqa: E731
    miss = {name: 1.0 - float(np.mean([ok(r) and bool(checks[name](r)) for r in nominal])) for name in NOMINAL_TARGETS}
    robust_miss = (1.0 - float(np.mean([ok(r) and bool(checks[ROBUST_TARGET](r)) for r in robust]))) if robust else 0.0
    settle = np.array([min(worst_axis(r, "settle_2pct_s"), window_s) if ok(r) else window_s for r in nominal])
    tv = np.array([r.get("tv_rate.U1") if ok(r) and r.get("tv_rate.U1") is not None else 1000.0 for r in nominal])
    p95_settle, p95_tv = float(np.percentile(settle, 95)), float(np.percentile(tv, 95))
    cost = sum(miss.values()) + robust_miss + 0.1 * p95_settle + 0.02 * p95_tv
    return float(cost), {"miss": miss, "robust_miss": robust_miss, "p95_settle_2pct_s": p95_settle,
                         "p95_u1_tv_n_s": p95_tv}


def evaluate(spec_lists: list[list[dict]], cfg, client=None, batch: int = 8) -> list[list[dict]]:
    """Run several evaluations' specs together (on ``client``'s cluster, else serially) and return each one's
    rows, in order."""
    digest, code = runner.params_digest(cfg), runner.code_version()
    items = [(run_key(s, digest, code), s) for specs in spec_lists for s in specs]
    if client is None:
        rows = runner.run_batch(items, cfg, digest, code)
    else:
        cfg_f = client.scatter(cfg, broadcast=True)
        futs = [client.submit(runner.run_batch, items[i:i + batch], cfg_f, digest, code, retries=2, pure=False)
                for i in range(0, len(items), batch)]
        rows = [r for f in futs for r in f.result()]
    by_key = {r["key"]: r for r in rows}
    return [[by_key[run_key(s, digest, code)] for s in specs] for specs in spec_lists]


@dataclass
class TuneResult:
    """What :func:`tune` did: trials complete in the study, the best trial's values and cost, and the files."""

    trials: int
    best_values: dict
    best_cost: float
    default_cost: float | None
    files: list
    report: str


def _targets_table(title_a: str, sa: dict, title_b: str, sb: dict, nominal_label: str) -> list[str]:
    """Per scenario, the targets the objective counts there, side by side."""
    lines = []
    for label in sa:
        if label not in sb:
            continue
        lines.append(f"  {label}:")
        wanted = NOMINAL_TARGETS if label == nominal_label else (ROBUST_TARGET, "not_crashed")
        names = [n for n in sa[label]["targets"] if n in sb[label]["targets"] and n in wanted]
        w = max(len(n) for n in names)
        lines.append(f"    {'target'.ljust(w)}  {title_a:>24s}  {title_b:>24s}")
        for n in names:
            a, b = sa[label]["targets"][n], sb[label]["targets"][n]
            cell = lambda t: f"{t['k']}/{t['n']} [{100 * t['lo']:.0f}, {100 * t['hi']:.0f}] %"  # noqa: E731
            lines.append(f"    {n.ljust(w)}  {cell(a):>24s}  {cell(b):>24s}")
    return lines


def _relabel(rows: list[dict]) -> list[dict]:
    """Rows with their overrides hidden from the scenario label (defaults and tuned share scenarios)."""
    return [{**r, "spec.set": "[]"} for r in rows]


def tune(cfg, config: str, train_seeds, val_seeds, trials: int, storage: Path, out: Path, *, study_name: str,
         parallel: int = 1, sampler: str = "tpe", estimator: bool = True, robust: bool = True,
         duration_s: float | None = None, client=None, seed: int = 0, say: Callable[[str], None] = print,
         on_trial: Callable[[int, float], None] = lambda n, cost: None) -> TuneResult:
    """Tune (module docstring): run trials until the study holds ``trials`` complete ones, then write the
    override files and the report to ``out``. ValueError if the seed ranges overlap."""
    import optuna
    import yaml

    from flightctl.config import to_dict, with_overrides

    overlap = sorted(set(train_seeds) & set(val_seeds))
    if overlap:
        raise ValueError(f"the training and validation seeds overlap ({overlap[0]}, ...): give disjoint ranges")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if client is not None:           # every worker warms its kernels once and runs our code version
        from flightctl.campaign.engine import _warm_workers

        _warm_workers(client, cfg, runner.code_version())
    space = search_space(config, estimator)
    window = tuple(cfg.mission.profiles[cfg.mission.default].metrics_window_s)
    duration_s = duration_s if duration_s is not None else float(window[1])
    samplers = {"tpe": lambda: optuna.samplers.TPESampler(seed=seed, constant_liar=True, multivariate=True),
                "cmaes": lambda: optuna.samplers.CmaEsSampler(seed=seed)}
    storage.parent.mkdir(parents=True, exist_ok=True)
    study = optuna.create_study(storage=f"sqlite:///{storage}", study_name=study_name, direction="minimize",
                                sampler=samplers[sampler](), load_if_exists=True)
    meta = {"config": config, "train_seeds": list(train_seeds), "space": [p.name for p in space],
            "robust": robust, "duration_s": duration_s, "code_version": runner.code_version()}
    if "flightctl" not in study.user_attrs:
        study.set_user_attr("flightctl", meta)
        study.enqueue_trial(defaults(cfg, space))       # the defaults are trial 0: the baseline, and TPE sees them
    elif study.user_attrs["flightctl"]["train_seeds"] != meta["train_seeds"] or \
            study.user_attrs["flightctl"]["config"] != config:
        raise ValueError(f"{storage}: study {study_name!r} was tuned with other seeds or another configuration; "
                         "use another --study-name or database")
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)       # interrupted last time

    def complete():
        return len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))

    pending = []
    try:
        while complete() < trials:
            pending = [study.ask() for _ in range(min(parallel, trials - complete()))]
            values = []
            for tr in pending:
                values.append({p.name: tr.suggest_float(p.name, p.lo, p.hi, log=p.log) for p in space})
            specs = [tuning_specs(config, train_seeds, trial_overrides(v, space), duration_s, robust) for v in values]
            results = evaluate(specs, cfg, client)
            for tr, rows in zip(pending, results):
                cost, parts = objective(rows, float(window[1]))
                tr.set_user_attr("parts", parts)
                study.tell(tr, cost)
                on_trial(tr.number, cost)
            pending = []
    finally:
        for tr in pending:
            study.tell(tr, state=optuna.trial.TrialState.FAIL)

    best = study.best_trial
    best_values = {p.name: best.params[p.name] for p in space}
    default_trial = next((t for t in study.get_trials(deepcopy=False) if t.number == 0
                          and t.state == optuna.trial.TrialState.COMPLETE), None)
    # validation: the defaults and the best on seeds the tuner never saw
    base = trial_overrides(defaults(cfg, space), space)
    tuned = trial_overrides(best_values, space)
    if tuned == base:            # the defaults won: their runs are the tuned runs
        val_default, = evaluate([tuning_specs(config, val_seeds, base, duration_s, robust)], cfg, client)
        val_tuned = val_default
    else:
        val_default, val_tuned = evaluate([tuning_specs(config, val_seeds, base, duration_s, robust),
                                           tuning_specs(config, val_seeds, tuned, duration_s, robust)], cfg, client)
    import pandas as pd

    s_def, s_tun = summarise(pd.DataFrame(_relabel(val_default))), summarise(pd.DataFrame(_relabel(val_tuned)))
    c_def, _ = objective(val_default, float(window[1]))
    c_tun, _ = objective(val_tuned, float(window[1]))
    wins = c_tun < c_def and all(
        s_tun[label]["targets"][n]["k"] >= s_def[label]["targets"][n]["k"]
        for label in s_def if label in s_tun for n in s_def[label]["targets"] if n in s_tun[label]["targets"]
        and (label == config and n in NOMINAL_TARGETS or label != config and n == ROBUST_TARGET))
    out.mkdir(parents=True, exist_ok=True)
    best_cfg = with_overrides(cfg, tuned)
    files = [out / "controller.yaml"]
    head = (f"# flightctl tune: {config}, best of {complete()} trials on training seeds {_seeds_text(train_seeds)} "
            f"(study {study_name!r} in {storage}); use with --params-file controller=THIS\n")
    files[0].write_text(head + yaml.safe_dump(to_dict(best_cfg.controller), sort_keys=False))
    if estimator:
        files.append(out / "estimator.yaml")
        files[1].write_text(head.replace("controller=THIS", "estimator=THIS")
                            + yaml.safe_dump(to_dict(best_cfg.estimator), sort_keys=False))
    lines = [f"flightctl tune: {config}, {complete()} trials (TPE)" if sampler == "tpe" else
             f"flightctl tune: {config}, {complete()} trials (CMA-ES)",
             f"training seeds {_seeds_text(train_seeds)}, validation seeds {_seeds_text(val_seeds)} (disjoint); "
             f"robustness set: {', '.join(r[0] for r in ROBUSTNESS) if robust else 'off'}",
             f"objective (lower is better): training defaults "
             f"{default_trial.value if default_trial else float('nan'):.4f}, best {best.value:.4f} (trial "
             f"{best.number}); validation defaults {c_def:.4f}, tuned {c_tun:.4f}",
             "best values: " + ", ".join(f"{k}={v:.4g}" for k, v in best_values.items())]
    parts = best.user_attrs.get("parts") or {}
    if parts:
        from flightctl.campaign.summary import wilson_interval

        n = len(list(train_seeds))
        lines.append(f"training pass rates of the best trial ({n} seeds, nominal; 95 % Wilson interval):")
        for name, miss in parts["miss"].items():
            k = int(round((1.0 - miss) * n))
            lo, hi = wilson_interval(k, n)
            lines.append(f"    {name:24s} {k}/{n} [{100 * lo:.0f}, {100 * hi:.0f}] %")
        if robust:
            k = int(round((1.0 - parts["robust_miss"]) * n * len(ROBUSTNESS)))
            lo, hi = wilson_interval(k, n * len(ROBUSTNESS))
            lines.append(f"    {ROBUST_TARGET + ' (robustness set)':24s} {k}/{n * len(ROBUSTNESS)} "
                         f"[{100 * lo:.0f}, {100 * hi:.0f}] %")
    lines.append("validation pass rates (95 % Wilson interval), defaults vs tuned:")
    lines += _targets_table("defaults", s_def, "tuned", s_tun, config)
    lines.append("verdict: the tuned values " + ("win on the validation seeds, nominal and robustness set: they may "
                                                  "be adopted" if wins else "do not win on every validation target: "
                                                  "keep the defaults"))
    report = "\n".join(lines) + "\n"
    (out / "report.txt").write_text(report)
    (out / "report.json").write_text(json.dumps(
        {"config": config, "trials": complete(), "best_trial": best.number, "best_values": best_values,
         "training": {"default": default_trial.value if default_trial else None, "best": best.value,
                      "best_parts": best.user_attrs.get("parts")},
         "validation": {"default": c_def, "tuned": c_tun, "default_summary": s_def, "tuned_summary": s_tun},
         "wins": wins, "overrides": tuned}, indent=2, allow_nan=False, default=_nan_none))
    files += [out / "report.txt", out / "report.json"]
    return TuneResult(complete(), best_values, float(best.value), default_trial.value if default_trial else None,
                      files, report)


def _nan_none(v):
    return None if isinstance(v, float) and math.isnan(v) else str(v)


def _seeds_text(seeds) -> str:
    seeds = list(seeds)
    if seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds))
