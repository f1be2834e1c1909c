"""Gust rejection, measured apart from settling: how the vehicle settled before the gust, how far the gust
pushed it, and how soon it was back in its band after the gust.

The study's settling time counts the last entry into the band within the metrics window, so a gust that
arrives after the vehicle has settled (the params' gust blows from 6 to 8 s, the window ends at 10 s) makes
"5 % band by 3 s" a test of whether the controller holds 5 cm through the gust, not of settling. These
metrics split the two questions, on the true position (a pure function of a study's run record):

* ``settle_5pct_before_s``: the 5 % settling time over the window up to the gust's onset [s];
* ``peak_dev_m``: the largest distance from the target from the gust's onset to the window's end [m];
* ``recover_5pct_s``: from the gust's end, the time until the axis is back within its 5 % band for good (0 if
  it never left it; None if not back by the window's end) [s].

Each is per axis (north, east, altitude); the bands are those of the study (5 % of each axis's step).
"""

from __future__ import annotations

import numpy as np

from flightctl.metrics import settling_time_s

__all__ = ["gust_metrics"]

_AXES = ("north", "east", "alt")


def gust_metrics(t_s, pos_ned_m, start_ned_m, target_ned_m, window_s, gust_start_s: float,
                 gust_duration_s: float) -> dict:
    """The gust metrics of one run (module docstring).

    Parameters
    ----------
    t_s : (N,) tick times since the mission start [s].
    pos_ned_m : (N, 3) true position, NED [m].
    start_ned_m, target_ned_m : (3,) start and final target, NED [m].
    window_s : (t0, t1), the metrics window [s].
    gust_start_s, gust_duration_s : the gust's onset and length [s].

    Returns
    -------
    dict
        ``{"settle_5pct_before_s": {axis: s or None}, "peak_dev_m": {axis: m}, "recover_5pct_s": {axis: s or
        None}}``; an empty dict if the gust does not start inside the window, or the run ended before it.
    """
    t = np.asarray(t_s, dtype=float)
    t0, t1 = float(window_s[0]), float(window_s[1])
    g0, g1 = float(gust_start_s), float(gust_start_s) + float(gust_duration_s)
    if not t0 < g0 < t1:
        return {}
    sign = np.array([1.0, 1.0, -1.0])                 # north, east, altitude (h = -down)
    y = np.asarray(pos_ned_m, dtype=float) * sign
    y0, yt = np.asarray(start_ned_m, dtype=float) * sign, np.asarray(target_ned_m, dtype=float) * sign
    before = (t >= t0) & (t < g0)
    after = (t >= g0) & (t <= t1)
    if not after.any():                                # a run shorter than the gust's onset (--duration)
        return {}
    tail = (t >= g1) & (t <= t1)
    out: dict = {"settle_5pct_before_s": {}, "peak_dev_m": {}, "recover_5pct_s": {}}
    for i, ax in enumerate(_AXES):
        step = yt[i] - y0[i]
        band = 0.05 * (abs(step) if step != 0.0 else 1.0)
        out["settle_5pct_before_s"][ax] = settling_time_s(t[before], y[before, i], yt[i], band, t_step_s=t0)
        out["peak_dev_m"][ax] = float(np.max(np.abs(y[after, i] - yt[i])))
        out["recover_5pct_s"][ax] = (settling_time_s(t[tail], y[tail, i], yt[i], band, t_step_s=g1)
                                     if tail.any() else None)
    return out
