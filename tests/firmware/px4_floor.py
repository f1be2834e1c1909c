"""The horizontal estimation floor on PX4 SIH: how well *any* companion can know the vehicle's true displacement
from the signals PX4 SIH gives it, and so how often the 5 % band (5 cm on the 1 m step) can hold on the truth
(docs/real-drone.md, Real PX4, "A bound for any estimator"):

    python -m tests.firmware.px4_floor [--tlog FLIGHT.tlog]

The model is the most favourable one: one horizontal axis; the attitude known exactly (so the accelerometer,
rotated, gives the true acceleration plus its white noise, and nothing else is unknown: no bias, no drag or
thrust error); the GPS fix's position and velocity errors white, at the rates SIH makes them; the vehicle still
on the pad for ``pad_s`` before the mission (its velocity known to be zero there) and the mission's origin
the true start. For that linear-Gaussian model the Kalman filter is the best estimator there is, and a
controller that holds the estimate exactly on the reference leaves the vehicle off it by exactly the filter's
error. So the fraction of flights whose displacement error stays inside the band over the targets' window
is an upper bound for every estimator and controller a companion can fly. ``--tlog`` measures the
accelerometer's noise from a flight's HIGHRES_IMU on the pad (disarmed).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

#: SIH's simulated GPS fix (this PX4 build's sensor_gps_sim, measured on the pad: python -m tests.firmware.px4_gps):
#: white position error north / east [m] and velocity error [m/s], at 8 Hz
GPS_POS_STD_M = {"north": 0.196, "east": 0.134}
GPS_VEL_STD_M_S = {"north": 0.057, "east": 0.072}
GPS_HZ = 8.0


def displacement_floor(acc_std_m_s2: float, imu_hz: float, gps_pos_std_m: float, gps_vel_std_m_s: float | None,
                       gps_hz: float = GPS_HZ, pad_s: float = 8.0, t_end_s: float = 10.0, band_m: float = 0.05,
                       window_s: tuple = (3.0, 10.0), n_mc: int = 2000, seed: int = 1) -> dict:
    """The best-possible error of the vehicle's displacement since the mission's start, one horizontal axis.

    Parameters
    ----------
    acc_std_m_s2 : the accelerometer's white noise per sample [m/s^2], at ``imu_hz`` [Hz] (the only process
        noise: the acceleration is otherwise known).
    gps_pos_std_m, gps_vel_std_m_s : the fix's white position [m] and velocity [m/s] errors (None: no velocity),
        at ``gps_hz`` [Hz].
    pad_s : time on the pad before the mission, vehicle still and known to be [s].
    t_end_s : mission time simulated [s]; band_m : the band's half width [m]; window_s : (t0, t1) [s] of
        mission time over which the error must stay in the band.
    n_mc, seed : Monte Carlo runs of the filter's error, and their seed.

    Returns
    -------
    dict
        ``t_s`` (each accelerometer sample's mission time from 0), ``std_m`` (the filter's standard deviation of
        the displacement error then, exact), ``p_in_band`` (fraction of the Monte Carlo runs whose filtered
        displacement error stayed within ``band_m`` over the whole window) and ``p_in_band_smoothed`` (the same
        for the smoother's error, the best estimate from the whole flight's data, future included: an upper
        bound for any estimator and controller, causal or not, by Anderson's inequality, since the truth given
        all the data is Gaussian about that estimate and the band is a symmetric convex set of paths).
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / imu_hz
    k_gps = max(1, int(round(imu_hz / gps_hz)))
    # state [position, velocity, start position]; the displacement is position - start
    f = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    g = np.array([0.5 * dt * dt, dt, 0.0])
    q = np.outer(g, g) * acc_std_m_s2 ** 2
    # on the pad: the vehicle is at its start (position == start, velocity exactly 0), prior wide
    p = np.full((3, 3), 100.0)
    p[1, :] = p[:, 1] = 0.0
    err = np.zeros((n_mc, 3))              # the filter's error (estimate - truth), one row per run
    err[:, 0] = err[:, 2] = rng.normal(0.0, 10.0, n_mc)
    meas = [(np.array([1.0, 0.0, 0.0]), gps_pos_std_m)]
    if gps_vel_std_m_s is not None:
        meas.append((np.array([0.0, 1.0, 0.0]), gps_vel_std_m_s))
    n_pad = int(round(pad_s * imu_hz))
    n_fly = int(round(t_end_s * imu_hz))
    k0 = int(math.ceil(window_s[0] * imu_hz - 1e-9))
    in_band = np.ones(n_mc, bool)
    t_out, std_out = [], []
    # kept from the window's start on, for the smoother: filter and prediction errors and covariances
    kept_e, kept_ep, kept_p, kept_pp = [], [], [], []
    for step in range(-n_pad, n_fly + 1):
        t = step * dt
        if step > 0:                      # flying: the accelerometer's noise enters the error
            p = f @ p @ f.T + q
            err = err @ f.T - np.outer(rng.normal(0.0, acc_std_m_s2, n_mc), g)
            if step > k0:
                kept_ep.append(err.copy())
                kept_pp.append(p.copy())
        if step % k_gps == 0:
            for h, s in meas:
                if step <= 0 and h[1] == 1.0:
                    continue              # on the pad the velocity is known: the fix's adds nothing
                ph = p @ h
                k = ph / (h @ ph + s * s)
                innov = -(err @ h) + rng.normal(0.0, s, n_mc)
                err = err + np.outer(innov, k)
                p = p - np.outer(k, ph)
                p = 0.5 * (p + p.T)
        if step >= 0:
            t_out.append(t)
            std_out.append(math.sqrt(max(0.0, p[0, 0] + p[2, 2] - 2.0 * p[0, 2])))
        if window_s[0] <= t <= window_s[1]:
            in_band &= np.abs(err[:, 0] - err[:, 2]) <= band_m
        if step >= k0:
            kept_e.append(err.copy())
            kept_p.append(p.copy())
    # Rauch-Tung-Striebel, backwards over the window: the error of the best estimate from the whole flight's data
    n_w = int(math.floor(window_s[1] * imu_hz + 1e-9)) - k0
    es = kept_e[-1]
    smooth_in = np.abs(es[:, 0] - es[:, 2]) <= band_m if (len(kept_e) - 1) <= n_w else np.ones(n_mc, bool)
    for i in range(len(kept_e) - 2, -1, -1):
        c = kept_p[i] @ f.T @ np.linalg.pinv(kept_pp[i])
        es = kept_e[i] + (es - kept_ep[i]) @ c.T
        if i <= n_w:
            smooth_in &= np.abs(es[:, 0] - es[:, 2]) <= band_m
    return {"t_s": t_out, "std_m": std_out, "p_in_band": float(in_band.mean()),
            "p_in_band_smoothed": float(smooth_in.mean())}


def pad_accel_noise(tlog_path: str) -> tuple:
    """(std per body axis x, y, z [m/s^2], rate [Hz], samples) of HIGHRES_IMU's accelerometer while PX4 reports
    disarmed (the vehicle still on the pad), from a flight's .tlog."""
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(tlog_path)
    rows, t_us, armed = [], [], None
    while True:
        msg = m.recv_match(type=["HIGHRES_IMU", "HEARTBEAT"])
        if msg is None:
            break
        if msg.get_type() == "HEARTBEAT":
            if msg.get_srcComponent() == 1 and msg.type != 6:
                armed = bool(msg.base_mode & 128)
        elif armed is False:
            rows.append((msg.xacc, msg.yacc, msg.zacc))
            t_us.append(msg.time_usec)
    a = np.asarray(rows, float)
    if len(a) < 50:
        raise ValueError(f"{tlog_path}: only {len(a)} HIGHRES_IMU samples on the pad")
    return tuple(a.std(axis=0)), 1e6 / float(np.median(np.diff(t_us))), len(a)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tlog", default=None, help="measure the accelerometer's noise on the pad from this .tlog")
    ap.add_argument("--imu-hz", type=float, default=125.0, help="HIGHRES_IMU's rate as delivered [Hz]")
    ap.add_argument("--runs", type=int, default=2000)
    a = ap.parse_args(argv)
    levels = [0.19, 0.10, 0.05]
    imu_hz = a.imu_hz
    if a.tlog:
        std, imu_hz, n = pad_accel_noise(a.tlog)
        print(f"{a.tlog}: accelerometer on the pad, {n} samples at {imu_hz:.0f} Hz: std x / y / z "
              f"{std[0]:.3f} / {std[1]:.3f} / {std[2]:.3f} m/s^2")
        levels = [min(std[0], std[1])] + levels[1:]
    print("| accelerometer noise [m/s^2] | pad [s] | north: filter's std at 3 / 5 / 10 s [cm]; P(in the 5 cm band over "
          "3-10 s), filter (smoother) | east: the same | both axes, one flight (smoother) | five flights in a row "
          "|\n|---|---|---|---|---|---|")
    for acc in levels:
        for pad in (8.0, 60.0):
            cells, p_both = [], 1.0
            for axis in ("north", "east"):
                r = displacement_floor(acc, imu_hz, GPS_POS_STD_M[axis], GPS_VEL_STD_M_S[axis], pad_s=pad,
                                       n_mc=a.runs)
                sd = [r["std_m"][int(np.argmin(np.abs(np.asarray(r["t_s"]) - t)))] * 100 for t in (3.0, 5.0, 10.0)]
                cells.append(f"{sd[0]:.1f} / {sd[1]:.1f} / {sd[2]:.1f}; {r['p_in_band']:.2f} "
                             f"(smoothed {r['p_in_band_smoothed']:.2f})")
                p_both *= r["p_in_band_smoothed"]
            print(f"| {acc:.3f} | {pad:g} | {cells[0]} | {cells[1]} | {p_both:.3f} | {p_both ** 5:.1e} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
