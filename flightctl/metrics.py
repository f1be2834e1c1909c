"""Performance metrics of one run: settling, overshoot, steady error, chattering, saturation.

Implements the metric definitions of docs docs/model.md §9 (reference scenario and metrics) so that the
numbers can be compared with the reference table of docs/model.md §12. The reproduced paper is
Darwito & Agustina (2023), J. Intell. Syst. Control 2(2):70-81, whose Figures 2-12 these numbers
summarise.

Conventions
-----------
* Input is a :class:`flightctl.records.RunRecord` (one row per control tick).
* World frame NED; the altitude is ``h = -down`` [m]; angles in the record are [rad], reported
  angles are [deg] where the key says ``_deg``.
* Metrics use the **true** states (``pos_ned_m``, ``euler_rad``) against the **final** target
  ``target_ned_m`` of the step (not the smooth reference being tracked), over a metrics window
  ``[t0, t1]`` (default ``[0, 10]`` s). The steady-state window is ``[max(t0, t1 - 4), t1]``
  (default ``[6, 10]`` s). A tick belongs to a window when ``t0 <= t_s <= t1`` (1e-9 s slack).
* Settling times are measured from the step instant, which is the start of the metrics window
  ``t0`` (the mission steps at t = 0).
* "Not settled" (docs/model.md §9 'n.s.') is ``None`` in every returned dict, which is JSON ``null``.
  Any non-finite number (e.g. after a NaN crash) is also reported as ``None``.

All functions are pure (numpy only, no I/O).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from flightctl.records import RunRecord

__all__ = [
    "settling_time_s",
    "overshoot_pct",
    "tv_rate",
    "hf_fraction",
    "wrap_pi",
    "compute_metrics",
    "TableRow",
    "TABLE_ROWS",
    "NOT_SETTLED",
    "table_values",
    "format_table",
    "parse_table",
]

#: Window slack when selecting ticks by time [s] (absorbs float round-off of tick times).
_T_EPS_S = 1e-9

#: Position axes reported by :func:`compute_metrics`, in this order.
POSITION_AXES = ("north", "east", "alt")
#: Angle axes reported by :func:`compute_metrics`, in this order.
ANGLE_AXES = ("roll", "pitch", "yaw")
#: Control inputs reported by :func:`compute_metrics` (columns of ``u_applied``), in this order.
U_NAMES = ("U1", "U2", "U3", "U4")

#: Absolute settling band of the angles around their reference [rad] (docs/model.md §9).
ANGLE_BAND_RAD = 0.02
#: Length of the steady-state window at the end of the metrics window [s] (docs/model.md §9).
STEADY_LEN_S = 4.0
#: HF-fraction cutoff frequency [Hz] (docs/model.md §9).
HF_CUTOFF_HZ = 10.0


# ----------------------------------------------------------------------------------------------
# Elementary metrics
# ----------------------------------------------------------------------------------------------
def settling_time_s(
    t_s: np.ndarray,
    y: np.ndarray,
    y_ref: float | np.ndarray,
    band: float,
    t_step_s: float | None = None,
) -> float | None:
    """Settling time: the last time ``|y - y_ref|`` leaves the band (docs/model.md §9).

    The tick at which the signal is back in the band for good is the first sample after the last
    out-of-band sample; the settling time is its time minus the step instant.

    Parameters
    ----------
    t_s : (N,) array_like
        Sample times, increasing [s]. Pass only the samples of the metrics window.
    y : (N,) array_like
        Signal [any unit, e.g. m or rad].
    y_ref : float or (N,) array_like
        Value (or per-sample reference) to settle to, same unit as ``y``.
    band : float
        Absolute half-width of the band, same unit as ``y``; in band means ``|y - y_ref| <= band``.
        A NaN sample counts as out of band.
    t_step_s : float, optional
        Time of the step the settling time is measured from [s]. Default ``t_s[0]``.

    Returns
    -------
    float or None
        Settling time [s] after ``t_step_s``; ``0.0`` if the signal never leaves the band;
        ``None`` if the last sample is out of band (not settled within the window).

    Raises
    ------
    ValueError
        If the arrays are empty, of different lengths, or ``band`` is negative.
    """
    t = np.asarray(t_s, dtype=float).ravel()
    err = np.abs(np.asarray(y, dtype=float).ravel() - np.asarray(y_ref, dtype=float).ravel())
    if t.size == 0 or err.size != t.size:
        raise ValueError(f"settling_time_s: need equal non-empty t_s and y, got {t.size}, {err.size}")
    if not band >= 0.0:
        raise ValueError(f"settling_time_s: band must be >= 0, got {band}")
    out = ~(err <= band)  # NaN -> out of band
    if not out.any():
        return 0.0
    if out[-1]:
        return None
    last_out = int(np.flatnonzero(out)[-1])
    t0 = t[0] if t_step_s is None else float(t_step_s)
    return float(t[last_out + 1] - t0)


def overshoot_pct(y: np.ndarray, y_start: float, y_target: float) -> float:
    """Overshoot of a step response, in percent of the step (docs/model.md §9).

    ``max_k s (y_k - y_target) / |y_target - y_start| * 100`` with ``s = sign(y_target - y_start)``,
    i.e. the largest progress beyond the target in the step's direction, so that steps of either
    sign are handled; clipped at 0 (never reaching the target gives 0).

    Parameters
    ----------
    y : (N,) array_like
        Response over the metrics window [unit of the step, e.g. m]. NaN samples are ignored.
    y_start : float
        Value before the step [same unit].
    y_target : float
        Final target of the step [same unit].

    Returns
    -------
    float
        Overshoot [%], >= 0. ``0.0`` for a zero step; NaN if every sample is NaN.
    """
    step = float(y_target) - float(y_start)
    if step == 0.0:
        return 0.0
    yy = np.asarray(y, dtype=float).ravel()
    beyond = math.copysign(1.0, step) * (yy - float(y_target))
    if beyond.size == 0 or np.all(np.isnan(beyond)):
        return float("nan")
    return float(max(0.0, float(np.nanmax(beyond))) / abs(step) * 100.0)


def tv_rate(t_s: np.ndarray, u: np.ndarray, duration_s: float | None = None) -> float:
    """Chattering as a total-variation rate ``sum |Δu| / T`` (docs/model.md §9).

    Parameters
    ----------
    t_s : (N,) array_like
        Sample times over the window [s].
    u : (N,) array_like
        Signal, e.g. U1 [N] or U2..U4 [N m].
    duration_s : float, optional
        Window length T [s]. Default ``t_s[-1] - t_s[0]``; :func:`compute_metrics` passes
        ``t1 - t0`` (10 s for the reference window).

    Returns
    -------
    float
        TV rate [unit of u per s]; 0.0 for fewer than 2 samples; NaN if T <= 0.
    """
    t = np.asarray(t_s, dtype=float).ravel()
    uu = np.asarray(u, dtype=float).ravel()
    if t.size != uu.size:
        raise ValueError(f"tv_rate: t_s and u differ in length ({t.size}, {uu.size})")
    if uu.size < 2:
        return 0.0
    T = float(t[-1] - t[0]) if duration_s is None else float(duration_s)
    if T <= 0.0:
        return float("nan")
    return float(np.sum(np.abs(np.diff(uu))) / T)


def hf_fraction(t_s: np.ndarray, u: np.ndarray, cutoff_hz: float = HF_CUTOFF_HZ) -> float:
    """Fraction of the spectral energy of ``u - mean(u)`` above a cutoff (docs/model.md §9).

    The signal minus its mean is multiplied by a Hann window (``numpy.hanning``), its one-sided
    power spectrum ``|rfft|^2`` is taken at the frequencies ``rfftfreq(N, dt)`` with ``dt`` the
    median sample interval, and the energy of the bins strictly above ``cutoff_hz`` is divided by
    the energy of all bins (DC included).

    Parameters
    ----------
    t_s : (N,) array_like
        Uniform sample times [s]; pass the steady-state window ([6, 10] s by default).
    u : (N,) array_like
        Signal, e.g. U1 [N].
    cutoff_hz : float, optional
        Cutoff frequency [Hz], default 10 Hz. Must lie below the Nyquist frequency to be meaningful.

    Returns
    -------
    float
        Fraction in [0, 1] [-]; 0.0 if the signal is constant or has fewer than 2 samples;
        NaN if the signal contains NaN.
    """
    t = np.asarray(t_s, dtype=float).ravel()
    uu = np.asarray(u, dtype=float).ravel()
    if t.size != uu.size:
        raise ValueError(f"hf_fraction: t_s and u differ in length ({t.size}, {uu.size})")
    if uu.size < 2:
        return 0.0
    if not np.all(np.isfinite(uu)):
        return float("nan")
    scale = max(1.0, float(np.max(np.abs(uu))))
    if float(np.ptp(uu)) <= 1e-12 * scale:
        return 0.0
    dt = float(np.median(np.diff(t)))
    if dt <= 0.0:
        raise ValueError("hf_fraction: t_s must be increasing")
    x = (uu - uu.mean()) * np.hanning(uu.size)
    energy = np.abs(np.fft.rfft(x)) ** 2
    freq = np.fft.rfftfreq(uu.size, dt)
    total = float(energy.sum())
    if total <= 0.0:
        return 0.0
    return float(energy[freq > cutoff_hz].sum() / total)


def wrap_pi(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to (-π, π].

    Parameters
    ----------
    a : array_like
        Angles [rad].

    Returns
    -------
    numpy.ndarray
        Wrapped angles [rad], same shape; ``π`` stays ``π`` and ``-π`` maps to ``π``.
    """
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)


# ----------------------------------------------------------------------------------------------
# All metrics of a run
# ----------------------------------------------------------------------------------------------
def _num(x: Any) -> float | None:
    """A Python float, or None for None/NaN/inf (JSON-ready)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def _peak_abs(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if x.size else float("nan")


def compute_metrics(
    rec: RunRecord,
    window_s: tuple[float, float] = (0.0, 10.0),
    steady_len_s: float = STEADY_LEN_S,
) -> dict[str, Any]:
    """All metrics of one run, as a JSON-ready dict (docs/model.md §9, compare with docs/model.md §12).

    Definitions (W = metrics window ``[t0, t1]``, S = steady window ``[max(t0, t1 - steady_len_s), t1]``,
    true states, final target ``target_ned_m``; per-axis step ``Δ = target - start``; for the
    altitude ``h = -down`` so start/target/true values are negated down components):

    * ``settle_2pct_s``, ``settle_5pct_s`` : ``{"north", "east", "alt"}`` -> [s] or None.
      :func:`settling_time_s` over W of ``y`` to the target with the band ``pct/100 * |Δ|``
      (``pct/100 * 1 m`` when ``Δ = 0``), measured from ``t0``.
    * ``overshoot_pct`` : ``{"north", "east", "alt"}`` -> [%]. :func:`overshoot_pct` over W; 0 when
      ``Δ = 0``.
    * ``rms_ss_m`` : ``{"north", "east", "alt"}`` -> [m]. RMS of ``y - target`` over S.
    * ``tv_rate`` : ``{"U1".."U4"}`` -> [N/s] for U1, [N m/s] for U2..U4. :func:`tv_rate` of
      ``u_applied`` over W with ``T = t1 - t0``.
    * ``hf_frac`` : ``{"U1".."U4"}`` -> [-]. :func:`hf_fraction` of ``u_applied`` over S, 10 Hz.
    * ``std_ss`` : ``{"U1".."U4"}`` -> [N] / [N m]. Population std of ``u_applied`` over S.
    * ``peak_abs`` : ``{"U1".."U4"}`` -> [N] / [N m]. ``max |u_applied|`` over W.
    * ``rms`` : ``{"U1".."U4"}`` -> [N] / [N m]. RMS of ``u_applied`` (not of its deviation) over W.
    * ``sat_frac`` : [-] fraction of ticks in W with any ``rotor_sat`` flag set.
    * ``rotor_sat_frac`` : list of 4 [-], per-rotor fraction of ticks in W at a limit.
    * ``yaw_desat_frac`` : [-] fraction of ticks in W with ``yaw_desat``.
    * ``peak_tilt_deg`` : [deg] ``max acos(cos φ cos θ)`` over W (true attitude).
    * ``angle_settle_s`` : ``{"roll", "pitch", "yaw"}`` -> [s] or None. :func:`settling_time_s` over
      W of the error ``euler - ref_euler`` (yaw error wrapped to (-π, π]) with an absolute band
      of 0.02 rad.
    * ``angle_peak_err_deg`` : ``{"roll", "pitch", "yaw"}`` -> [deg] ``max |error|`` over W.
    * ``angle_rms_ss_deg`` : ``{"roll", "pitch", "yaw"}`` -> [deg] RMS error over S.
    * ``crashed`` : bool, ``rec.crashed``.
    * Bookkeeping: ``window_s`` [t0, t1], ``steady_window_s`` [s], ``n_ticks`` (ticks in W),
      ``config`` (``rec.meta.get("name")`` or ``rec.meta.get("config")``, else None).

    Every number is a Python float; "not settled" and non-finite values are ``None``.

    Parameters
    ----------
    rec : RunRecord
        The run.
    window_s : (float, float), optional
        Metrics window ``(t0, t1)`` [s], default ``(0, 10)``; the step is taken to happen at t0.
    steady_len_s : float, optional
        Length of the steady-state window at the end of W [s], default 4.

    Returns
    -------
    dict
        The metrics above (JSON-serialisable with ``json.dumps(..., allow_nan=False)``).

    Raises
    ------
    ValueError
        If the window is empty or contains no tick.
    """
    t0, t1 = float(window_s[0]), float(window_s[1])
    if not t1 > t0:
        raise ValueError(f"compute_metrics: empty window {window_s}")
    ts0 = max(t0, t1 - float(steady_len_s))
    t_all = np.asarray(rec.t_s, dtype=float)
    w = (t_all >= t0 - _T_EPS_S) & (t_all <= t1 + _T_EPS_S)
    s = (t_all >= ts0 - _T_EPS_S) & (t_all <= t1 + _T_EPS_S)
    if not w.any():
        raise ValueError(f"compute_metrics: no tick in window {window_s}")
    t_w, t_s_ = t_all[w], t_all[s]

    pos = np.asarray(rec.pos_ned_m, dtype=float)
    start = np.asarray(rec.start_ned_m, dtype=float)
    target = np.asarray(rec.target_ned_m, dtype=float)
    # north, east, altitude h = -down
    sign = np.array([1.0, 1.0, -1.0])
    y_all = pos * sign
    y_start = start * sign
    y_target = target * sign

    out: dict[str, Any] = {
        "config": rec.meta.get("name", rec.meta.get("config")) if isinstance(rec.meta, dict) else None,
        "window_s": [t0, t1],
        "steady_window_s": [ts0, t1],
        "n_ticks": int(w.sum()),
    }
    settle2: dict[str, float | None] = {}
    settle5: dict[str, float | None] = {}
    over: dict[str, float | None] = {}
    rms_ss: dict[str, float | None] = {}
    for i, ax in enumerate(POSITION_AXES):
        step = y_target[i] - y_start[i]
        ref_mag = abs(step) if step != 0.0 else 1.0
        yw = y_all[w, i]
        settle2[ax] = _num(settling_time_s(t_w, yw, y_target[i], 0.02 * ref_mag, t_step_s=t0))
        settle5[ax] = _num(settling_time_s(t_w, yw, y_target[i], 0.05 * ref_mag, t_step_s=t0))
        over[ax] = _num(overshoot_pct(yw, y_start[i], y_target[i]))
        rms_ss[ax] = _num(_rms(y_all[s, i] - y_target[i]))
    out["settle_2pct_s"] = settle2
    out["settle_5pct_s"] = settle5
    out["overshoot_pct"] = over
    out["rms_ss_m"] = rms_ss

    u = np.asarray(rec.u_applied, dtype=float)
    out["tv_rate"] = {n: _num(tv_rate(t_w, u[w, j], duration_s=t1 - t0)) for j, n in enumerate(U_NAMES)}
    out["hf_frac"] = {n: _num(hf_fraction(t_s_, u[s, j])) for j, n in enumerate(U_NAMES)}
    out["std_ss"] = {n: _num(np.std(u[s, j]) if s.any() else None) for j, n in enumerate(U_NAMES)}
    out["peak_abs"] = {n: _num(_peak_abs(u[w, j])) for j, n in enumerate(U_NAMES)}
    out["rms"] = {n: _num(_rms(u[w, j])) for j, n in enumerate(U_NAMES)}

    sat = np.asarray(rec.rotor_sat, dtype=bool)[w]
    out["sat_frac"] = float(np.mean(np.any(sat, axis=1)))
    out["rotor_sat_frac"] = [float(v) for v in np.mean(sat, axis=0)]
    out["yaw_desat_frac"] = float(np.mean(np.asarray(rec.yaw_desat, dtype=bool)[w]))

    eul = np.asarray(rec.euler_rad, dtype=float)
    cos_tilt = np.clip(np.cos(eul[w, 0]) * np.cos(eul[w, 1]), -1.0, 1.0)
    out["peak_tilt_deg"] = _num(np.degrees(np.nanmax(np.arccos(cos_tilt))) if np.any(np.isfinite(cos_tilt)) else None)

    err = eul - np.asarray(rec.ref_euler_rad, dtype=float)
    err[:, 2] = wrap_pi(err[:, 2])
    out["angle_settle_s"] = {
        ax: _num(settling_time_s(t_w, err[w, k], 0.0, ANGLE_BAND_RAD, t_step_s=t0)) for k, ax in enumerate(ANGLE_AXES)
    }
    out["angle_peak_err_deg"] = {ax: _num(np.degrees(_peak_abs(err[w, k]))) for k, ax in enumerate(ANGLE_AXES)}
    out["angle_rms_ss_deg"] = {ax: _num(np.degrees(_rms(err[s, k]))) for k, ax in enumerate(ANGLE_AXES)}
    out["crashed"] = bool(rec.crashed)
    return out


# ----------------------------------------------------------------------------------------------
# Plain-text table
# ----------------------------------------------------------------------------------------------
#: Display string of a None ("not settled", docs/model.md §9).
NOT_SETTLED = "n.s."


@dataclass(frozen=True)
class TableRow:
    """One row of :func:`format_table`.

    Attributes
    ----------
    label : str
        Row label as printed (unit in brackets), also the key returned by :func:`parse_table`.
    path : tuple of str
        Keys into a :func:`compute_metrics` dict (e.g. ``("settle_2pct_s", "north")``).
    scale : float
        Display value = dict value * scale (e.g. 1000 for m -> mm, 100 for a fraction -> %).
    decimals : int
        Digits after the decimal point when printed; the display rounding is therefore at most
        ``0.5 * 10**-decimals`` in display units (see :attr:`tolerance`).
    kind : str
        ``"num"`` (float or None -> "n.s.") or ``"bool"`` (printed "yes"/"no", parsed as 1.0/0.0).
    """

    label: str
    path: tuple[str, ...]
    scale: float = 1.0
    decimals: int = 2
    kind: str = "num"

    @property
    def tolerance(self) -> float:
        """Largest display rounding error in display units (``0.5 * 10**-decimals``)."""
        return 0.5 * 10.0 ** (-self.decimals) if self.kind == "num" else 0.0

    def value(self, metrics: Mapping[str, Any]) -> float | None:
        """Unrounded display-unit value of this row for one :func:`compute_metrics` dict.

        Parameters
        ----------
        metrics : dict
            Output of :func:`compute_metrics`.

        Returns
        -------
        float or None
            ``metrics[path] * scale`` (None stays None; bool rows give 1.0/0.0).
        """
        v: Any = metrics
        for key in self.path:
            v = v[key]
        if self.kind == "bool":
            return 1.0 if v else 0.0
        return None if v is None else float(v) * self.scale

    def fmt(self, metrics: Mapping[str, Any]) -> str:
        """Display string of this row for one metrics dict.

        Parameters
        ----------
        metrics : dict
            Output of :func:`compute_metrics`.

        Returns
        -------
        str
            The display-unit value with :attr:`decimals` fixed decimals, ``"n.s."`` for None,
            or ``"yes"``/``"no"`` for a bool row.
        """
        v = self.value(metrics)
        if self.kind == "bool":
            return "yes" if v else "no"
        if v is None or not math.isfinite(v):
            return NOT_SETTLED
        return f"{v:.{self.decimals}f}"


def _rows() -> tuple[TableRow, ...]:
    rows: list[TableRow] = []
    for pct, key in ((2, "settle_2pct_s"), (5, "settle_5pct_s")):
        for ax in POSITION_AXES:
            rows.append(TableRow(f"settle {pct}% {ax} [s]", (key, ax), 1.0, 2))
    for ax in POSITION_AXES:
        rows.append(TableRow(f"overshoot {ax} [%]", ("overshoot_pct", ax), 1.0, 2))
    for ax in POSITION_AXES:
        rows.append(TableRow(f"steady RMS {ax} [mm]", ("rms_ss_m", ax), 1000.0, 2))
    for ax in ("roll", "pitch"):
        rows.append(TableRow(f"steady RMS {ax} [deg]", ("angle_rms_ss_deg", ax), 1.0, 3))
    rows.append(TableRow("U1 TV rate [N/s]", ("tv_rate", "U1"), 1.0, 2))
    rows.append(TableRow("U2 TV rate [N m/s]", ("tv_rate", "U2"), 1.0, 3))
    rows.append(TableRow("U3 TV rate [N m/s]", ("tv_rate", "U3"), 1.0, 3))
    rows.append(TableRow("U1 HF fraction [-]", ("hf_frac", "U1"), 1.0, 4))
    rows.append(TableRow("sat_frac [%]", ("sat_frac",), 100.0, 2))
    rows.append(TableRow("peak tilt [deg]", ("peak_tilt_deg",), 1.0, 2))
    rows.append(TableRow("crashed", ("crashed",), 1.0, 0, "bool"))
    return tuple(rows)


#: Rows printed by :func:`format_table`, in order. Public so that tests and reports can map a
#: parsed table back to :func:`compute_metrics` values (``row.value(metrics)``, ``row.tolerance``).
TABLE_ROWS: tuple[TableRow, ...] = _rows()

_SEP = " | "


def table_values(metrics: Mapping[str, Any]) -> dict[str, float | None]:
    """Unrounded display-unit values of every table row for one run.

    Parameters
    ----------
    metrics : dict
        Output of :func:`compute_metrics`.

    Returns
    -------
    dict
        ``{row.label: row.value(metrics)}`` for each row of :data:`TABLE_ROWS`; the same mapping
        :func:`parse_table` returns per configuration, before display rounding.
    """
    return {row.label: row.value(metrics) for row in TABLE_ROWS}


def format_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    """Plain-text comparison table, one column per configuration (cf. docs/model.md §12).

    Layout: a header line ``metric | <config 1> | <config 2> ...``, a ``---+---`` rule, then one
    line per row of :data:`TABLE_ROWS`, cells separated by ``" | "``. Values are the
    :func:`compute_metrics` values times ``row.scale`` (RMS in mm, sat_frac in %), printed with
    ``row.decimals`` fixed decimals (so rounded by at most ``row.tolerance``): settling [s],
    overshoot [%], position RMS [mm], peak tilt [deg], U1 TV [N/s] and sat_frac [%] with 2
    decimals; roll/pitch RMS [deg] and U2/U3 TV [N m/s] with 3; U1 HF fraction with 4. ``None``
    prints as ``n.s.``; ``crashed`` prints ``yes``/``no``.

    Parameters
    ----------
    results : dict[str, dict]
        ``{configuration name: compute_metrics(...)}``; column order follows the dict order.
        Names must be non-empty, must not contain ``"|"`` or a newline, and must be unique after
        stripping whitespace.

    Returns
    -------
    str
        The table, lines joined with ``"\\n"``, with a trailing newline.

    Raises
    ------
    ValueError
        On a configuration name that would not parse back.
    """
    names = [str(n) for n in results]
    for n in names:
        if not n.strip() or "|" in n or "\n" in n:
            raise ValueError(f"format_table: configuration name {n!r} cannot be tabulated")
    if len({n.strip() for n in names}) != len(names):
        raise ValueError("format_table: configuration names must be unique")
    cells = [[row.fmt(m) for m in results.values()] for row in TABLE_ROWS]
    w0 = max(len("metric"), *(len(r.label) for r in TABLE_ROWS))
    widths = [max(len(n), *(len(c[j]) for c in cells)) for j, n in enumerate(names)]
    lines = [_SEP.join(["metric".ljust(w0)] + [n.rjust(wj) for n, wj in zip(names, widths)]).rstrip()]
    lines.append("-+-".join(["-" * w0] + ["-" * wj for wj in widths]))
    for row, c in zip(TABLE_ROWS, cells):
        lines.append(_SEP.join([row.label.ljust(w0)] + [v.rjust(wj) for v, wj in zip(c, widths)]))
    return "\n".join(lines) + "\n"


def parse_table(text: str) -> dict[str, dict[str, float | None]]:
    """Invert :func:`format_table`.

    Lines without ``"|"`` and rule lines (only ``-``, ``+`` and spaces) are ignored, so the table
    may be embedded in a longer report. The first remaining line is the header.

    Parameters
    ----------
    text : str
        Output of :func:`format_table`.

    Returns
    -------
    dict[str, dict[str, float | None]]
        ``{configuration: {row label: value}}`` in display units (see :data:`TABLE_ROWS` for the
        scale of each row); ``n.s.`` -> None; ``yes``/``no`` -> 1.0/0.0.

    Raises
    ------
    ValueError
        On a malformed table (no header, ragged rows, unparseable cell).
    """
    lines = [ln for ln in text.splitlines() if "|" in ln and not set(ln.strip()) <= set("-+ ")]
    if not lines:
        raise ValueError("parse_table: no table found")
    header = [c.strip() for c in lines[0].split("|")]
    names = header[1:]
    parsed: dict[str, dict[str, float | None]] = {n: {} for n in names}
    for ln in lines[1:]:
        cells = [c.strip() for c in ln.split("|")]
        if len(cells) != len(header):
            raise ValueError(f"parse_table: expected {len(header)} cells, got {len(cells)}: {ln!r}")
        label = cells[0]
        for n, c in zip(names, cells[1:]):
            parsed[n][label] = _parse_cell(c)
    return parsed


def _parse_cell(c: str) -> float | None:
    if c == NOT_SETTLED:
        return None
    if c == "yes":
        return 1.0
    if c == "no":
        return 0.0
    try:
        return float(c)
    except ValueError as exc:
        raise ValueError(f"parse_table: cannot parse cell {c!r}") from exc

