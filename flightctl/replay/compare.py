"""The estimator against the autopilot's own estimate in the same log, and fault detection (pure).

``flightctl replay --compare`` reports, for the estimate the replayed companion computed at each control
tick against the attitude and altitude the autopilot logged:

* roll, pitch and yaw error: RMS and maximum [deg] (yaw error wrapped to (-180, 180]);
* altitude error: RMS and maximum [m], after aligning the two datums at a single instant (the first
  reference sample inside the replayed span; the offset is reported). The offset is never fitted over
  the flight, which would hide drift.

Faults (:func:`detect_faults`) are reported with their time, never raised:

* ``attitude beyond limits``: the autopilot's or our roll or pitch beyond ``tilt_limit_deg`` (a flip,
  a crash, or a vehicle on its side);
* ``estimate diverges``: our estimate departs from the autopilot's on one axis for a while: roll or
  pitch by more than ``diverge_deg`` for ``diverge_s``, yaw by more than ``diverge_yaw_deg`` for
  ``diverge_s``, altitude by more than ``diverge_alt_m`` for ``diverge_alt_s`` (:func:`_runs_over`);
  one fault per axis, naming it;
* ``estimate never converged`` (from the replay, not from this comparison: :func:`never_converged_fault`).

Faults of the estimate (``"ours": True``) are failures of the estimator on that log (``estimator_faults``
counts them), unless they come after the vehicle's own fault (``attitude beyond limits`` of the autopilot's
attitude: a flip or a crash), which are reported with ``"after_vehicle_fault": True``.

The error figures are computed over the span before the first fault minus ``fault_margin_s`` (what a
crash does to the attitude is not an estimation error), over the span after it (``after_fault``: from
the first fault plus the margin to the end, so that a recovery, or its absence, is measured too), and
over the whole span.
Times are on the autopilot's (log's) clock [us]; angles ZYX Euler [rad] in, [deg] out.
"""

from __future__ import annotations

import math

import numpy as np


def _wrap_rad(x: np.ndarray) -> np.ndarray:
    return (x + np.pi) % (2.0 * np.pi) - np.pi


def _interp_angles(t_query: np.ndarray, t: np.ndarray, ang: np.ndarray) -> np.ndarray:
    """Linear interpolation of wrapped angles [rad] (through their unwrapped form), wrapped back."""
    return _wrap_rad(np.interp(t_query, t, np.unwrap(ang)))


def to_trimmed_frame(euler_rad: np.ndarray, trim_rad) -> np.ndarray:
    """Attitudes of a body frame rotated by a fixed trim, as ArduPilot reports ATT: with AHRS_TRIM_X/Y
    the vehicle body is the autopilot's IMU body rotated by R_trim = R(trim_x, trim_y, 0), so
    R_vehicle = R_imu R_trim^T. ZYX Euler [rad] in and out, (n, 3). A fixed transform from the log's
    parameters, not a fit."""
    from flightctl.frames import rotation_body_to_ned

    rt = np.asarray(rotation_body_to_ned(float(trim_rad[0]), float(trim_rad[1]), 0.0))
    out = np.empty_like(euler_rad)
    for i, (r, p, y) in enumerate(np.asarray(euler_rad)):
        m = np.asarray(rotation_body_to_ned(r, p, y)) @ rt.T
        out[i] = (math.atan2(m[2, 1], m[2, 2]), math.asin(max(-1.0, min(1.0, -m[2, 0]))), math.atan2(m[1, 0], m[0, 0]))
    return out


def takeoff_time_us(alt_t_us: np.ndarray, alt_m: np.ndarray, t_armed_us: int | None, climb_m: float = 2.0):
    """First time after arming at which the reference altitude is ``climb_m`` above its value at arming
    (a take-off), or None (never armed, or never climbed: a bench or handheld log)."""
    if t_armed_us is None or len(alt_t_us) == 0:
        return None
    after = np.flatnonzero(alt_t_us >= t_armed_us)
    if after.size == 0:
        return None
    h0 = alt_m[after[0]]
    up = after[alt_m[after] > h0 + climb_m]
    return int(alt_t_us[up[0]]) if up.size else None


def _runs_over(t_us: np.ndarray, over: np.ndarray, min_s: float):
    """Index of the start of the first run of True in ``over`` that lasts at least ``min_s`` [s] on the
    times ``t_us`` [us], or None."""
    start = None
    for i in np.flatnonzero(np.diff(np.concatenate(([0], over.astype(np.int8), [0]))) != 0).tolist():
        if start is None:
            start = i                       # a run starts at i ...
        else:
            if (t_us[i - 1] - t_us[start]) * 1e-6 >= min_s:     # ... and ends before i
                return start
            start = None
    return None


def altitude_divergence(t_us: np.ndarray, alt_err_m: np.ndarray, limit_m: float = 3.0, min_s: float = 2.0):
    """The ``estimate diverges`` fault of the altitude: |our altitude - the autopilot's| > ``limit_m`` [m]
    for at least ``min_s`` [s] (times ``t_us`` [us]); None when it never does."""
    if len(t_us) == 0:
        return None
    i = _runs_over(np.asarray(t_us), ~(np.abs(np.asarray(alt_err_m)) <= limit_m), min_s)   # (NaN: over)
    if i is None:
        return None
    return {"t_us": int(t_us[i]), "kind": "estimate diverges", "axis": "altitude", "ours": True,
            "text": f"estimate diverges from the autopilot's at t={t_us[i] * 1e-6:.2f} s: altitude differs by more "
                    f"than {limit_m:.1f} m for {min_s:.1f} s (peak {float(np.nanmax(np.abs(alt_err_m))):.1f} m)"}


def never_converged_fault(t_us: int | None, span_s: float) -> dict:
    """The fault of a replay whose estimator never converged (the companion's arming condition never held
    over ``span_s`` [s] of log)."""
    return {"t_us": int(t_us or 0), "kind": "estimate never converged", "axis": "all", "ours": True,
            "text": f"estimate never converged over the {span_s:.1f} s of the log (the companion would never "
                    "have armed)"}


def detect_faults(t_us: np.ndarray, ref_euler_rad: np.ndarray, est_euler_rad: np.ndarray,
                  tilt_limit_deg: float = 60.0, diverge_deg: float = 20.0, diverge_s: float = 1.0,
                  diverge_yaw_deg: float = 45.0) -> list:
    """Faults in a flight (see module docstring).

    Parameters
    ----------
    t_us : (n,) int array
        Sample times [us] (ascending), common to both series.
    ref_euler_rad, est_euler_rad : (n, 3) arrays
        The autopilot's and our ZYX Euler angles [rad] at those times.
    tilt_limit_deg, diverge_deg : float
        Limits [deg]. diverge_s : float, how long the divergence must last [s].

    Returns
    -------
    list of dict
        ``{"t_us", "kind", "axis", "ours", "text"}``: the first ``attitude beyond limits``, and the first
        divergence of each axis (roll, pitch, yaw), in time order.
    """
    out = []
    if len(t_us) == 0:
        return out
    lim = math.radians(tilt_limit_deg)
    for name, eul in (("the autopilot's", ref_euler_rad), ("our", est_euler_rad)):
        beyond = np.flatnonzero((np.abs(eul[:, 0]) > lim) | (np.abs(eul[:, 1]) > lim))
        if beyond.size:
            i = int(beyond[0])
            out.append({"t_us": int(t_us[i]), "kind": "attitude beyond limits", "axis": "tilt",
                        "ours": name == "our",
                        "text": f"attitude beyond limits at t={t_us[i] * 1e-6:.2f} s: {name} roll "
                                f"{math.degrees(eul[i, 0]):.0f} deg, pitch {math.degrees(eul[i, 1]):.0f} deg "
                                f"(limit {tilt_limit_deg:.0f} deg)"})
    err = np.abs(_wrap_rad(est_euler_rad - ref_euler_rad))
    for k, axis, limit in ((0, "roll", diverge_deg), (1, "pitch", diverge_deg), (2, "yaw", diverge_yaw_deg)):
        i = _runs_over(t_us, ~(err[:, k] <= math.radians(limit)), diverge_s)      # a non-finite estimate too
        if i is not None:
            out.append({"t_us": int(t_us[i]), "kind": "estimate diverges", "axis": axis, "ours": True,
                        "text": f"estimate diverges from the autopilot's at t={t_us[i] * 1e-6:.2f} s: {axis} differs "
                                f"by more than {limit:.0f} deg for {diverge_s:.1f} s"})
    out.sort(key=lambda f: f["t_us"])
    # one report per kind and axis: keep the earliest "attitude beyond limits"
    seen, unique = set(), []
    for f in out:
        key = f["kind"] if f["kind"] == "attitude beyond limits" else (f["kind"], f["axis"])
        if key not in seen:
            seen.add(key)
            unique.append(f)
    return unique


def _stats_deg(err_rad: np.ndarray) -> dict:
    e = np.degrees(err_rad)
    return {"rms": float(np.sqrt(np.mean(e ** 2))), "max": float(np.max(np.abs(e)))}


def compare(ticks: dict, reference: dict, fault_margin_s: float = 2.0, t_armed_us: int | None = None,
            trim_rad=None, extra_faults=(), diverge_alt_m: float = 3.0, diverge_alt_s: float = 2.0,
            gaps_us=(), recovery_s: float = 10.0, **fault_limits) -> dict:
    """Our estimate against the autopilot's (see module docstring).

    Parameters
    ----------
    ticks : dict
        ``t_us`` (n,) [us], ``euler_rad`` (n, 3), ``alt_m`` (n,) [m, up]: the estimate at each tick.
    reference : dict
        ``att_t_us``, ``att_euler_rad`` (m, 3), ``alt_t_us``, ``alt_m``: the autopilot's estimate.
    fault_margin_s : float
        The error window ends this long before the first fault [s].
    t_armed_us : int or None
        When the log shows the vehicle armed [us]; with a take-off after it (:func:`takeoff_time_us`)
        the error window is the flight, from take-off to the fault margin; otherwise the whole span.
    trim_rad : (x, y) or None
        The reference's body-frame trim (ArduPilot AHRS_TRIM_X/Y) [rad], applied to our estimate
        (:func:`to_trimmed_frame`) before comparing.
    gaps_us : (start [us], length [us]) of the log's IMU gaps: a fault of ours that starts inside one or
        within ``recovery_s`` [s] after it is reported (``"during_sensor_gap": True``) but is no estimation
        failure (without the IMU the estimate cannot follow; it must be back within that time).
    extra_faults : faults found elsewhere (:func:`never_converged_fault`), reported with the others.
    diverge_alt_m, diverge_alt_s : the altitude divergence limit [m] and how long it must last [s].
    **fault_limits
        Passed to :func:`detect_faults`.

    Returns
    -------
    dict
        ``samples``, ``span_s`` (start, end) [s], ``window_s`` (start, end) [s], ``roll_deg``,
        ``pitch_deg``, ``yaw_deg`` (each ``{"rms", "max"}`` over the window), ``alt_m`` (``{"rms", "max",
        "offset"}`` or None), ``whole`` (the same figures over the whole span), ``after_fault`` (over the
        span from the first fault plus the margin to the end, with its ``window_s``; None without a fault),
        ``faults``, ``estimator_faults`` (how many of them are our estimate's).
    """
    t = np.asarray(ticks["t_us"], dtype=np.int64)
    if t.size < 2:
        return {"samples": 0, "faults": [], "note": "too few control ticks to compare"}
    order = np.argsort(t, kind="stable")
    t, eul, alt = t[order], np.asarray(ticks["euler_rad"])[order], np.asarray(ticks["alt_m"])[order]
    rt = np.asarray(reference.get("att_t_us", []), dtype=np.int64)
    re = np.asarray(reference.get("att_euler_rad", np.zeros((0, 3))), dtype=float).reshape(-1, 3)
    inside = (rt >= t[0]) & (rt <= t[-1])
    rt, re = rt[inside], re[inside]
    if rt.size < 2:
        return {"samples": 0, "faults": [], "note": "no reference attitude inside the replayed span"}
    ours = np.column_stack([_interp_angles(rt.astype(float), t.astype(float), eul[:, k]) for k in range(3)])
    if trim_rad is not None and any(trim_rad):
        ours = to_trimmed_frame(ours, trim_rad)
    faults = detect_faults(rt, re, ours, **fault_limits)
    at_all = np.asarray(reference.get("alt_t_us", []), dtype=np.int64)
    av_all = np.asarray(reference.get("alt_m", []), dtype=float)
    err = _wrap_rad(ours - re)

    at, av = at_all, av_all
    a_in = (at >= t[0]) & (at <= t[-1])
    at, av = at[a_in], av[a_in]
    alt_err = None
    if at.size >= 2:
        ours_alt = np.interp(at.astype(float), t.astype(float), alt)
        offset = float(av[0] - ours_alt[0])               # the datums, aligned at one instant
        alt_err = ours_alt + offset - av
        f_alt = altitude_divergence(at, alt_err, diverge_alt_m, diverge_alt_s)
        if f_alt is not None:
            faults.append(f_alt)
    faults = sorted(list(faults) + list(extra_faults), key=lambda f: f["t_us"])
    crash = next((f["t_us"] for f in faults if f["kind"] == "attitude beyond limits" and not f["ours"]), None)
    for f in faults:        # what our estimate does once the vehicle itself has flipped or crashed is reported,
        if f["ours"] and crash is not None and f["t_us"] >= crash:       # but is no estimation failure
            f["after_vehicle_fault"] = True
            f["text"] += " (after the vehicle's own fault)"
        elif f["ours"] and any(g0 <= f["t_us"] <= g0 + d + recovery_s * 1e6 for g0, d in gaps_us):
            f["during_sensor_gap"] = True
            f["text"] += f" (in an IMU gap or the {recovery_s:.0f} s after it)"
    end_us = rt[-1]
    if faults:
        end_us = faults[0]["t_us"] - int(fault_margin_s * 1e6)
    t_takeoff = takeoff_time_us(at_all, av_all, t_armed_us)
    start_us = t_takeoff if t_takeoff is not None and t_takeoff < end_us else rt[0]
    win = (rt <= end_us) & (rt >= start_us)

    def figures(mask_att, mask_alt) -> dict:
        d = {k: _stats_deg(err[mask_att, i]) for i, k in enumerate(("roll_deg", "pitch_deg", "yaw_deg"))}
        if alt_err is not None and np.any(mask_alt):
            e = alt_err[mask_alt]
            d["alt_m"] = {"rms": float(np.sqrt(np.mean(e ** 2))), "max": float(np.max(np.abs(e))),
                          "offset": offset}
        else:
            d["alt_m"] = None
        return d

    if not np.any(win):
        win = np.ones_like(win)
    res = {"samples": int(win.sum()), "span_s": (float(t[0] * 1e-6), float(t[-1] * 1e-6)),
           "window_s": (float(rt[win][0] * 1e-6), float(rt[win][-1] * 1e-6))}
    res["window"] = "flight (take-off to fault margin)" if start_us != rt[0] else "whole log" + (
        " to fault margin" if faults else "")
    res["takeoff_s"] = None if t_takeoff is None else t_takeoff * 1e-6
    res["trim_deg"] = None if trim_rad is None else [math.degrees(v) for v in trim_rad]
    res.update(figures(win, ((at <= end_us) & (at >= start_us)) if alt_err is not None else None))
    res["whole"] = figures(np.ones(rt.size, dtype=bool), np.ones(at.size, dtype=bool) if alt_err is not None else None)
    res["after_fault"] = None
    if faults:
        after_us = faults[0]["t_us"] + int(fault_margin_s * 1e6)
        aft = rt >= after_us
        if np.any(aft):
            res["after_fault"] = figures(aft, (at >= after_us) if alt_err is not None else None)
            res["after_fault"]["window_s"] = (float(rt[aft][0] * 1e-6), float(rt[aft][-1] * 1e-6))
    res["faults"] = faults
    res["estimator_faults"] = sum(1 for f in faults if f.get("ours") and not f.get("after_vehicle_fault")
                                  and not f.get("during_sensor_gap"))
    res["series"] = {"t_us": rt, "ref_euler_rad": re, "est_euler_rad": ours,
                     "alt_t_us": at, "ref_alt_m": av, "est_alt_m": None if alt_err is None else alt_err + av}
    return res


def format_compare(c: dict) -> str:
    """A few lines of text for the terminal."""
    if not c.get("samples"):
        return f"compare: {c.get('note', 'nothing to compare')}"
    lines = [f"estimate vs the autopilot's over the {c.get('window', 'span')}, {c['window_s'][0]:.1f}-"
             f"{c['window_s'][1]:.1f} s ({c['samples']} reference samples"
             + (f"; ArduPilot AHRS_TRIM {c['trim_deg'][0]:.2f}/{c['trim_deg'][1]:.2f} deg applied" if c.get("trim_deg") else "")
             + "):"]
    for k in ("roll_deg", "pitch_deg", "yaw_deg"):
        lines.append(f"  {k[:-4]:5s} RMS {c[k]['rms']:6.2f} deg   max {c[k]['max']:6.2f} deg")
    a = c.get("alt_m")
    if a:
        lines.append(f"  alt   RMS {a['rms']:6.3f} m     max {a['max']:6.3f} m   (datum offset {a['offset']:+.2f} m)")
    aft = c.get("after_fault")
    if aft:
        lines.append(f"  after the first fault, {aft['window_s'][0]:.1f}-{aft['window_s'][1]:.1f} s:")
        for k in ("roll_deg", "pitch_deg", "yaw_deg"):
            lines.append(f"    {k[:-4]:5s} RMS {aft[k]['rms']:6.2f} deg   max {aft[k]['max']:6.2f} deg")
        if aft.get("alt_m"):
            lines.append(f"    alt   RMS {aft['alt_m']['rms']:6.3f} m     max {aft['alt_m']['max']:6.3f} m")
    for f in c.get("faults", []):
        lines.append(f"  FAULT: {f['text']}")
    return "\n".join(lines)
