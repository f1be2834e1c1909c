"""``flightctl study``: the paper's SMC vs SMC-KF study, in-process (no MAVLink).

Runs the paper's scenario (docs/model.md §9) for each configuration of
:data:`flightctl.simulate.CONFIGS` from the same seed, so every configuration sees the same sensor
noise and wind, computes the metrics of docs/model.md §9 (:mod:`flightctl.metrics`), prints the table,
and optionally writes the JSON and the figures that reproduce the paper's Figures 2-12.

``--seeds A-B`` repeats the study over several seeds and reports, per seed and in total, which
of the study's targets (:data:`TARGETS`) the best Kalman-filtered configuration meets.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from flightctl.estimation.floor import floor_metrics
from flightctl.metrics import compute_metrics, format_table
from flightctl.simulate import CONFIGS, Scenario, simulate

POSITION_AXES = ("north", "east", "alt")


@dataclass(frozen=True)
class Target:
    """A pass/fail criterion on one configuration's metrics dict."""

    name: str
    check: Callable[[dict], bool]


def _all_axes(key: str, pred) -> Callable[[dict], bool]:
    return lambda m: all(m[key][ax] is not None and pred(m[key][ax]) for ax in POSITION_AXES)


#: Nominal targets of the core issue for the best Kalman-filtered configuration.
TARGETS = (
    Target("settle_2pct<=3.0s", _all_axes("settle_2pct_s", lambda v: v <= 3.0)),
    Target("overshoot<=2%", _all_axes("overshoot_pct", lambda v: v <= 2.0)),
    Target("rms_ss<=1cm", _all_axes("rms_ss_m", lambda v: v <= 0.010)),
    Target("U1_tv<=10N/s", lambda m: m["tv_rate"]["U1"] is not None and m["tv_rate"]["U1"] <= 10.0),
    Target("no_saturation", lambda m: m["sat_frac"] == 0.0),
    Target("not_crashed", lambda m: not m["crashed"]),
)


def check_configs(configs) -> list[str]:
    """The configuration names, each checked against :data:`CONFIGS` (ValueError naming the unknown ones)."""
    configs = list(configs)
    unknown = [c for c in configs if c not in CONFIGS]
    if unknown:
        raise ValueError(f"unknown configuration{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}; "
                         f"choose from {', '.join(CONFIGS)}")
    if not configs:
        raise ValueError(f"no configuration given; choose from {', '.join(CONFIGS)}")
    return configs


def iter_study(cfg, configs=tuple(CONFIGS), scenario: Scenario = Scenario()):
    """Simulate each configuration in turn; yield (name, metrics dict, RunRecord) as each one completes (so
    that an interrupted study keeps the configurations already done). The names are checked first
    (:func:`check_configs`)."""
    configs = check_configs(configs)
    window = tuple(cfg.mission.profiles[scenario.profile or cfg.mission.default].metrics_window_s)
    for name in configs:
        estimator, law = CONFIGS[name]
        rec = simulate(cfg, estimator, law, scenario, name)
        m = compute_metrics(rec, window_s=window)
        m["config"] = name
        m["estimator"] = estimator
        m["switching"] = law
        m["seed"] = rec.meta["seed"]
        m["wind"] = rec.meta["wind"]
        m["noise_scale"] = scenario.noise_scale
        m["mass_scale"] = scenario.mass_scale
        m["estimator_rejected"] = rec.meta["rejected"]
        # the altitude estimate against the Cramer-Rao floor of these sensors (flightctl.estimation.floor)
        m["estimation_floor"] = floor_metrics(cfg, rec, m["steady_window_s"], scenario.noise_scale)
        yield name, m, rec


def run_study(cfg, configs=tuple(CONFIGS), scenario: Scenario = Scenario()) -> tuple[dict, dict]:
    """Simulate each configuration; return ({name: metrics dict}, {name: RunRecord})."""
    metrics, records = {}, {}
    for name, m, rec in iter_study(cfg, configs, scenario):
        metrics[name] = m
        records[name] = rec
    return metrics, records


def format_floor_table(metrics: dict) -> str:
    """The altitude rows beside the estimation floor, one column per configuration (the layout of
    :func:`flightctl.metrics.format_table`): the steady RMS of the true height about its target, that of the
    estimate's error, and the Cramer-Rao bound's sigma over the same window (flightctl.estimation.bound)."""
    rows = (("steady RMS alt [mm]", lambda m: (m.get("rms_ss_m") or {}).get("alt")),
            ("alt estimate error RMS [mm]", lambda m: (m.get("estimation_floor") or {}).get("alt_est_rms_ss_m")),
            ("alt Cramer-Rao bound [mm]", lambda m: (m.get("estimation_floor") or {}).get("alt_bound_ss_m")))
    names = list(metrics)
    cells = [["n.a." if f(metrics[n]) is None else f"{1000 * f(metrics[n]):.2f}" for n in names] for _, f in rows]
    w0 = max(len("steady window"), *(len(label) for label, _ in rows))
    widths = [max(len(n), *(len(c[j]) for c in cells)) for j, n in enumerate(names)]
    lines = [" | ".join(["steady window".ljust(w0)] + [n.rjust(w) for n, w in zip(names, widths)])]
    lines.append("-+-".join(["-" * w0] + ["-" * w for w in widths]))
    for (label, _), c in zip(rows, cells):
        lines.append(" | ".join([label.ljust(w0)] + [v.rjust(w) for v, w in zip(c, widths)]))
    return "\n".join(lines) + "\n"


def best_kf(metrics: dict) -> str | None:
    """The best Kalman-filtered configuration (kf_sat or kf_sta): most targets met, then lowest
    worst-axis 2 % settling time."""
    cands = [c for c in ("kf_sat", "kf_sta") if c in metrics]
    if not cands:
        return None

    def score(c):
        m = metrics[c]
        met = sum(t.check(m) for t in TARGETS)
        st = max((v if v is not None else 1e9) for v in m["settle_2pct_s"].values())
        return (-met, st)

    return min(cands, key=score)


def chattering_ratio(metrics: dict, name: str) -> float | None:
    """U1 TV rate of raw_sign divided by that of ``name`` (the '>= 50x' chattering target)."""
    if "raw_sign" not in metrics or name not in metrics:
        return None
    a, b = metrics["raw_sign"]["tv_rate"]["U1"], metrics[name]["tv_rate"]["U1"]
    if a is None or not b:
        return None
    return a / b


def parse_seeds(text: str) -> list[int]:
    """'1-8' -> [1..8]; '1,3,5' -> [1, 3, 5]; '4' -> [4]; '1-3,7' -> [1, 2, 3, 7].

    Raises ValueError, saying what was expected, for anything else: a word, a negative seed, a range whose end
    is before its start ('8-1'), an empty list."""
    out: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        a, dash, b = part.partition("-")
        if not a.strip().isdigit() or (dash and not b.strip().isdigit()):
            raise ValueError(f"seeds {text!r}: {part!r} is not a seed (an integer >= 0) or a range A-B; "
                             "expected e.g. '1-8', '1,3,5' or '4'")
        lo = int(a)
        hi = int(b) if dash else lo
        if hi < lo:
            raise ValueError(f"seeds {text!r}: the range {part!r} ends before it starts; did you mean '{hi}-{lo}'?")
        out.extend(range(lo, hi + 1))
    if not out:
        raise ValueError(f"no seeds in {text!r}; expected e.g. '1-8', '1,3,5' or '4'")
    return out


def seeds_report(per_seed: dict[int, dict]) -> str:
    """Per-seed pass/fail table of :data:`TARGETS` for the best KF configuration, plus totals.

    When raw_sign was run too, a last column checks that the best configuration's U1 TV rate is at
    least 50x lower than raw_sign's (the chattering target)."""
    names = [t.name for t in TARGETS]
    with_chatter = all("raw_sign" in m for m in per_seed.values())
    if with_chatter:
        names.append("chatter>=50x")
    lines = ["seed  config  " + "  ".join(names)]
    totals = dict.fromkeys(names, 0)
    all_ok = 0
    for seed, metrics in per_seed.items():
        best = best_kf(metrics)
        row = [f"{seed:4d}  {best or '-':6s}"]
        checks = [best is not None and t.check(metrics[best]) for t in TARGETS]
        if with_chatter:
            ratio = chattering_ratio(metrics, best) if best else None
            checks.append(ratio is not None and ratio >= 50.0)
        all_ok += all(checks)
        for name, ok in zip(names, checks):
            totals[name] += ok
            row.append(("pass" if ok else "FAIL").center(len(name)))
        lines.append("  ".join(row))
    n = len(per_seed)
    lines.append("seeds meeting each target: " + ", ".join(f"{k} {v}/{n}" for k, v in totals.items()))
    lines.append(f"seeds meeting every target: {all_ok}/{n}")
    return "\n".join(lines)


def write_json(path: Path, payload) -> None:
    """Write JSON (strict: no NaN) to path, creating parent directories."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2, allow_nan=False) + "\n")
