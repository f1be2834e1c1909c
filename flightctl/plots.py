"""Figures of a run and of a study, reproducing Figures 2-12 of Darwito & Agustina (2023).

The paper (J. Intell. Syst. Control 2(2):70-81) shows each quantity as an (a) SMC / (b) SMC-Kalman
filter pair. :func:`plot_study` draws the same quantities with one subplot column per
configuration (e.g. ``raw_sign``, ``kf_sign``, ``raw_sat``, ``kf_sat``), so that the columns share
their axes and can be compared directly. The scenario and the metrics are those of docs/model.md §9.

Conventions: world NED, altitude plotted as ``h = -down`` [m]; angles plotted in [deg]; U1 [N],
U2..U4 FRD torques [N m]; times since the mission start [s]. The 2 % band is drawn around the
**final** target (``RunRecord.target_ned_m``), the band the settling metric uses
(:mod:`flightctl.metrics`).

Figures are built with :class:`matplotlib.figure.Figure` and rendered by the Agg canvas, so no
GUI backend or ``pyplot`` state is touched and nothing is left open (each figure is cleared
after saving).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from flightctl.records import RunRecord

__all__ = ["plot_study", "plot_flight", "plot_flight_table", "STUDY_FIGURES", "DPI"]

#: Resolution of the written PNG files [dots per inch].
DPI = 110
#: Relative half-width of the settling band drawn around the target (2 % of the step) [-].
BAND_FRAC = 0.02

#: File names written by :func:`plot_study`, in order (paper figure number in the name).
STUDY_FIGURES = (
    "fig02_position_3d.png",
    "fig03_position_xyz.png",
    "fig04_U1.png",
    "fig05_altitude.png",
    "fig06_U2.png",
    "fig07_roll.png",
    "fig08_U3.png",
    "fig09_U4.png",
    "fig10_pitch.png",
    "fig11_yaw.png",
    "fig12_chattering.png",
)

_U_LABELS = ("U1 [N]", "U2 (roll torque) [N m]", "U3 (pitch torque) [N m]", "U4 (yaw torque) [N m]")
_POS_LABELS = ("north [m]", "east [m]", "altitude h [m]")
_ANG_LABELS = ("roll φ [deg]", "pitch θ [deg]", "yaw ψ [deg]")
_NED_SIGN = np.array([1.0, 1.0, -1.0])  # NED -> (north, east, h = -down)


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------
def _new_figure(width_in: float, height_in: float) -> Figure:
    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


#: plot_study's ``on_figure`` while it runs: told of each file once it is complete (progress)
_on_saved: Callable[[Path], None] | None = None


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, format="png")
    fig.clear()
    if _on_saved is not None:
        _on_saved(path)
    return path


def _colour(i: int) -> str:
    return f"C{i % 10}"


def _neh(x_ned: np.ndarray) -> np.ndarray:
    """(N, 3) or (3,) NED -> north, east, h = -down."""
    return np.asarray(x_ned, dtype=float) * _NED_SIGN


def _band_halfwidth(rec: RunRecord, axis: int) -> float:
    step = abs(float(_neh(rec.target_ned_m)[axis] - _neh(rec.start_ned_m)[axis]))
    return BAND_FRAC * (step if step > 0.0 else 1.0)


def _draw_target(ax, rec: RunRecord, axis: int, label: bool) -> None:
    tgt = float(_neh(rec.target_ned_m)[axis])
    hw = _band_halfwidth(rec, axis)
    ax.axhspan(tgt - hw, tgt + hw, color="0.6", alpha=0.25, lw=0, label="target ±2 %" if label else None)
    ax.axhline(tgt, color="0.35", lw=0.8, ls="--", label="final target" if label else None)


def _unwrap_deg(a_rad: np.ndarray, like_rad: np.ndarray | None = None) -> np.ndarray:
    """Unwrapped angle [deg] (finite samples only); shifted by whole turns to start near ``like_rad``."""
    a = np.array(a_rad, dtype=float)
    fin = np.isfinite(a)
    if fin.any():
        a[fin] = np.unwrap(a[fin])
        if like_rad is not None:
            b = np.asarray(like_rad, dtype=float)
            bf = np.isfinite(b)
            if bf.any():
                b0 = np.unwrap(b[bf])[0]
                a -= 2.0 * np.pi * np.round((a[fin][0] - b0) / (2.0 * np.pi))
    return np.degrees(a)


def _columns(fig: Figure, n_rows: int, n_cols: int, sharey: str | bool = "row"):
    axes = fig.subplots(n_rows, n_cols, sharex=True, sharey=sharey, squeeze=False)
    return axes


def _study_timeseries(
    results: Mapping[str, RunRecord],
    path: Path,
    title: str,
    ylabels: Sequence[str],
    draw: Callable[[object, RunRecord, int, bool, str], None],
) -> Path:
    """A (rows = ylabels) x (columns = configurations) grid of time series."""
    names = list(results)
    n_rows, n_cols = len(ylabels), len(names)
    fig = _new_figure(3.4 * n_cols + 0.6, 2.3 * n_rows + 0.7)
    axes = _columns(fig, n_rows, n_cols)
    for j, name in enumerate(names):
        rec = results[name]
        for i in range(n_rows):
            ax = axes[i, j]
            draw(ax, rec, i, j == 0, _colour(j))
            ax.grid(True, lw=0.4, alpha=0.5)
            if j == 0:
                ax.set_ylabel(ylabels[i])
            if i == 0:
                ax.set_title(f"({chr(ord('a') + j)}) {name}")
            if i == n_rows - 1:
                ax.set_xlabel("time [s]")
    axes[0, 0].legend(loc="best", fontsize="x-small")
    fig.suptitle(title)
    return _save(fig, path)


# ----------------------------------------------------------------------------------------------
# per-quantity drawers: (ax, rec, row, with_labels, colour)
# ----------------------------------------------------------------------------------------------
def _draw_position(ax, rec: RunRecord, i: int, lab: bool, c: str) -> None:
    _draw_target(ax, rec, i, lab)
    ax.plot(rec.t_s, _neh(rec.ref_pos_ned_m)[:, i], color="k", lw=0.9, ls=":", label="reference" if lab else None)
    ax.plot(rec.t_s, _neh(rec.pos_ned_m)[:, i], color=c, lw=1.1, label="true" if lab else None)


def _draw_altitude(ax, rec: RunRecord, i: int, lab: bool, c: str) -> None:
    _draw_target(ax, rec, 2, lab)
    ax.plot(rec.t_s, _neh(rec.ref_pos_ned_m)[:, 2], color="k", lw=0.9, ls=":", label="reference h_d" if lab else None)
    ax.plot(
        rec.t_s, _neh(rec.est_pos_ned_m)[:, 2], color="0.45", lw=0.6, alpha=0.8,
        label="used by controller" if lab else None,
    )
    ax.plot(rec.t_s, _neh(rec.pos_ned_m)[:, 2], color=c, lw=1.1, label="true h" if lab else None)


def _draw_u(k: int) -> Callable[[object, RunRecord, int, bool, str], None]:
    def draw(ax, rec: RunRecord, i: int, lab: bool, c: str) -> None:
        ax.plot(rec.t_s, np.asarray(rec.u_cmd)[:, k], color="0.55", lw=0.5, alpha=0.8,
                label="commanded" if lab else None)
        ax.plot(rec.t_s, np.asarray(rec.u_applied)[:, k], color=c, lw=0.8, label="applied" if lab else None)

    return draw


def _draw_angle(k: int) -> Callable[[object, RunRecord, int, bool, str], None]:
    def draw(ax, rec: RunRecord, i: int, lab: bool, c: str) -> None:
        true = np.asarray(rec.euler_rad)[:, k]
        ax.plot(rec.t_s, _unwrap_deg(np.asarray(rec.ref_euler_rad)[:, k], true), color="k", lw=0.9, ls=":",
                label="desired" if lab else None)
        ax.plot(rec.t_s, _unwrap_deg(np.asarray(rec.est_euler_rad)[:, k], true), color="0.45", lw=0.6, alpha=0.8,
                label="used by controller" if lab else None)
        ax.plot(rec.t_s, _unwrap_deg(np.asarray(rec.euler_rad)[:, k]), color=c, lw=1.0,
                label="true" if lab else None)

    return draw


# ----------------------------------------------------------------------------------------------
# study figures
# ----------------------------------------------------------------------------------------------
def _fig_3d(results: Mapping[str, RunRecord], path: Path) -> Path:
    names = list(results)
    n = len(names)
    fig = _new_figure(3.6 * n + 0.4, 3.9)
    lims_lo = np.full(3, np.inf)
    lims_hi = np.full(3, -np.inf)
    axes = []
    for j, name in enumerate(names):
        rec = results[name]
        ax = fig.add_subplot(1, n, j + 1, projection="3d")
        axes.append(ax)
        p = _neh(rec.pos_ned_m)
        r = _neh(rec.ref_pos_ned_m)
        s, g = _neh(rec.start_ned_m), _neh(rec.target_ned_m)
        # map view: x = east, y = north, z = altitude
        ax.plot(r[:, 1], r[:, 0], r[:, 2], color="k", lw=0.8, ls=":", label="reference")
        ax.plot(p[:, 1], p[:, 0], p[:, 2], color=_colour(j), lw=1.0, label="true")
        ax.scatter([s[1]], [s[0]], [s[2]], color="g", marker="o", s=18, label="start")
        ax.scatter([g[1]], [g[0]], [g[2]], color="r", marker="x", s=30, label="target")
        ax.set_xlabel("east [m]")
        ax.set_ylabel("north [m]")
        ax.set_zlabel("h [m]")
        ax.set_box_aspect((1.0, 1.0, 0.8), zoom=0.82)  # room for the z label
        ax.set_title(f"({chr(ord('a') + j)}) {name}")
        for data in (p, r):
            fin = data[np.all(np.isfinite(data), axis=1)]
            if fin.size:
                lims_lo = np.minimum(lims_lo, fin.min(axis=0))
                lims_hi = np.maximum(lims_hi, fin.max(axis=0))
    if np.all(np.isfinite(lims_lo)) and np.all(np.isfinite(lims_hi)):
        pad = 0.05 * np.maximum(lims_hi - lims_lo, 0.1)
        for ax in axes:  # same limits in every panel for a fair comparison
            ax.set_xlim(lims_lo[1] - pad[1], lims_hi[1] + pad[1])
            ax.set_ylim(lims_lo[0] - pad[0], lims_hi[0] + pad[0])
            ax.set_zlim(lims_lo[2] - pad[2], lims_hi[2] + pad[2])
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=4, fontsize="small")
    fig.suptitle("Fig. 2 - 3-D trajectory (true position, NED shown as east/north/h)")
    return _save(fig, path)


def _fig_chattering(results: Mapping[str, RunRecord], path: Path, zoom_s: tuple[float, float]) -> Path:
    names = list(results)
    # raw-measurement configurations first, so the filtered ones are drawn on top of them
    order = sorted(range(len(names)), key=lambda j: (0 if "raw" in names[j].lower() else 1, j))
    fig = _new_figure(7.5, 3.8)
    ax = fig.add_subplot(1, 1, 1)
    for j in order:
        rec = results[names[j]]
        t = np.asarray(rec.t_s, dtype=float)
        m = (t >= zoom_s[0] - 1e-9) & (t <= zoom_s[1] + 1e-9)
        raw = "raw" in names[j].lower()
        ax.plot(t[m], np.asarray(rec.u_applied)[m, 0], color=_colour(j), lw=1.2 if raw else 1.6,
                alpha=0.8 if raw else 1.0, marker="." if raw else None, ms=3, label=names[j])
    ax.set_xlim(*zoom_s)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("U1 applied [N]")
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.legend(loc="best", fontsize="small")
    fig.suptitle(f"Fig. 12 - chattering of U1, steady-state zoom [{zoom_s[0]:g}, {zoom_s[1]:g}] s")
    return _save(fig, path)


def plot_study(
    results: Mapping[str, RunRecord],
    out_dir: Path,
    window_s: tuple[float, float] = (0.0, 10.0),
    chatter_zoom_s: tuple[float, float] | None = None,
    on_figure: Callable[[Path], None] | None = None,
) -> list[Path]:
    """Write the paper's Figures 2-12 as side-by-side comparisons of configurations.

    One subplot column per configuration where the paper shows (a)/(b) panels; the columns of a
    row share their axes. Files (see :data:`STUDY_FIGURES`):

    * ``fig02_position_3d.png`` - 3-D trajectory (east, north, h [m]) with reference, start, target;
    * ``fig03_position_xyz.png`` - north, east, h [m] vs time [s], with the tracked reference, the
      final target and its 2 % band;
    * ``fig04_U1.png``, ``fig06_U2.png``, ``fig08_U3.png``, ``fig09_U4.png`` - applied (and
      commanded) U1 [N], U2..U4 [N m] vs time;
    * ``fig05_altitude.png`` - true h, h used by the controller and h_d [m] vs time;
    * ``fig07_roll.png``, ``fig10_pitch.png``, ``fig11_yaw.png`` - true, desired and controller-used
      angle [deg] vs time;
    * ``fig12_chattering.png`` - applied U1 [N] of every configuration overlaid over a 1 s
      steady-state zoom (raw-measurement configurations, recognised by ``"raw"`` in the name,
      drawn first with markers).

    Parameters
    ----------
    results : dict[str, RunRecord]
        ``{configuration name: record}``; column order follows the dict order. Must not be empty.
    out_dir : pathlib.Path
        Directory to write into (created if missing); existing files of the same name are replaced.
    window_s : (float, float), optional
        Metrics window ``(t0, t1)`` [s], default ``(0, 10)``; used to place the chattering zoom.
    chatter_zoom_s : (float, float), optional
        Time span of Fig. 12 [s]. Default ``(t1 - 2, t1 - 1)``, i.e. [8, 9] s, inside the steady
        window [t1 - 4, t1].
    on_figure : callable(Path), optional
        Called with each file as soon as it is complete (progress).

    Returns
    -------
    list of pathlib.Path
        The PNG files written (``DPI`` dots per inch), in the order of :data:`STUDY_FIGURES`.

    Raises
    ------
    ValueError
        If ``results`` is empty.
    """
    if not results:
        raise ValueError("plot_study: no configuration to plot")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t1 = float(window_s[1])
    zoom = chatter_zoom_s if chatter_zoom_s is not None else (t1 - 2.0, t1 - 1.0)
    f = dict(zip((n.split("_", 1)[0] for n in STUDY_FIGURES), STUDY_FIGURES))
    global _on_saved
    _on_saved = on_figure
    try:
        return _study_figures(results, out, f, zoom)
    finally:
        _on_saved = None


def _study_figures(results, out: Path, f: dict, zoom) -> list[Path]:
    written = [
        _fig_3d(results, out / f["fig02"]),
        _study_timeseries(results, out / f["fig03"], "Fig. 3 - position north, east, altitude (true) vs reference",
                          _POS_LABELS, _draw_position),
        _study_timeseries(results, out / f["fig04"], "Fig. 4 - altitude control input U1", _U_LABELS[:1], _draw_u(0)),
        _study_timeseries(results, out / f["fig05"], "Fig. 5 - altitude h = -down", _POS_LABELS[2:], _draw_altitude),
        _study_timeseries(results, out / f["fig06"], "Fig. 6 - roll control input U2", _U_LABELS[1:2], _draw_u(1)),
        _study_timeseries(results, out / f["fig07"], "Fig. 7 - roll angle", _ANG_LABELS[:1], _draw_angle(0)),
        _study_timeseries(results, out / f["fig08"], "Fig. 8 - pitch control input U3", _U_LABELS[2:3], _draw_u(2)),
        _study_timeseries(results, out / f["fig09"], "Fig. 9 - yaw control input U4", _U_LABELS[3:], _draw_u(3)),
        _study_timeseries(results, out / f["fig10"], "Fig. 10 - pitch angle", _ANG_LABELS[1:2], _draw_angle(1)),
        _study_timeseries(results, out / f["fig11"], "Fig. 11 - yaw angle", _ANG_LABELS[2:], _draw_angle(2)),
        _fig_chattering(results, out / f["fig12"], (float(zoom[0]), float(zoom[1]))),
    ]
    return written


# ----------------------------------------------------------------------------------------------
# single-run figures
# ----------------------------------------------------------------------------------------------
#: colours of the mission phases and of the failsafe states in the flight figures' background bands
_PHASE_COLOURS = {"goto": "#4c72b0", "land": "#55a868"}
_FAILSAFE_COLOUR = "#c44e52"


def _runs(labels: Sequence[str]) -> list[tuple[int, int, str]]:
    """Contiguous runs of equal labels: (first index, last index, label), empty labels included."""
    out: list = []
    start = 0
    for i in range(1, len(labels) + 1):
        if i == len(labels) or labels[i] != labels[start]:
            out.append((start, i - 1, labels[start]))
            start = i
    return out


def _draw_bands(ax, t: np.ndarray, table: Mapping | None, lab: bool) -> None:
    """Background bands of the mission phase (goto, land) and of any failsafe state (LAND, HANDBACK...)."""
    if table is None or len(t) < 2:
        return
    dt = float(np.median(np.diff(t)))
    seen: set = set()
    for key, colour_of, alpha in (("phase", _PHASE_COLOURS.get, 0.08), ("failsafe", lambda _: _FAILSAFE_COLOUR, 0.22)):
        for i0, i1, name in _runs(list(table.get(key, ()))):
            if not name:
                continue
            colour = colour_of(name) or "0.5"
            label = (f"failsafe {name}" if key == "failsafe" else f"phase {name}") if lab else None
            ax.axvspan(t[i0], t[i1] + dt, color=colour, alpha=alpha, lw=0,
                       label=label if label not in seen else None)
            seen.add(label)


def _single_grid(rec: RunRecord, path: Path, title: str, ylabels: Sequence[str], drawers,
                 table: Mapping | None = None) -> Path:
    n = len(ylabels)
    fig = _new_figure(8.0, 2.0 * n + 0.7)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    t = np.asarray(rec.t_s, dtype=float)
    for i, ax in enumerate(axes):
        drawers[i](ax, rec, i, True, "C0")
        _draw_bands(ax, t, table, i == 0)
        ax.set_ylabel(ylabels[i])
        ax.grid(True, lw=0.4, alpha=0.5)
        ax.legend(loc="best", fontsize="x-small")
    axes[-1].set_xlabel("mission time [s]")
    fig.suptitle(title)
    return _save(fig, path)


def _has_truth(rec: RunRecord) -> bool:
    """False for a flight (its record's 'truth' columns are the estimate: a flight has no truth)."""
    return not (isinstance(rec.meta, dict) and rec.meta.get("truth") == "estimate")


def _draw_position_est(ax, rec: RunRecord, i: int, lab: bool, c: str) -> None:
    if _has_truth(rec):
        ax.plot(rec.t_s, _neh(rec.est_pos_ned_m)[:, i], color="0.45", lw=0.6, alpha=0.8,
                label="used by controller" if lab else None)
        _draw_position(ax, rec, i, lab, c)
        return
    _draw_target(ax, rec, i, lab)
    ax.plot(rec.t_s, _neh(rec.ref_pos_ned_m)[:, i], color="k", lw=0.9, ls=":", label="reference" if lab else None)
    ax.plot(rec.t_s, _neh(rec.est_pos_ned_m)[:, i], color=c, lw=1.1, label="estimate" if lab else None)


def _draw_u_flight(k: int):
    def draw(ax, rec: RunRecord, i: int, lab: bool, c: str) -> None:
        if _has_truth(rec):
            _draw_u(k)(ax, rec, i, lab, c)
            return
        # a flight knows the U it commanded (the SMC's output), not what the autopilot's mixer applied
        ax.plot(rec.t_s, np.asarray(rec.u_cmd)[:, k], color=c, lw=0.8, label="commanded (SMC output)" if lab else None)

    return draw


def _draw_angle_flight(k: int):
    def draw(ax, rec: RunRecord, i: int, lab: bool, c: str) -> None:
        if _has_truth(rec):
            _draw_angle(k)(ax, rec, i, lab, c)
            return
        est = np.asarray(rec.est_euler_rad)[:, k]
        ax.plot(rec.t_s, _unwrap_deg(np.asarray(rec.ref_euler_rad)[:, k], est), color="k", lw=0.9, ls=":",
                label="desired (SMC)" if lab else None)
        ax.plot(rec.t_s, _unwrap_deg(est), color=c, lw=1.0, label="estimate" if lab else None)

    return draw


_RATE_LABELS = ("roll rate p [deg/s]", "pitch rate q [deg/s]", "yaw rate r [deg/s]")


def _draw_rates(table: Mapping):
    def make(k: int):
        key = ("p", "q", "r")[k]

        def draw(ax, rec: RunRecord, i: int, lab: bool, c: str) -> None:
            sp = np.asarray(table[f"sp_rate_{key}_rad_s"], dtype=float)
            if np.isfinite(sp).any():
                ax.plot(rec.t_s, np.degrees(sp), color="k", lw=0.8, ls="--", label="setpoint sent" if lab else None)
            elif lab:
                ax.plot([], [], " ", label="no rate setpoints (attitude or actuator output)")
            ax.plot(rec.t_s, np.degrees(np.asarray(table[f"est_{key}_rad_s"], dtype=float)), color=c, lw=0.9,
                    label="estimated body rate" if lab else None)

        return draw

    return [make(0), make(1), make(2)]


def _draw_thrust(table: Mapping):
    def draw(ax, rec: RunRecord, i: int, lab: bool, c: str) -> None:
        thr = np.asarray(table["thrust_norm"], dtype=float)
        ax.plot(rec.t_s, thr, color=c, lw=0.8, label="normalised thrust sent" if lab else None)
        ax.set_ylim(-0.02, 1.02)

    return draw


def plot_flight(rec: RunRecord, out_dir: Path, prefix: str = "flight", table: Mapping | None = None) -> list[Path]:
    """Write the figures of a single run (for ``flightctl plot``).

    For a flight (``rec.meta['truth'] == 'estimate'``, as :func:`flightctl.io.flightlog.read_flight_table`
    returns) the lines are what the companion knew: its estimate, the reference and desired angles, and the U it
    commanded (there is no truth, and the autopilot's applied U is not reported). A simulated run with a truth
    draws the truth, the estimate and the commanded and applied U. Files:

    * ``<prefix>_position.png`` - north, east, h [m] vs mission time [s] with the reference, the final target
      and its 2 % band;
    * ``<prefix>_controls.png`` - U1 [N], U2..U4 [N m] (rotors at a limit marked, when known);
    * ``<prefix>_attitude.png`` - roll, pitch, yaw [deg]: estimate (or truth) and desired;
    * with ``table``: ``<prefix>_rates.png`` - the body-rate setpoints sent against the estimated body rates
      p, q, r [deg/s], and ``<prefix>_thrust.png`` - the normalised thrust sent [0..1].

    With ``table`` every figure has background bands of the mission phase (goto, land) and of any failsafe
    state.

    Parameters
    ----------
    rec : RunRecord
        The run.
    out_dir : pathlib.Path
        Directory to write into (created if missing).
    prefix : str, optional
        File-name prefix, default ``"flight"``.
    table : mapping, optional
        The flight table's columns (:func:`flightctl.io.flightlog.read_flight_columns`), row for row with ``rec``.

    Returns
    -------
    list of pathlib.Path
        The PNG files written, in the order above.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = rec.meta.get("name", rec.meta.get("config", "")) if isinstance(rec.meta, dict) else ""
    tag = f" ({name})" if name else ""
    truth = _has_truth(rec)

    def draw_u1(ax, r: RunRecord, i: int, lab: bool, c: str) -> None:
        _draw_u_flight(0)(ax, r, i, lab, c)
        sat = np.any(np.asarray(r.rotor_sat, dtype=bool), axis=1)
        if sat.any():
            t = np.asarray(r.t_s, dtype=float)
            ax.plot(t[sat], np.asarray(r.u_applied)[sat, 0], ls="none", marker="|", ms=4, color="r",
                    label="rotor at a limit")

    pos_title = "Position: truth and estimate vs reference" if truth else "Position: estimate vs reference"
    u_title = "Control inputs U1-U4" + ("" if truth else " commanded by the SMC")
    att_title = "Attitude" + (": truth and estimate" if truth else ": estimate vs desired")
    written = [
        _single_grid(rec, out / f"{prefix}_position.png", pos_title + tag, _POS_LABELS, [_draw_position_est] * 3,
                     table),
        _single_grid(rec, out / f"{prefix}_controls.png", u_title + tag, _U_LABELS,
                     [draw_u1, _draw_u_flight(1), _draw_u_flight(2), _draw_u_flight(3)], table),
        _single_grid(rec, out / f"{prefix}_attitude.png", att_title + tag, _ANG_LABELS,
                     [_draw_angle_flight(0), _draw_angle_flight(1), _draw_angle_flight(2)], table),
    ]
    if table is not None:
        written.append(_single_grid(rec, out / f"{prefix}_rates.png", f"Body rates: setpoints vs estimate{tag}",
                                    _RATE_LABELS, _draw_rates(table), table))
        written.append(_single_grid(rec, out / f"{prefix}_thrust.png", f"Normalised collective thrust{tag}",
                                    ("thrust [0..1]",), [_draw_thrust(table)], table))
    return written


def plot_flight_table(path: Path, out_dir: Path, prefix: str | None = None) -> list[Path]:
    """:func:`plot_flight` of a flight table (CSV written by flightctl), with its phases, failsafe states,
    rate setpoints, estimated rates and thrust; ``prefix`` defaults to the file's stem. Raises ValueError for
    a file that is not a flight table, OSError when it cannot be read."""
    from flightctl.io.flightlog import read_flight_columns, read_flight_table

    path = Path(path)
    return plot_flight(read_flight_table(path), out_dir, prefix=path.stem if prefix is None else prefix,
                       table=read_flight_columns(path))


def plot_compare(series: dict, out_dir: Path, prefix: str = "replay", faults=()) -> Path:
    """Our estimate against the autopilot's, from :func:`flightctl.replay.compare.compare`'s ``series``.

    ``<prefix>_compare.png``: roll, pitch, yaw [deg] and altitude [m] vs log time [s], both estimates,
    with each fault's time marked.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(series["t_us"]) * 1e-6
    fig = Figure(figsize=(10, 9))
    FigureCanvasAgg(fig)
    axes = fig.subplots(4, 1, sharex=True)
    names = ("roll", "pitch", "yaw")
    for k, ax in enumerate(axes[:3]):
        ax.plot(t, np.degrees(series["ref_euler_rad"][:, k]), lw=0.9, label="autopilot")
        ax.plot(t, np.degrees(series["est_euler_rad"][:, k]), lw=0.9, ls="--", label="flightctl")
        ax.set_ylabel(f"{names[k]} [deg]")
    ax = axes[3]
    if series.get("est_alt_m") is not None and len(series["alt_t_us"]):
        ta = np.asarray(series["alt_t_us"]) * 1e-6
        ax.plot(ta, series["ref_alt_m"], lw=0.9, label="autopilot")
        ax.plot(ta, series["est_alt_m"], lw=0.9, ls="--", label="flightctl (datum aligned)")
    ax.set_ylabel("altitude [m]")
    ax.set_xlabel("log time [s]")
    for f in faults:
        for a in axes:
            a.axvline(f["t_us"] * 1e-6, color="r", lw=0.8)
    for a in (axes[0], axes[3]):
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="upper right", fontsize=8)
    axes[0].set_title("estimate vs the autopilot's" + (f" (fault: {faults[0]['kind']})" if faults else ""))
    fig.tight_layout()
    path = out / f"{prefix}_compare.png"
    fig.savefig(path, dpi=90)
    return path
