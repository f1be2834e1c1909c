"""Where PX4 SIH's position wander comes from: the simulated GPS fix against SIH's truth, and PX4's EKF2
estimate against both, with the vehicle still on the pad (docs/real-drone.md, "Real PX4", the wander).

    FLIGHTCTL_FIRMWARE_DIR=/path/to/firmware python -m tests.firmware.px4_gps --seconds 60

It starts one PX4 SIH (tests/firmware/harness.py), waits ``--settle`` s, then records on PX4's ground-station
link for ``--seconds``: HIL_STATE_QUATERNION (SIH's true position), GPS_RAW_INT (the simulated receiver's fix
and velocity, as EKF2 gets them, 8 Hz) and LOCAL_POSITION_NED (EKF2's estimate). It prints, per axis (north,
east): the GPS fix's error (its standard deviation, the correlation of one fix's error with the next: about 0
for white noise, near 1 for a receiver's slow drift), the GPS velocity's error, and EKF2's error (standard
deviation, peak to peak, largest change over 0.5 s, correlation time). Real time: run it alone, not niced.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import threading
import time

import numpy as np

from tests.firmware.px4_truth import EARTH_RADIUS_M


class GpsRecorder:
    """Truth, GPS_RAW_INT and LOCAL_POSITION_NED on PX4 instance ``instance``'s GCS link (a thread)."""

    def __init__(self, instance: int) -> None:
        self.instance = instance
        self.truth: list = []   # (host s, lat 1e-7 deg, lon 1e-7 deg, alt mm)
        self.gps: list = []     # (host s, time_usec, lat 1e-7 deg, lon 1e-7 deg, vel [cm/s], cog [cdeg], eph)
        self.lpos: list = []    # (host s, time_boot s, x, y [m], vx, vy [m/s], z [m])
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

        for m in px4_gcs_messages(self.instance, {115: 20_000, 32: 20_000, 24: 50_000},
                                  ["HIL_STATE_QUATERNION", "LOCAL_POSITION_NED", "GPS_RAW_INT"], self._stop.is_set):
            now = time.monotonic()
            t = m.get_type()
            if t == "HIL_STATE_QUATERNION":
                self.truth.append((now, m.lat, m.lon, m.alt))
            elif t == "GPS_RAW_INT":
                self.gps.append((now, m.time_usec, m.lat, m.lon, m.vel, m.cog, m.eph))
            else:
                self.lpos.append((now, m.time_boot_ms * 1e-3, m.x, m.y, m.vx, m.vy, m.z))


def _ne(lat, lon, lat0, lon0):
    """North, east [m] of (lat, lon) [1e-7 deg] from (lat0, lon0)."""
    n = np.radians((np.asarray(lat, float) - lat0) * 1e-7) * EARTH_RADIUS_M
    e = np.radians((np.asarray(lon, float) - lon0) * 1e-7) * EARTH_RADIUS_M * math.cos(math.radians(lat0 * 1e-7))
    return n, e


def lag1(x) -> float:
    """Correlation of consecutive samples of ``x`` (mean removed) [-]."""
    x = np.asarray(x, float) - np.mean(x)
    return float(np.dot(x[:-1], x[1:]) / np.dot(x, x))


def correlation_time(t_s, x) -> float:
    """Time [s] at which the autocorrelation of ``x`` (uniformly resampled at 50 Hz) first falls below 1/e."""
    t = np.arange(t_s[0], t_s[-1], 0.02)
    y = np.interp(t, t_s, x)
    y = y - y.mean()
    ac = np.correlate(y, y, mode="full")[len(y) - 1:]
    ac = ac / ac[0]
    below = np.flatnonzero(ac < 1.0 / math.e)
    return float(below[0] * 0.02) if below.size else math.inf


def window_moves(t_s, err_m, t0_s: float = 3.0, t1_s: float = 10.0, step_s: float = 0.5):
    """For windows starting every ``step_s`` along the record: max over [t0, t1] after the window's start of
    |err(t) - err(start)| [m] (how far the estimate moved against the vehicle in a mission's targets' window)."""
    t_s, err_m = np.asarray(t_s, float), np.asarray(err_m, float)
    out = []
    for start in np.arange(t_s[0], t_s[-1] - t1_s, step_s):
        w = (t_s >= start + t0_s) & (t_s <= start + t1_s)
        out.append(float(np.abs(err_m[w] - np.interp(start, t_s, err_m)).max()))
    return np.asarray(out)


def analyse(rec: GpsRecorder) -> dict:
    """Per axis ('north', 'east'): the GPS fix's and EKF2's error against SIH's truth (see the module doc)."""
    tr, lp = np.asarray(rec.truth, float), np.asarray(rec.lpos, float)
    gps = np.asarray(rec.gps, float)
    # one row per fix: the stream repeats the newest fix, and time_usec is 0 in SIH (no UTC time)
    new = np.r_[True, np.any(np.diff(gps[:, 2:6], axis=0) != 0, axis=1)]
    gps = gps[new]
    lat0, lon0 = tr[0, 1], tr[0, 2]
    tn, te = _ne(tr[:, 1], tr[:, 2], lat0, lon0)
    gn, ge = _ne(gps[:, 2], gps[:, 3], lat0, lon0)
    cog = np.radians(gps[:, 5] * 1e-2)
    gvn, gve = gps[:, 4] * 1e-2 * np.cos(cog), gps[:, 4] * 1e-2 * np.sin(cog)
    out = {"fixes": int(len(gps)), "fix_rate_hz": float((len(gps) - 1) / (gps[-1, 0] - gps[0, 0])),
           "eph_m": float(np.median(gps[:, 6]) * 1e-2), "seconds": float(lp[-1, 0] - lp[0, 0])}
    for name, true_k, gps_k, gv_k, lp_k, lv_k in (("north", tn, gn, gvn, 2, 4), ("east", te, ge, gve, 3, 5)):
        g_err = gps_k - np.interp(gps[:, 0], tr[:, 0], true_k)
        e_err = lp[:, lp_k] - np.interp(lp[:, 0], tr[:, 0], true_k)
        blocks = e_err[: len(e_err) // 25 * 25].reshape(-1, 25).mean(axis=1)
        out[name] = {"gps_error_std_m": float(g_err.std()), "gps_error_mean_m": float(g_err.mean()),
                     "gps_error_lag1": lag1(g_err), "gps_vel_error_std_m_s": float(np.std(gv_k)),
                     "gps_vel_error_lag1": lag1(gv_k),
                     "ekf_error_std_m": float(e_err.std()), "ekf_error_p2p_m": float(np.ptp(e_err)),
                     "ekf_error_rate_max_m_s": float(np.abs(np.diff(blocks)).max() / 0.5),
                     "ekf_error_corr_time_s": correlation_time(lp[:, 0], e_err),
                     "ekf_vel_error_std_m_s": float(np.std(lp[:, lv_k]))}
    # the same wander as a mission's targets' window sees it (3-10 s after a start), N and E together, and alt
    err = {}
    for name, true_k, k in (("north", tn, 2), ("east", te, 3)):
        err[name] = lp[:, k] - np.interp(lp[:, 0], tr[:, 0], true_k)
    up = (tr[:, 3] - tr[0, 3]) * 1e-3
    err["alt"] = -lp[:, 6] - np.interp(lp[:, 0], tr[:, 0], up)
    ne = np.maximum(window_moves(lp[:, 0], err["north"]), window_moves(lp[:, 0], err["east"]))
    alt = window_moves(lp[:, 0], err["alt"])
    out["windows"] = {"n": int(len(ne)), "ne_max_m": [float(ne.min()), float(np.median(ne)), float(ne.max())],
                      "ne_within_5cm": float(np.mean(ne <= 0.05)), "ne_within_10cm": float(np.mean(ne <= 0.10)),
                      "alt_max_m": [float(alt.min()), float(np.median(alt)), float(alt.max())],
                      "alt_within_10cm": float(np.mean(alt <= 0.10))}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--settle", type=float, default=8.0, help="wait after 'Ready for takeoff' [s]")
    ap.add_argument("--save", default=None, help="also write the records to this .npz")
    a = ap.parse_args(argv)
    from tests.firmware import harness

    build = harness.find_px4()
    if build is None:
        print(harness.missing_reason("px4"), file=sys.stderr)
        return 2
    fw = harness.start_px4(build)
    try:
        time.sleep(a.settle)
        with GpsRecorder(fw.instance) as rec:
            time.sleep(a.seconds)
    finally:
        fw.stop()
    if len(rec.gps) < 20 or len(rec.truth) < 100 or len(rec.lpos) < 100:
        print(f"too few messages: {len(rec.gps)} GPS_RAW_INT, {len(rec.truth)} truth, {len(rec.lpos)} local",
              file=sys.stderr)
        return 1
    if a.save:
        np.savez_compressed(a.save, truth=np.asarray(rec.truth, float), gps=np.asarray(rec.gps, float),
                            lpos=np.asarray(rec.lpos, float))
    r = analyse(rec)
    print(f"load average {os.getloadavg()[0]:.1f}; {r['seconds']:.0f} s on the pad; {r['fixes']} GPS fixes at "
          f"{r['fix_rate_hz']:.1f} Hz, eph {r['eph_m']:.2f} m")
    print("| axis | GPS fix error std [m] (mean) | GPS fix error, lag-1 correlation | GPS velocity error std [m/s] "
          "(lag-1) | EKF2 error std / peak to peak [m] | EKF2 error, largest change over 0.5 s [m/s] | EKF2 "
          "error correlation time [s] | EKF2 velocity error std [m/s] |\n|---|---|---|---|---|---|---|---|")
    for ax in ("north", "east"):
        x = r[ax]
        print(f"| {ax} | {x['gps_error_std_m']:.3f} ({x['gps_error_mean_m']:+.3f}) | {x['gps_error_lag1']:.2f} | "
              f"{x['gps_vel_error_std_m_s']:.3f} ({x['gps_vel_error_lag1']:.2f}) | {x['ekf_error_std_m']:.3f} / "
              f"{x['ekf_error_p2p_m']:.3f} | {x['ekf_error_rate_max_m_s']:.3f} | {x['ekf_error_corr_time_s']:.2f} | "
              f"{x['ekf_vel_error_std_m_s']:.3f} |")
    w = r["windows"]
    print(f"{w['n']} windows (a start every 0.5 s): the estimate's move against the still vehicle over 3-10 s after "
          f"the start, the larger of N and E: min / median / max {' / '.join(f'{v:.3f}' for v in w['ne_max_m'])} m; "
          f"within 5 cm in {w['ne_within_5cm']:.0%}, within 10 cm in {w['ne_within_10cm']:.0%}; altitude: "
          f"{' / '.join(f'{v:.3f}' for v in w['alt_max_m'])} m, within 10 cm in {w['alt_within_10cm']:.0%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
