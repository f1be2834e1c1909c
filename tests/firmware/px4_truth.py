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
        self.lpos: list = []      # (host s, time_boot s, x, y, z [m, NED])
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
                    self.lpos.append((time.monotonic(), m.time_boot_ms * 1e-3, m.x, m.y, m.z))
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
        ``noise_std_m`` (the estimate minus its own 0.5 s moving mean: its high-frequency noise); None with
        fewer than 2 s of both.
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
    return out
