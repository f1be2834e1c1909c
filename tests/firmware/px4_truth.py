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
import threading
import time

import numpy as np

EARTH_RADIUS_M = 6371000.0


class TruthRecorder:
    """Record SIH's truth and PX4's local position on PX4 instance ``instance``'s GCS link (a thread)."""

    def __init__(self, instance: int) -> None:
        self.instance = instance
        self.truth: list = []     # (host s, lat 1e-7 deg, lon 1e-7 deg, alt mm)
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
        from pymavlink import mavutil

        c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{18570 + self.instance}", source_system=250,
                                       source_component=190)
        last_hb = last_req = 0.0
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if now - last_hb > 0.5:
                    c.mav.heartbeat_send(6, 8, 0, 0, 4)         # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
                    last_hb = now
                if now - last_req > 3.0:                         # (PX4's system id is 1 + instance)
                    for msg_id in (115, 32):
                        c.mav.command_long_send(1 + self.instance, 1, 511, 0, msg_id, 20_000, 0, 0, 0, 0, 0)
                    last_req = now
                m = c.recv_match(type=["HIL_STATE_QUATERNION", "LOCAL_POSITION_NED"], blocking=True, timeout=0.2)
                if m is None:
                    continue
                if m.get_type() == "HIL_STATE_QUATERNION":
                    self.truth.append((time.monotonic(), m.lat, m.lon, m.alt))
                else:
                    self.lpos.append((time.monotonic(), m.time_boot_ms * 1e-3, m.x, m.y, m.z, m.vx, m.vy, m.vz))
        finally:
            c.close()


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
