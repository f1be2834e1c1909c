"""A run's altitude estimate against the estimation floor (:mod:`flightctl.estimation.bound`).

From one run's record: the lift-off time (from the true height), the altitude estimate's error at fixed
times after lift-off (:data:`EFFICIENCY_TIMES_S`, for the campaign's efficiency across seeds), and over
the steady window the error's RMS beside the bound's sigma (the study's table). Pure: a record in,
numbers out.
"""

from __future__ import annotations

import math

import numpy as np

from flightctl.estimation.bound import altitude_bound_var, bound_model_from_config

__all__ = ["EFFICIENCY_TIMES_S", "LIFTOFF_RISE_M", "liftoff_time_s", "floor_metrics", "efficiency"]

#: times after lift-off [s] at which each run's altitude estimate error is kept for the efficiency
EFFICIENCY_TIMES_S = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0)
#: the true height must rise this far above the pad [m] to count as lift-off
LIFTOFF_RISE_M = 0.001


def liftoff_time_s(t_s: np.ndarray, pos_ned_m: np.ndarray, start_ned_m: np.ndarray) -> float | None:
    """First tick time [s] at which the true height (up) is :data:`LIFTOFF_RISE_M` above the start, or None."""
    rise = -(np.asarray(pos_ned_m, dtype=float)[:, 2] - float(start_ned_m[2]))
    above = np.flatnonzero(rise > LIFTOFF_RISE_M)
    return None if len(above) == 0 else float(np.asarray(t_s, dtype=float)[above[0]])


def floor_metrics(cfg, rec, steady_window_s, noise_scale: float = 1.0) -> dict:
    """The altitude estimate of one run against the Cramér–Rao floor.

    Parameters
    ----------
    cfg : Config (the sensors of the bound).  rec : RunRecord (true and estimated NED positions, ``t_s`` [s]).
    steady_window_s : (t0, t1) [s] of mission time, the window of the steady RMS.
    noise_scale : the scenario's factor on the sensors' sigmas.

    Returns
    -------
    dict
        ``liftoff_s`` [s] or None; ``alt_est_rms_ss_m`` RMS of (estimated - true height) over the steady
        window [m]; ``alt_bound_ss_m`` the bound's sigma over the same ticks (the root of its mean variance,
        time from lift-off) [m]; ``alt_err_m`` {"<t>s": error [m] at t s after lift-off (nearest tick), None
        past the record} for t in :data:`EFFICIENCY_TIMES_S`; ``alt_bound_m`` {"<t>s": the bound's sigma [m]} at
        the same times. None where not defined.
    """
    t = np.asarray(rec.t_s, dtype=float)
    pos = np.asarray(rec.pos_ned_m, dtype=float)
    est = np.asarray(rec.est_pos_ned_m, dtype=float)
    err = -(est[:, 2] - pos[:, 2])         # estimated minus true height (up) [m]
    t_lo = liftoff_time_s(t, pos, np.asarray(rec.start_ned_m, dtype=float))
    out = {"liftoff_s": t_lo, "alt_est_rms_ss_m": None, "alt_bound_ss_m": None,
           "alt_err_m": {f"{x:g}s": None for x in EFFICIENCY_TIMES_S}}
    model = bound_model_from_config(cfg, noise_scale)
    out["alt_bound_m"] = {f"{x:g}s": float(v) for x, v in
                          zip(EFFICIENCY_TIMES_S, np.sqrt(altitude_bound_var(model, EFFICIENCY_TIMES_S)))}
    if t_lo is None:
        return out
    s = (t >= steady_window_s[0] - 1e-9) & (t <= steady_window_s[1] + 1e-9) & (t > t_lo)
    if s.any() and np.all(np.isfinite(err[s])):
        out["alt_est_rms_ss_m"] = float(np.sqrt(np.mean(err[s] ** 2)))
        var = altitude_bound_var(model, t[s] - t_lo)
        out["alt_bound_ss_m"] = float(np.sqrt(np.mean(var))) if np.all(np.isfinite(var)) else None
    dt = np.median(np.diff(t)) if len(t) > 1 else 0.0
    for x in EFFICIENCY_TIMES_S:
        i = int(np.searchsorted(t, t_lo + x - 0.5 * dt))
        if i < len(t) and abs(t[i] - (t_lo + x)) <= dt and math.isfinite(err[i]):
            out["alt_err_m"][f"{x:g}s"] = float(err[i])
    return out


def efficiency(bound_var_m2: float, errors_m) -> float | None:
    """Estimator efficiency at one time after lift-off: the bound's variance over the error's mean square
    across runs (1 = at the floor; the mean square counts a bias as error). None with no finite error."""
    e = np.asarray([x for x in errors_m if x is not None and math.isfinite(x)], dtype=float)
    if len(e) == 0:
        return None
    ms = float(np.mean(e ** 2))
    return None if ms == 0 else float(bound_var_m2 / ms)
