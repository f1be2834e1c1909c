"""PX4 SIH's ground truth beside its own estimate: how far PX4's LOCAL_POSITION_NED is from where the
simulated vehicle really is, and how noisy it is (docs/real-drone.md, "Real PX4").

SIH publishes the simulated vehicle's true state; PX4 streams it as HIL_STATE_QUATERNION (id 115: true
latitude, longitude and altitude) on request. :class:`TruthRecorder` listens on PX4's ground-station link
(UDP 18570 + instance, so the flight's own onboard link is left alone), sends a GCS heartbeat, asks for
HIL_STATE_QUATERNION and LOCAL_POSITION_NED at 50 Hz, and keeps both with their arrival time (HIL_STATE_QUATERNION
carries no usable timestamp in this build: time_usec is 0). :func:`estimate_error` compares them.
"""

from __future__ import annotations

import math
import struct
import threading
import time

import numpy as np

EARTH_RADIUS_M = 6371000.0


class TruthRecorder:
    """Record SIH's truth and PX4's local position on PX4 instance ``instance``'s GCS link (a thread)."""

    def __init__(self, instance: int) -> None:
        self.instance = instance
        self.truth: list = []     # (host s, lat 1e-7 deg, lon 1e-7 deg, alt mm, true attitude w x y z, PX4 time us)
        self.lpos: list = []      # (host s, time_boot s, x, y, z [m], vx, vy, vz [m/s], NED)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(3.0)

    def _run(self) -> None:
        from tests.firmware.harness import px4_gcs_messages

        for m in px4_gcs_messages(self.instance, {115: 20_000, 32: 20_000},
                                  ["HIL_STATE_QUATERNION", "LOCAL_POSITION_NED"], self._stop.is_set):
            if m.get_type() == "HIL_STATE_QUATERNION":
                self.truth.append((time.monotonic(), m.lat, m.lon, m.alt, *m.attitude_quaternion, m.time_usec))
            else:
                self.lpos.append((time.monotonic(), m.time_boot_ms * 1e-3, m.x, m.y, m.z, m.vx, m.vy, m.vz))


def estimate_error(truth, lpos, t0_boot_s: float, t1_boot_s: float) -> dict | None:
    """PX4's local position against SIH's truth over [t0, t1] of PX4's boot clock [s].

    Parameters
    ----------
    truth : rows (host s, lat [1e-7 deg], lon [1e-7 deg], alt [mm]); lpos : rows (host s, boot s, x, y, z
        [m, NED]), both from :class:`TruthRecorder` (the truth is interpolated to each local position's
        arrival time).

    Returns
    -------
    dict or None
        Per axis ('north', 'east', 'up'): ``error_p2p_m`` (peak to peak of estimate minus truth),
        ``error_std_m``, ``error_rate_max_m_s`` (largest change of that error over 0.5 s, per second) and
        ``noise_std_m`` (the estimate minus its own 0.5 s moving mean: its high-frequency noise) and, when
        the rows carry PX4's velocity, ``velocity_error_rms_m_s`` (PX4's velocity against the truth's, a
        central difference over 0.2 s) and ``velocity_truth_rms_m_s``; None with fewer than 2 s of both.
    """
    tr, lp = np.asarray(truth, float), np.asarray(lpos, float)
    if tr.ndim != 2 or lp.ndim != 2 or len(tr) < 50 or len(lp) < 50:
        return None
    w = (lp[:, 1] >= t0_boot_s) & (lp[:, 1] <= t1_boot_s)
    if w.sum() < 100:
        return None
    lat0 = tr[0, 1] * 1e-7
    north = np.radians((tr[:, 1] - tr[0, 1]) * 1e-7) * EARTH_RADIUS_M
    east = np.radians((tr[:, 2] - tr[0, 2]) * 1e-7) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    up = (tr[:, 3] - tr[0, 3]) * 1e-3
    out = {}
    n_avg = 25                                   # 0.5 s at 50 Hz
    for k, (name, true_k, est_k) in enumerate((("north", north, lp[:, 2]), ("east", east, lp[:, 3]),
                                               ("up", up, -lp[:, 4]))):
        t_host = lp[w, 0]
        est = est_k[w]
        err = est - np.interp(t_host, tr[:, 0], true_k)
        mean = np.convolve(est, np.ones(n_avg) / n_avg, mode="valid")
        noise = est[n_avg // 2: n_avg // 2 + len(mean)] - mean
        blocks = err[: len(err) // n_avg * n_avg].reshape(-1, n_avg).mean(axis=1)
        out[name] = {"error_p2p_m": float(np.ptp(err)), "error_std_m": float(err.std()),
                     "error_rate_max_m_s": float(np.abs(np.diff(blocks)).max() / 0.5) if len(blocks) > 1 else 0.0,
                     "noise_std_m": float(noise.std())}
        if lp.shape[1] >= 8:
            v_true = (np.interp(t_host + 0.1, tr[:, 0], true_k) - np.interp(t_host - 0.1, tr[:, 0], true_k)) / 0.2
            v_est = lp[w, 5 + k] * (-1.0 if name == "up" else 1.0)
            out[name]["velocity_error_rms_m_s"] = float(np.sqrt(np.mean((v_est - v_true) ** 2)))
            out[name]["velocity_truth_rms_m_s"] = float(np.sqrt(np.mean(v_true ** 2)))
    return out


def loop_margins(kp_per_s2: float, kd_per_s: float, att_gain: float, att_tau_s: float, att_delay_s: float,
                 drag_per_s: float) -> tuple:
    """Gain and phase margin of a horizontal position loop flown through an attitude response.

    The loop: a PD law on position (acceleration command kp e + kd e_dot [m/s^2]) becomes a tilt command;
    the tilt follows it as the identified first order plus dead time (gain, tau, delay); the vehicle
    accelerates by g tan(tilt) ~ the commanded acceleration, less linear drag (drag_per_s [1/s]). Open loop
    L(jw) = (kp + kd jw) G e^(-jw d) / ((1 + jw tau) jw (jw + c)).

    Returns
    -------
    (gain_margin [-], phase_margin [deg]); (inf, ...) when the phase never crosses -180 deg.
    """
    w = np.logspace(-2, 2.5, 6000)
    s = 1j * w
    L = (kp_per_s2 + kd_per_s * s) * att_gain * np.exp(-s * att_delay_s) / ((1 + s * att_tau_s) * s * (s + drag_per_s))
    mag, ph = np.abs(L), np.unwrap(np.angle(L))
    i_c = np.flatnonzero(mag < 1.0)
    pm = float(np.degrees(ph[i_c[0]]) + 180.0) if i_c.size else 180.0
    i_p = np.flatnonzero(ph < -np.pi)
    gm = float(1.0 / mag[i_p[0]]) if i_p.size else math.inf
    return gm, pm


def residual_with_loop(t_s, err_m, kp_per_s2: float, kd_per_s: float, att_gain: float, att_tau_s: float,
                       att_delay_s: float, drag_per_s: float, dt_s: float = 0.005) -> np.ndarray:
    """What the estimate shows of a vehicle held at a point while the estimate wanders by ``err_m`` (the
    estimate minus the truth) [m]: the loop of :func:`loop_margins` flown on the estimate (position and
    velocity both carry the error), simulated at ``dt_s``; returns estimate minus reference at ``t_s`` [m]."""
    t = np.arange(t_s[0], t_s[-1], dt_s)
    e = np.interp(t, t_s, err_m)
    e_dot = np.gradient(e, dt_s)
    n_delay = int(round(att_delay_s / dt_s))
    x = v = a = 0.0
    cmd_hist = [0.0] * (n_delay + 1)
    out = np.empty_like(t)
    for i in range(len(t)):
        x_est, v_est = x + e[i], v + e_dot[i]
        out[i] = x_est
        cmd_hist.append(-(kp_per_s2 * x_est + kd_per_s * v_est))
        u = cmd_hist[-1 - n_delay]
        a += dt_s / att_tau_s * (att_gain * u - a)      # the attitude response, as acceleration g tilt
        v += dt_s * (a - drag_per_s * v)
        x += dt_s * v
    return np.interp(t_s, t, out)


def best_hold(t_s, err_m, att_gain: float, att_tau_s: float, att_delay_s: float, drag_per_s: float,
              min_gain_margin: float = 2.0, min_phase_margin_deg: float = 45.0) -> dict:
    """The smallest peak deviation of the estimate any PD position loop with at least the given margins
    achieves against the estimate's own wander ``err_m`` [m] (a grid over kp, kd), and the gains that
    achieve it."""
    best = {"peak_m": math.inf}
    err = np.asarray(err_m, float) - float(err_m[0])
    for kp in np.arange(0.25, 12.01, 0.25):
        for kd in np.arange(0.25, 8.01, 0.25):
            gm, pm = loop_margins(kp, kd, att_gain, att_tau_s, att_delay_s, drag_per_s)
            if gm < min_gain_margin or pm < min_phase_margin_deg:
                continue
            r = residual_with_loop(t_s, err, kp, kd, att_gain, att_tau_s, att_delay_s, drag_per_s)
            peak = float(np.abs(r[len(r) // 10:]).max())
            if peak < best["peak_m"]:
                best = {"peak_m": peak, "kp_per_s2": float(kp), "kd_per_s": float(kd), "gain_margin": gm,
                        "phase_margin_deg": pm, "wander_peak_m": float(np.abs(err[len(err) // 10:]).max())}
    return best


def hover_wander(truth, lpos, t0_boot_s: float, t1_boot_s: float):
    """(t [s], north error, east error [m]): PX4's local position minus SIH's truth over [t0, t1] of PX4's
    boot clock (the wander a position loop on the estimate has to follow), or None."""
    tr, lp = np.asarray(truth, float), np.asarray(lpos, float)
    if tr.ndim != 2 or lp.ndim != 2 or len(tr) < 50:
        return None
    w = (lp[:, 1] >= t0_boot_s) & (lp[:, 1] <= t1_boot_s)
    if w.sum() < 100:
        return None
    lat0 = tr[0, 1] * 1e-7
    north = np.radians((tr[:, 1] - tr[0, 1]) * 1e-7) * EARTH_RADIUS_M
    east = np.radians((tr[:, 2] - tr[0, 2]) * 1e-7) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    t = lp[w, 0]
    return t - t[0], lp[w, 2] - np.interp(t, tr[:, 0], north), lp[w, 3] - np.interp(t, tr[:, 0], east)


def attitude_response(rows, t0_s: float = 0.3, t1_s: float = 10.0) -> dict | None:
    """The flight's own attitude response: first order plus dead time from the controller's desired roll
    and pitch to the estimated ones (flight.csv rows over mission time [t0, t1] s), averaged over both."""
    from flightctl.identify import fit

    t = np.asarray([float(r["t_s"]) for r in rows])
    w = (t >= t0_s) & (t <= t1_s)
    if w.sum() < 200:
        return None
    fits = []
    for axis in ("roll", "pitch"):
        u = np.asarray([float(r[f"des_{axis}_rad"]) for r in rows])[w]
        y = np.asarray([float(r[f"est_{axis}_rad"]) for r in rows])[w]
        try:
            fits.append(fit.fit_fopdt(t[w], u, t[w], y, tau_bounds_s=(0.01, 1.0), delay_bounds_s=(0.0, 0.4)))
        except ValueError:
            return None
    return {k: float(np.mean([getattr(f, k) for f in fits])) for k in ("tau_s", "delay_s", "gain", "r2")}


def model_step(kp_per_s2: float, kd_per_s: float, att_gain: float, att_tau_s: float, att_delay_s: float,
               drag_per_s: float = 1.0, lead_s: float = 0.0, wander=None, smooth_s: float = 2.4,
               dt_s: float = 0.005, t_end_s: float = 10.0) -> tuple:
    """The paper's 1 m step through the loop of :func:`loop_margins`, with the reference's feed-forward
    (acceleration and drag) taken ``lead_s`` ahead, on an estimate that wanders by ``wander`` = (t [s], error
    [m]) or not at all: (5 % settling time [s] or None, overshoot [%]) of the estimate."""
    from flightctl.guidance.trajectory import smooth_step

    t = np.arange(0.0, t_end_s, dt_s)
    e = np.zeros_like(t) if wander is None else np.interp(t, wander[0], np.asarray(wander[1]) - wander[1][0])
    e_dot = np.gradient(e, dt_s)
    n_delay = int(round(att_delay_s / dt_s))
    hist = [0.0] * (n_delay + 1)
    x = v = a = 0.0
    est = np.empty_like(t)
    for i, ti in enumerate(t):
        s, ds, _ = smooth_step(ti, smooth_s)
        _, ds_ff, dds_ff = smooth_step(ti + lead_s, smooth_s)
        x_est, v_est = x + e[i], v + e_dot[i]
        est[i] = x_est
        hist.append(dds_ff + drag_per_s * ds_ff + kp_per_s2 * (s - x_est) + kd_per_s * (ds - v_est))
        a += dt_s / att_tau_s * (att_gain * hist[-1 - n_delay] - a)
        v += dt_s * (a - drag_per_s * v)
        x += dt_s * v
    out = np.flatnonzero(np.abs(est - 1.0) > 0.05)
    settle = None if out.size and out[-1] == len(t) - 1 else (float(t[out[-1] + 1]) if out.size else 0.0)
    return settle, float((est.max() - 1.0) * 100.0)


def best_step(wander, att_gain: float, att_tau_s: float, att_delay_s: float, drag_per_s: float = 1.0,
              min_gain_margin: float = 2.0, min_phase_margin_deg: float = 45.0) -> dict:
    """The PD loop (position gain kp, velocity gain kd, feed-forward lead; a grid) with at least the given
    margins that comes closest to the targets (5 % band by 3.0 s, overshoot <= 5 %) on the 1 m step of
    :func:`model_step` with this wander: the one with the smallest ``score`` = max(settle / 3 s,
    overshoot / 5 %) (<= 1: both targets met; a step that never settles scores inf)."""
    best = {"score": math.inf}
    for kp in np.arange(0.5, 8.01, 0.5):
        for kd in np.arange(1.0, 8.01, 0.5):
            gm, pm = loop_margins(kp, kd, att_gain, att_tau_s, att_delay_s, drag_per_s)
            if gm < min_gain_margin or pm < min_phase_margin_deg:
                continue
            for lead in (0.0, 0.1, 0.2, 0.25, 0.3, 0.4):
                settle, over = model_step(kp, kd, att_gain, att_tau_s, att_delay_s, drag_per_s, lead, wander)
                score = math.inf if settle is None else max(settle / 3.0, max(over, 0.0) / 5.0)
                if score < best["score"]:
                    best = {"score": score, "settle_s": settle, "overshoot_pct": over, "kp_per_s2": float(kp),
                            "kd_per_s": float(kd), "lead_s": lead, "gain_margin": gm, "phase_margin_deg": pm}
    return best


def truth_metrics(truth, lpos, rows, t1_s: float = 10.0) -> dict | None:
    """The targets' figures on SIH's true position instead of the companion's estimate: per axis ('north',
    'east', 'alt'), the 5 % settling time [s] (None: not settled by ``t1_s``) and the overshoot [%] of the
    vehicle's true displacement since the mission's start against the reference's step (the reference's
    change over [0, t1] of mission time, flight.csv rows). The truth (host-time rows of
    :class:`TruthRecorder`) is put on each row's PX4 boot time through LOCAL_POSITION_NED's arrival times."""
    from flightctl.metrics import overshoot_pct, settling_time_s

    tr, lp = np.asarray(truth, float), np.asarray(lpos, float)
    if tr.ndim != 2 or lp.ndim != 2 or len(tr) < 50 or len(lp) < 50:
        return None
    rows = [r for r in rows if r["t_autopilot_us"] and 0.0 <= float(r["t_s"]) <= t1_s]
    if len(rows) < 200:
        return None
    t = np.asarray([float(r["t_s"]) for r in rows])
    host = np.interp(np.asarray([int(r["t_autopilot_us"]) * 1e-6 for r in rows]), lp[:, 1], lp[:, 0])
    lat0 = tr[0, 1] * 1e-7
    north = np.radians((tr[:, 1] - tr[0, 1]) * 1e-7) * EARTH_RADIUS_M
    east = np.radians((tr[:, 2] - tr[0, 2]) * 1e-7) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    up = (tr[:, 3] - tr[0, 3]) * 1e-3
    out = {}
    for name, true_k, ref_col, sign in (("north", north, "ref_north_m", 1.0), ("east", east, "ref_east_m", 1.0),
                                        ("alt", up, "ref_down_m", -1.0)):
        y = np.interp(host, tr[:, 0], true_k)
        y = y - y[0]
        ref = sign * np.asarray([float(r[ref_col]) for r in rows])
        step = ref[-1] - ref[0]
        band = 0.05 * (abs(step) if step != 0.0 else 1.0)
        out[name] = {"settle_5pct_s": settling_time_s(t, y, step, band, t_step_s=0.0),
                     "overshoot_pct": overshoot_pct(y, 0.0, step)}
    return out


def wander_in_window(truth, lpos, rows, t0_s: float = 3.0, t1_s: float = 10.0) -> dict | None:
    """How far PX4's estimate moved against the vehicle between the mission's start and each moment of the
    targets' window: per axis ('north', 'east', 'alt'), ``max_m`` = max over mission time [t0, t1] of
    |w(t) - w(0)|, w = PX4's LOCAL_POSITION_NED minus SIH's truth [m] (flight.csv rows give the mission
    clock on PX4's boot clock).

    The bound it gives holds for any controller: the companion's error on its estimate and the vehicle's true
    error differ by exactly w(t) - w(0), so both can be inside a band of half-width b at t only if
    |w(t) - w(0)| <= 2 b; a controller that holds the estimate exactly leaves the vehicle off by |w(t) - w(0)|.
    """
    tr, lp = np.asarray(truth, float), np.asarray(lpos, float)
    if tr.ndim != 2 or lp.ndim != 2 or len(tr) < 50 or len(lp) < 50:
        return None
    rows = [r for r in rows if r["t_autopilot_us"] and 0.0 <= float(r["t_s"]) <= t1_s]
    if len(rows) < 200:
        return None
    t = np.asarray([float(r["t_s"]) for r in rows])
    boot = np.asarray([int(r["t_autopilot_us"]) * 1e-6 for r in rows])
    lat0 = tr[0, 1] * 1e-7
    north = np.radians((tr[:, 1] - tr[0, 1]) * 1e-7) * EARTH_RADIUS_M
    east = np.radians((tr[:, 2] - tr[0, 2]) * 1e-7) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    up = (tr[:, 3] - tr[0, 3]) * 1e-3
    w = t >= t0_s
    out = {}
    for name, true_k, est_k in (("north", north, lp[:, 2]), ("east", east, lp[:, 3]), ("alt", up, -lp[:, 4])):
        err = est_k - np.interp(lp[:, 0], tr[:, 0], true_k)       # on LOCAL_POSITION_NED's own rows
        e = np.interp(boot, lp[:, 1], err)
        out[name] = {"max_m": float(np.abs(e[w] - e[0]).max())}
    return out


def bound_main(dirs) -> int:
    """Print, per kept flight directory, the wander in the targets' window (:func:`wander_in_window`), the
    targets' figures on the estimate (the flight's summary) and on SIH's truth (:func:`truth_metrics`)."""
    import csv
    import json
    from pathlib import Path

    print("| flight | PX4 estimate's move against the vehicle, max over 3-10 s, N / E / alt [m] | on the estimate: "
          "5 % settle N / E / alt [s]; overshoot [%] | on SIH's truth: 5 % settle N / E / alt [s]; overshoot [%] |"
          "\n|---|---|---|---|")
    fmt = lambda v: "n.s." if v is None else f"{v:.2f}"  # noqa: E731
    counts = {"n": 0, "within_10cm": 0, "within_5cm": 0}
    for d in map(Path, dirs):
        z = np.load(d / "truth.npz")
        rows = list(csv.DictReader(open(d / "flight" / "flight.csv")))
        s = json.loads((d / "s.json").read_text())
        wb, tm = wander_in_window(z["truth"], z["lpos"], rows), truth_metrics(z["truth"], z["lpos"], rows)
        if wb is None or tm is None:
            print(f"| {d} | n/a | | |")
            continue
        worst = max(wb["north"]["max_m"], wb["east"]["max_m"])
        counts["n"] += 1
        counts["within_10cm"] += worst <= 0.10
        counts["within_5cm"] += worst <= 0.05
        st, ov = s.get("settle_5pct_s") or {}, s.get("overshoot_pct") or {}
        axes = ("north", "east", "alt")
        print(f"| {d} | " + " / ".join(f"{wb[a]['max_m']:.2f}" for a in axes) + " | "
              + " / ".join(fmt(st.get(a)) for a in axes) + "; "
              + " / ".join(f"{ov.get(a, float('nan')):.1f}" for a in axes)
              + " | " + " / ".join(fmt(tm[a]["settle_5pct_s"]) for a in axes) + "; "
              + " / ".join(f"{tm[a]['overshoot_pct']:.1f}" for a in axes) + " |")
    print(f"\n{counts['n']} flights: north and east wander within 10 cm (both the estimate and the truth can be "
          f"inside the 5 cm band) in {counts['within_10cm']}; within 5 cm (holding the estimate also holds the "
          f"vehicle) in {counts['within_5cm']}")
    return 0


def main(argv=None) -> int:
    """``python -m tests.firmware.px4_truth FLIGHT_DIR [--tau S --delay S --gain G]``: the 1 m step of the
    linear model (:func:`model_step`) for flightctl's PX4 north/east gains and for a few others, without
    wander and with the north and east wander recorded in a ``px4_series --truth --keep`` flight directory
    (``DIR/<output>-<n>``), on PX4's identified attitude response (the defaults, docs/real-drone.md §9)."""
    import argparse
    import csv
    from pathlib import Path

    ap = argparse.ArgumentParser(description=main.__doc__.split("\n\n")[0])
    ap.add_argument("flight_dir", type=Path, nargs="+")
    ap.add_argument("--tau", type=float, default=0.153)
    ap.add_argument("--delay", type=float, default=0.095)
    ap.add_argument("--gain", type=float, default=1.0)
    ap.add_argument("--search", action="store_true", help="also search the loops (a grid) for the best one per axis")
    ap.add_argument("--bound", action="store_true",
                    help="for each flight directory: the wander in the targets' window and the targets on the truth")
    a = ap.parse_args(argv)
    if a.bound:
        return bound_main(a.flight_dir)
    a.flight_dir = a.flight_dir[0]
    z = np.load(a.flight_dir / "truth.npz")
    rows = [r for r in csv.DictReader(open(a.flight_dir / "flight" / "flight.csv")) if r["t_autopilot_us"]]
    boot = [int(r["t_autopilot_us"]) * 1e-6 for r in rows if 0.0 <= float(r["t_s"]) <= 10.0]
    w = hover_wander(z["truth"], z["lpos"], boot[0], boot[-1])
    print("| kp [1/s^2] | kd [1/s] | lead [s] | gain margin | phase margin [deg] | no wander: settle [s] / overshoot [%] "
          "| north wander | east wander |\n|---|---|---|---|---|---|---|---|")
    fmt = lambda r: f"{'n.s.' if r[0] is None else format(r[0], '.2f')} / {r[1]:.1f}"  # noqa: E731
    for kp, kd, lead in ((3.0, 3.0, 0.0), (3.0, 3.0, 0.25), (3.0, 4.0, 0.25), (2.0, 4.0, 0.25), (1.0, 5.0, 0.25)):
        gm, pm = loop_margins(kp, kd, a.gain, a.tau, a.delay, 1.0)
        cells = [fmt(model_step(kp, kd, a.gain, a.tau, a.delay, lead_s=lead, wander=ww))
                 for ww in (None, (w[0], w[1]), (w[0], w[2]))]
        print(f"| {kp:g} | {kd:g} | {lead:g} | {gm:.1f} | {pm:.0f} | " + " | ".join(cells) + " |")
    if a.search:
        for k, axis in enumerate(("north", "east")):
            b = best_step((w[0], w[1 + k]), a.gain, a.tau, a.delay)
            print(f"best loop with 6 dB / 45 deg on the {axis} wander: " + (
                "none settles" if not math.isfinite(b["score"]) else
                f"kp {b['kp_per_s2']:g}, kd {b['kd_per_s']:g}, lead {b['lead_s']:g} s: settle {b['settle_s']:.2f} s, "
                f"overshoot {b['overshoot_pct']:.1f} % ({'meets' if b['score'] <= 1.0 else 'misses'} the targets)"))
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())


#: PX4 parameters of the "external position" scenario (:class:`MocapTruthRecorder`), set at boot as PX4_PARAM_*
#: variables: EKF2 fuses the external vision position (horizontal and vertical, EKF2_EV_CTRL 3) with 2 cm noise
#: (EKF2_EVP_NOISE, taken over the message's covariance: EKF2_EV_NOISE_MD 1) and 20 ms delay (the truth's age on
#: arrival). PX4 needs its GPS to become ready, so :data:`MOCAP_PX4_RUNTIME` turns the GPS off (EKF2_GPS_CTRL 0)
#: and makes the vision the height reference (EKF2_HGT_REF 3) once the vision stream runs.
MOCAP_PX4_PARAMS = {"EKF2_EV_CTRL": "3", "EKF2_EVP_NOISE": "0.02", "EKF2_EV_NOISE_MD": "1", "EKF2_EV_DELAY": "20"}
MOCAP_PX4_RUNTIME = {"EKF2_GPS_CTRL": 0, "EKF2_HGT_REF": 3}


class MocapTruthRecorder(TruthRecorder):
    """:class:`TruthRecorder` that also sends SIH's truth back to PX4 as VISION_POSITION_ESTIMATE (local NED
    from the first truth sample, the true attitude; stamped 0: PX4 takes its arrival time), as a motion-capture
    system would, on the same ground-station link. A labelled test scenario ("external position"), not
    SIH's default: PX4 must run with :data:`MOCAP_PX4_PARAMS`."""

    def __init__(self, instance: int) -> None:
        super().__init__(instance)
        self.params: dict = {}    # PX4's PARAM_VALUE answers to the runtime settings (INT32 values)

    def _run(self) -> None:
        from pymavlink import mavutil

        c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{18570 + self.instance}", source_system=250,
                                       source_component=197)
        last_hb = last_req = 0.0
        origin, sent = None, 0
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if now - last_hb > 0.5:
                    c.mav.heartbeat_send(6, 8, 0, 0, 4)
                    last_hb = now
                if now - last_req > 3.0:
                    for msg_id in (115, 32):
                        c.mav.command_long_send(1 + self.instance, 1, 511, 0, msg_id, 20_000, 0, 0, 0, 0, 0)
                    last_req = now
                m = c.recv_match(type=["HIL_STATE_QUATERNION", "LOCAL_POSITION_NED", "PARAM_VALUE"], blocking=True,
                                 timeout=0.2)
                if m is None:
                    continue
                if m.get_type() == "PARAM_VALUE":
                    self.params[m.param_id] = struct.unpack("<i", struct.pack("<f", m.param_value))[0]
                    continue
                if m.get_type() == "LOCAL_POSITION_NED":
                    self.lpos.append((now, m.time_boot_ms * 1e-3, m.x, m.y, m.z, m.vx, m.vy, m.vz))
                    continue
                self.truth.append((now, m.lat, m.lon, m.alt))
                if origin is None:
                    origin = (m.lat, m.lon, m.alt)
                n = math.radians((m.lat - origin[0]) * 1e-7) * EARTH_RADIUS_M
                e = math.radians((m.lon - origin[1]) * 1e-7) * EARTH_RADIUS_M * math.cos(math.radians(origin[0] * 1e-7))
                d = -(m.alt - origin[2]) * 1e-3
                w, x, y, z = m.attitude_quaternion
                roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
                pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
                yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
                c.mav.vision_position_estimate_send(0, n, e, d, roll, pitch, yaw)
                sent += 1
                if sent % 50 == 0 and sent <= 500:        # from 1 s of vision on, every second for 10 s
                    for name, value in MOCAP_PX4_RUNTIME.items():   # INT32, in PX4's bytewise encoding
                        c.mav.param_set_send(1 + self.instance, 1, name.encode(),
                                             struct.unpack("<f", struct.pack("<i", value))[0], 6)
        finally:
            c.close()
