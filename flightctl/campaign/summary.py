"""A campaign's summary: per scenario, each target's pass rate with its 95 % Wilson interval, percentiles of the
metrics, and the altitude estimator's efficiency against the Cramér–Rao floor over time after lift-off.

Pure functions of the results table (a pandas DataFrame, one row per run; :mod:`flightctl.campaign.table`),
plus the figures (matplotlib, Agg).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from flightctl.estimation.floor import EFFICIENCY_TIMES_S

__all__ = ["Target", "TARGETS", "wilson_interval", "scenario_label", "summarise", "format_summary",
           "plot_summary", "PERCENTILES", "worst_axis"]

AXES = ("north", "east", "alt")
PERCENTILES = (50, 95, 99)


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95 % Wilson score interval (default ``z``) of a proportion of ``k`` successes in ``n`` trials.
    (0, 1) for n = 0."""
    if n <= 0:
        return 0.0, 1.0
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def chi2_quantile(p_z: float, n: int) -> float:
    """Quantile of the chi-square distribution with ``n`` degrees of freedom at the standard-normal quantile
    ``p_z`` (Wilson-Hilferty: within about 1 % for n >= 5)."""
    a = 2.0 / (9.0 * n)
    return n * max(0.0, 1.0 - a + p_z * math.sqrt(a)) ** 3


def efficiency_interval(eff: float, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95 % interval of an efficiency (bound variance / mean square of n zero-mean Gaussian errors): n times
    the mean square over the error variance is chi-square with n degrees of freedom."""
    return eff * chi2_quantile(-z, n) / n, eff * chi2_quantile(z, n) / n


def _v(row, col):
    v = row.get(col)
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return None
    return v


def _le(col: str, limit: float, axes=AXES) -> Callable[[dict], bool]:
    def check(row):
        vals = [_v(row, f"{col}.{a}") for a in axes] if axes else [_v(row, col)]
        return all(v is not None and v <= limit for v in vals)
    return check


@dataclass(frozen=True)
class Target:
    """A pass/fail criterion on one run's row (flat columns); a missing value fails. ``needs``: a column
    the target is about; a scenario whose table has none of its runs with it does not report the target
    (a study has no ``completed``; a flight's table has no ``sat_frac``)."""

    name: str
    check: Callable[[dict], bool]
    needs: str = ""


def _no_saturation(row) -> bool:
    if _v(row, "sat_frac") is not None:
        return _v(row, "sat_frac") == 0.0
    per_rotor = _v(row, "rotor_sat_frac")
    return per_rotor is not None and all(float(x) == 0.0 for x in per_rotor)


#: the failsafes an outage of the link calls for: the telemetry (or its heartbeat) went stale
_OUTAGE_FAILSAFES = ("telemetry stale", "heartbeat stale")


def _failsafe_as_called(row) -> bool:
    """A flight's failsafes are the ones its faults call for: none without an outage (then the mission must be
    completed), and after an outage none or a stale-telemetry landing only, landed and disarmed, never crashed."""
    from flightctl.campaign.spec import link_has_outage

    fs = _v(row, "failsafe")
    if not link_has_outage(_v(row, "spec.link")):
        return fs is None and bool(_v(row, "completed"))
    if fs is None:
        return bool(_v(row, "completed"))
    return (str(fs).startswith(_OUTAGE_FAILSAFES) and not _v(row, "crashed")
            and "landed and disarmed" in str(_v(row, "message") or ""))


#: the campaign's targets (a run's row passes or fails each)
TARGETS = (
    Target("settle_5pct<=2s", _le("settle_5pct_s", 2.0)),
    Target("settle_5pct<=3s", _le("settle_5pct_s", 3.0)),
    Target("settle_2pct<=3s north", _le("settle_2pct_s", 3.0, ("north",))),
    Target("settle_2pct<=3s east", _le("settle_2pct_s", 3.0, ("east",))),
    Target("settle_2pct<=3s alt", _le("settle_2pct_s", 3.0, ("alt",))),
    Target("overshoot<=2%", _le("overshoot_pct", 2.0)),
    Target("rms_ss<=1cm", _le("rms_ss_m", 0.010)),
    Target("U1_tv<=10N/s", _le("tv_rate.U1", 10.0, ())),
    Target("no_saturation", _no_saturation, "rotor_sat_frac"),
    Target("not_crashed", lambda r: _v(r, "crashed") is False or _v(r, "crashed") == 0),
    Target("completed", lambda r: bool(_v(r, "completed")), "completed"),
    Target("no_failsafe", lambda r: _v(r, "failsafe") is None and bool(_v(r, "completed")), "completed"),
    Target("failsafe_as_called", _failsafe_as_called, "completed"),
    # a gust after settling (flightctl.campaign.gust): settled before it, and back in the band after it
    Target("gust: settle_5pct<=3s before it", _le("gust.settle_5pct_before_s", 3.0), "gust.peak_dev_m.north"),
    Target("gust: back in 5% band by window end", lambda r: all(_v(r, f"gust.recover_5pct_s.{a}") is not None
                                                               for a in AXES), "gust.peak_dev_m.north"),
)


def worst_axis(row: dict, col: str) -> float:
    """The largest of a per-axis metric over north, east and altitude; inf if any axis has none (not settled)."""
    vals = [_v(row, f"{col}.{a}") for a in AXES]
    return math.inf if any(v is None for v in vals) else float(max(vals))


#: the distributions summarised per scenario: name -> (value of a row, display scale, unit)
METRICS = {
    "settle_2pct_s (worst axis)": (lambda r: worst_axis(r, "settle_2pct_s"), 1.0, "s"),
    "settle_5pct_s (worst axis)": (lambda r: worst_axis(r, "settle_5pct_s"), 1.0, "s"),
    "overshoot (worst axis)": (lambda r: worst_axis(r, "overshoot_pct"), 1.0, "%"),
    "steady RMS (worst axis)": (lambda r: worst_axis(r, "rms_ss_m") * 1000.0, 1.0, "mm"),
    "U1 TV rate": (lambda r: _v(r, "tv_rate.U1") if _v(r, "tv_rate.U1") is not None else math.inf, 1.0, "N/s"),
    "gust: peak deviation (worst axis)": (lambda r: worst_axis(r, "gust.peak_dev_m") * 1000.0, 1.0, "mm"),
    "gust: recovery after it (worst axis)": (lambda r: worst_axis(r, "gust.recover_5pct_s"), 1.0, "s"),
}
#: metrics reported only for scenarios that have them (a column their runs carry)
_METRIC_NEEDS = {"gust: peak deviation (worst axis)": "gust.peak_dev_m.north",
                 "gust: recovery after it (worst axis)": "gust.peak_dev_m.north"}

_SCENARIO_COLS = ("spec.kind", "spec.config", "spec.wind", "spec.mass_scale", "spec.noise_scale", "spec.link",
                  "spec.duration_s", "spec.profile", "spec.set")


def scenario_label(row: dict) -> str:
    """A scenario's label from a row's spec columns (everything but the seed)."""
    from flightctl.campaign.spec import scenario_name

    spec = {k[5:]: row.get(k) for k in _SCENARIO_COLS}
    label = scenario_name(spec)
    if row.get("spec.set") not in (None, "[]"):
        label += " set=" + ",".join(json.loads(row["spec.set"]))
    return label


def summarise(df) -> dict:
    """The summary of a results table: ``{scenario label: {n, errors, targets: {name: {k, n, rate, lo, hi}},
    percentiles: {metric: {unit, p50, p95, p99}}, efficiency: {"<t>s": {bound_mm, error_rms_mm, efficiency}}}}``
    (None where undefined; inf percentiles, a run not settled, are None too). Failed runs (``error``) count
    against every target."""
    rows = df.to_dict("records") if hasattr(df, "to_dict") else list(df)
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(scenario_label(r), []).append(r)
    out = {}
    for label, rs in groups.items():
        ok = [r for r in rs if _v(r, "error") is None]
        n = len(rs)
        targets = {}
        for t in TARGETS:
            if t.needs and all(_v(r, t.needs) is None for r in rs):
                continue
            k = sum(bool(t.check(r)) for r in ok)
            lo, hi = wilson_interval(k, n)
            targets[t.name] = {"k": k, "n": n, "rate": k / n if n else None, "lo": lo, "hi": hi}
        pct = {}
        for name, (f, scale, unit) in METRICS.items():
            if name in _METRIC_NEEDS and all(_v(r, _METRIC_NEEDS[name]) is None for r in rs):
                continue
            vals = np.array([f(r) for r in ok], dtype=float) * scale
            entry = {"unit": unit}
            for p in PERCENTILES:
                v = float(np.percentile(vals, p, method="higher")) if len(vals) else None
                entry[f"p{p}"] = v if v is not None and math.isfinite(v) else None
            pct[name] = entry
        eff = {}
        for x in EFFICIENCY_TIMES_S:
            key = f"{x:g}s"
            errs = [_v(r, f"estimation_floor.alt_err_m.{key}") for r in ok]
            errs = np.array([e for e in errs if e is not None], dtype=float)
            bounds = [_v(r, f"estimation_floor.alt_bound_m.{key}") for r in ok]
            bounds = np.array([b for b in bounds if b is not None], dtype=float)
            if len(errs) == 0 or len(bounds) == 0:
                eff[key] = {"bound_mm": None, "error_rms_mm": None, "efficiency": None, "lo": None, "hi": None,
                            "n": int(len(errs))}
                continue
            ms, bv = float(np.mean(errs ** 2)), float(np.mean(bounds ** 2))
            e = bv / ms if ms > 0 else None
            lo, hi = efficiency_interval(e, len(errs)) if e is not None else (None, None)
            eff[key] = {"bound_mm": 1000 * math.sqrt(bv), "error_rms_mm": 1000 * math.sqrt(ms),
                        "efficiency": e, "lo": lo, "hi": hi, "n": int(len(errs))}
        out[label] = {"n": n, "errors": n - len(ok), "targets": targets, "percentiles": pct, "efficiency": eff}
    return out


def _f(v, d=2) -> str:
    return "n.s." if v is None else f"{v:.{d}f}"


def format_summary(summary: dict) -> str:
    """The summary as text: per scenario, the targets (k/n, rate, 95 % interval), the percentiles and the
    efficiency over time after lift-off."""
    lines = []
    for label, s in summary.items():
        lines.append(f"=== {label}: {s['n']} runs" + (f", {s['errors']} failed" if s["errors"] else ""))
        w = max(len(t) for t in s["targets"])
        lines.append(f"  {'target'.ljust(w)}  pass      rate   95% interval")
        for name, t in s["targets"].items():
            lines.append(f"  {name.ljust(w)}  {t['k']:>4d}/{t['n']:<4d} {100 * t['rate']:5.1f}%  "
                         f"[{100 * t['lo']:5.1f}, {100 * t['hi']:5.1f}] %")
        w = max(len(m) for m in s["percentiles"])
        lines.append(f"  {'metric'.ljust(w)}      p50      p95      p99")
        for name, p in s["percentiles"].items():
            lines.append(f"  {name.ljust(w)} " + " ".join(f"{_f(p[f'p{q}']):>8s}" for q in PERCENTILES)
                         + f"  {p['unit']}")
        eff = s["efficiency"]
        if any(e["efficiency"] is not None for e in eff.values()):
            lines.append("  altitude estimate vs the Cramer-Rao floor, by time after lift-off:")
            lines.append("    t [s]      " + " ".join(f"{k:>6s}" for k in eff))
            lines.append("    bound [mm] " + " ".join(f"{_f(e['bound_mm']):>6s}" for e in eff.values()))
            lines.append("    error [mm] " + " ".join(f"{_f(e['error_rms_mm']):>6s}" for e in eff.values()))
            lines.append("    efficiency " + " ".join(f"{_f(e['efficiency']):>6s}" for e in eff.values()))
            lines.append("    95% from   " + " ".join(f"{_f(e['lo']):>6s}" for e in eff.values()))
            lines.append("    95% to     " + " ".join(f"{_f(e['hi']):>6s}" for e in eff.values()))
    return "\n".join(lines) + "\n"


def plot_summary(df, summary: dict, out_dir: str | Path) -> list[Path]:
    """The campaign's figures in ``out_dir``: settling-time CDFs per scenario (2 % and 5 %, worst axis), box
    plots of the metrics across the matrix, each target's pass rate with its 95 % interval, and the
    altitude estimator's efficiency over time after lift-off. Returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = df.to_dict("records")
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(scenario_label(r), []).append(r)
    labels = list(summary)
    files = []

    fig, axes = plt.subplots(1, 2, figsize=(13, 4.2), sharey=True)
    for ax, col, band in ((axes[0], "settle_2pct_s", "2 %"), (axes[1], "settle_5pct_s", "5 %")):
        for label in labels:
            v = np.sort([worst_axis(r, col) for r in groups[label]])
            y = np.arange(1, len(v) + 1) / len(v)
            ax.step(np.where(np.isfinite(v), v, np.nan), y, where="post", label=f"{label} (n={len(v)})")
        ax.set_xlabel(f"settling time to the {band} band, worst axis [s]")
        ax.set_title(f"{band} settling: fraction of runs settled by t")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("fraction of runs")
    axes[1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    files.append(out_dir / "campaign_settling_cdf.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    names = [n for n in METRICS if n not in _METRIC_NEEDS or any(n in summary[lb]["percentiles"] for lb in labels)]
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 4.5))
    for ax, name in zip(axes, names):
        f, scale, unit = METRICS[name]
        data = [np.array([f(r) for r in groups[label]], dtype=float) * scale for label in labels]
        data = [d[np.isfinite(d)] if np.isfinite(d).any() else np.array([np.nan]) for d in data]
        ax.boxplot(data, whis=(1, 99), showfliers=True)
        ax.set_xticks(range(1, len(labels) + 1), [f"S{i + 1}" for i in range(len(labels))])
        ax.set_title(f"{name} [{unit}]", fontsize=9)
        ax.grid(True, alpha=0.3)
    fig.suptitle("; ".join(f"S{i + 1} = {label}" for i, label in enumerate(labels)), fontsize=7)
    fig.tight_layout()
    files.append(out_dir / "campaign_boxplots.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    tnames = [t.name for t in TARGETS if any(t.name in summary[label]["targets"] for label in labels)]
    fig, ax = plt.subplots(figsize=(13, 4.8))
    width = 0.8 / max(1, len(labels))
    for i, label in enumerate(labels):
        t = summary[label]["targets"]
        x = np.arange(len(tnames)) + (i - (len(labels) - 1) / 2) * width
        nan = {"rate": np.nan, "lo": np.nan, "hi": np.nan}
        rate = np.array([100 * t.get(n, nan)["rate"] for n in tnames])
        lo = np.array([100 * t.get(n, nan)["lo"] for n in tnames])
        hi = np.array([100 * t.get(n, nan)["hi"] for n in tnames])
        ax.errorbar(x, rate, yerr=[np.maximum(0, rate - lo), np.maximum(0, hi - rate)], fmt="o", capsize=3,
                    label=f"{label} (n={summary[label]['n']})")
    ax.set_xticks(range(len(tnames)), tnames, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("runs passing [%] (95 % Wilson interval)")
    ax.set_ylim(-2, 102)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    files.append(out_dir / "campaign_pass_rates.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    drawn = False
    for label in labels:
        eff = summary[label]["efficiency"]
        ts = [float(k[:-1]) for k, e in eff.items() if e["efficiency"] is not None]
        if not ts:
            continue
        drawn = True
        es = [e for e in eff.values() if e["efficiency"] is not None]
        a1.errorbar(ts, [e["efficiency"] for e in es], yerr=[[e["efficiency"] - e["lo"] for e in es],
                                                             [e["hi"] - e["efficiency"] for e in es]],
                    fmt="o-", capsize=3, label=f"{label} (95 % interval)")
        a2.plot(ts, [e["error_rms_mm"] for e in es], "o-", label=f"{label}: error RMS")
    if drawn:
        first = next(label for label in labels
                     if any(e["bound_mm"] is not None for e in summary[label]["efficiency"].values()))
        eff = summary[first]["efficiency"]
        a2.plot([float(k[:-1]) for k in eff], [e["bound_mm"] for e in eff.values()], "k--",
                label="Cramer-Rao bound (sigma)")
    a1.axhline(0.9, color="grey", lw=0.8, ls=":")
    a1.set_xlabel("time after lift-off [s]")
    a1.set_ylabel("efficiency = bound variance / error mean square [-]")
    a1.set_title("altitude estimator efficiency")
    a2.set_xlabel("time after lift-off [s]")
    a2.set_ylabel("altitude estimate error [mm]")
    a2.set_title("error RMS across seeds vs the bound")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
        if drawn:
            a.legend(fontsize=7)
        else:
            a.text(0.5, 0.5, "no estimate error against the truth in these runs\n(a flight's metrics are on its "
                   "estimate)", ha="center", va="center", transform=a.transAxes, fontsize=8)
    fig.tight_layout()
    files.append(out_dir / "campaign_efficiency.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)
    return files
