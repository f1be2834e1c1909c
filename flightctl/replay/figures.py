"""Figures of a dry-run replay (a log of a flight that was not flightctl's mission): what was estimated,
against the autopilot's own estimate, on one time axis, the log's own clock in seconds.

A dry run's vehicle flew its own flight, so nothing of the mission is drawn (no reference, no "final
target"), and the figures of a flightctl flight (:func:`flightctl.plots.plot_flight`) are not used. Angles
are unwrapped across +-180 deg (a vehicle on its back reads roll +-180 deg: drawn wrapped, it jumps the
whole axis), each series against its own previous sample, and drawn in degrees.

Files: ``<prefix>_attitude.png`` (roll, pitch, yaw [deg]), ``<prefix>_altitude.png`` (h [m, up]), and
with a comparison ``<prefix>_compare.png`` (the same four, both estimates, each fault's time marked).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

TIME_LABEL = "log time [s] (the autopilot's clock)"
_ANGLES = ("roll [deg]", "pitch [deg]", "yaw [deg]")


def unwrap_deg(a_rad) -> np.ndarray:
    """Angles [rad] (n,) to degrees, unwrapped across +-180 deg (consecutive samples never differ by more
    than 180 deg)."""
    a = np.asarray(a_rad, dtype=float)
    if a.size == 0:
        return a
    ok = np.isfinite(a)
    out = np.full(a.shape, np.nan)
    out[ok] = np.degrees(np.unwrap(a[ok]))
    return out


def _figure(n: int, title: str):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 2.2 * n + 0.6), dpi=110)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    fig.suptitle(title)
    return fig, axes


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path)
    return path


def plot_dry_run(ticks: dict, reference: dict, out_dir, prefix: str = "replay", faults=()) -> list:
    """The attitude and altitude figures of a dry-run replay (see module docstring).

    Parameters
    ----------
    ticks : dict
        ``t_us`` [us, log clock], ``euler_rad`` (n, 3) ZYX [rad], ``alt_m`` [m, up]: our estimate per tick.
    reference : dict
        The autopilot's: ``att_t_us``, ``att_euler_rad``, ``alt_t_us``, ``alt_m`` (may be empty).
    out_dir : directory (created). prefix : file-name prefix. faults : dicts with ``t_us`` and ``kind``.

    Returns
    -------
    list of Path
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(ticks["t_us"], dtype=float) * 1e-6
    eul = np.asarray(ticks["euler_rad"], dtype=float).reshape(-1, 3)
    rt = np.asarray(reference.get("att_t_us", []), dtype=float) * 1e-6
    re = np.asarray(reference.get("att_euler_rad", np.zeros((0, 3))), dtype=float).reshape(-1, 3)
    paths = []
    fig, axes = _figure(3, "Attitude: our estimate and the autopilot's (dry run: nothing was sent)")
    for k, ax in enumerate(axes):
        if rt.size:
            ax.plot(rt, unwrap_deg(re[:, k]), lw=0.9, color="k", label="autopilot's estimate")
        ax.plot(t, unwrap_deg(eul[:, k]), lw=0.8, color="C0", label="our estimate")
        ax.set_ylabel(_ANGLES[k])
        _mark(ax, faults)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel(TIME_LABEL)
    paths.append(_save(fig, out / f"{prefix}_attitude.png"))
    fig, axes = _figure(1, "Altitude: our estimate and the autopilot's (dry run: nothing was sent)")
    at = np.asarray(reference.get("alt_t_us", []), dtype=float) * 1e-6
    if at.size:
        axes[0].plot(at, np.asarray(reference["alt_m"], dtype=float), lw=0.9, color="k", label="autopilot's estimate")
    axes[0].plot(t, np.asarray(ticks["alt_m"], dtype=float), lw=0.8, color="C0", label="our estimate")
    axes[0].set_ylabel("h [m, up]")
    axes[0].set_xlabel(TIME_LABEL)
    axes[0].legend(loc="upper right", fontsize=8)
    _mark(axes[0], faults)
    paths.append(_save(fig, out / f"{prefix}_altitude.png"))
    return paths


def plot_compare(series: dict, out_dir, prefix: str = "replay", faults=()) -> Path:
    """``<prefix>_compare.png``: roll, pitch, yaw [deg] (unwrapped) and altitude [m] against log time [s],
    both estimates, each fault's time marked (:func:`flightctl.replay.compare.compare`'s ``series``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = _figure(4, "Our estimate against the autopilot's")
    t = np.asarray(series["t_us"], dtype=float) * 1e-6
    for k in range(3):
        axes[k].plot(t, unwrap_deg(series["ref_euler_rad"][:, k]), lw=0.9, color="k", label="autopilot's estimate")
        axes[k].plot(t, unwrap_deg(series["est_euler_rad"][:, k]), lw=0.8, color="C0", label="our estimate")
        axes[k].set_ylabel(_ANGLES[k])
    ta = np.asarray(series.get("alt_t_us", []), dtype=float) * 1e-6
    if ta.size and series.get("est_alt_m") is not None:
        axes[3].plot(ta, series["ref_alt_m"], lw=0.9, color="k", label="autopilot's estimate")
        axes[3].plot(ta, series["est_alt_m"], lw=0.8, color="C0", label="our estimate")
    axes[3].set_ylabel("h [m, up]")
    for ax in axes:
        _mark(ax, faults)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel(TIME_LABEL)
    return _save(fig, out / f"{prefix}_compare.png")


def _mark(ax, faults) -> None:
    for f in faults:
        ax.axvline(f["t_us"] * 1e-6, color="r", lw=0.8, ls="--")
