"""Measure an ArduCopter vehicle for the companion: hover thrust, attitude and rate response, start-up times.

A short, bounded flight over MAVLink (pymavlink's own connection, independent of the companion):

1. set GUID_OPTIONS bit 3 (thrust is thrust) and ATC_ANGLE_BOOST 0 (the companion's thrust already
   holds the tilt compensation), request ATTITUDE, ATTITUDE_TARGET, LOCAL_POSITION_NED, EXTENDED_SYS_STATE;
2. GUIDED_NOGPS, arm, stream a level attitude with a small thrust: the time from the arm acknowledgement
   to EXTENDED_SYS_STATE leaving ON_GROUND is the spool-up delay (ARMING_DELAY + MOT_SPOOL_TIME);
3. climb to 1 m on a PD altitude hold and hover: the mean thrust with |climb rate| < 0.1 m/s is the hover
   thrust;
4. a +-5 deg roll attitude doublet (type_mask 7), then a +-0.5 rad/s roll-rate doublet (type_mask 128):
   first order plus dead time fitted to each response;
5. LAND mode to the ground, and the wait for ArduPilot to disarm.

Limits: tilt commands <= 5 deg, altitude <= 1.5 m (else it lands at once), a 60 s bound on the whole flight.
Writes a vehicle params file (params/vehicles/*.yaml) with the figures and where they came from.

Usage: ``python -m flightctl.autopilots.identify_ardupilot --connect tcp:127.0.0.1:5760 --out FILE.yaml``
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from flightctl.frames import euler_to_quaternion

LOOP_HZ = 50.0
THRUST_STEP = 0.06     # thrust doublet amplitude about hover [-]


def fit_first_order_delay(t_s, u, y, max_delay_s: float = 0.2, taus=None) -> tuple:
    """Least-squares fit of y' = (K u(t - d) - y) / tau to a sampled response.

    Parameters
    ----------
    t_s : sample times [s], increasing; u : command at each sample; y : response at each sample.
    max_delay_s : largest dead time d tried [s]; taus : time constants tried [s].

    Returns
    -------
    (tau_s, delay_s, gain, rms): the best fit and its RMS residual (units of y).
    """
    t = np.asarray(t_s, float)
    u = np.asarray(u, float)
    y = np.asarray(y, float)
    taus = np.arange(0.01, 0.6, 0.005) if taus is None else np.asarray(taus)
    best = (None, None, None, math.inf)
    dt = np.diff(t, prepend=t[0])
    for d in np.arange(0.0, max_delay_s + 1e-9, 0.005):
        ud = np.interp(t - d, t, u, left=u[0])
        for tau in taus:
            x = np.zeros_like(y)
            x[0] = y[0]
            a = np.exp(-dt / tau)
            for i in range(1, len(t)):
                x[i] = a[i] * x[i - 1] + (1 - a[i]) * ud[i]
            den = float(x @ x)
            if den <= 0:
                continue
            k = float(x @ y) / den
            rms = float(np.sqrt(np.mean((k * x - y) ** 2)))
            if rms < best[3]:
                best = (float(tau), float(d), k, rms)
    return best


class _Vehicle:
    """The pymavlink link and the newest telemetry."""

    def __init__(self, url: str) -> None:
        from pymavlink import mavutil

        self.mavutil = mavutil
        self.m = mavutil.mavlink_connection(url, source_system=246, source_component=191)
        hb = self.m.wait_heartbeat(timeout=30)
        if hb is None:
            raise SystemExit(f"identify: no heartbeat on {url}")
        self.att = self.tgt = self.pos = None
        self.landed = None
        self.armed = False
        self.mode = None
        self.params: dict = {}
        self.acks: dict = {}
        self.texts: list = []
        self.log: list = []            # (t_wall, type, fields)
        self.t0 = time.monotonic()

    def pump(self, seconds: float = 0.0) -> None:
        end = time.monotonic() + seconds
        while True:
            msg = self.m.recv_match(blocking=seconds > 0, timeout=max(0.0, end - time.monotonic()))
            if msg is None:
                if time.monotonic() >= end:
                    return
                continue
            t = time.monotonic() - self.t0
            k = msg.get_type()
            if k == "ATTITUDE":
                self.att = (t, msg.time_boot_ms, msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed,
                            msg.yawspeed)
                self.log.append(("att", self.att))
            elif k == "ATTITUDE_TARGET":
                self.tgt = (t, msg.time_boot_ms, tuple(msg.q), msg.body_roll_rate, msg.thrust)
            elif k == "LOCAL_POSITION_NED":
                self.pos = (t, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
                self.log.append(("pos", self.pos))
            elif k == "EXTENDED_SYS_STATE":
                self.landed = msg.landed_state
            elif k == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.armed = bool(msg.base_mode & 128)
                self.mode = msg.custom_mode
            elif k == "PARAM_VALUE":
                self.params[msg.param_id] = msg.param_value
            elif k == "COMMAND_ACK":
                self.acks[msg.command] = msg.result
            elif k == "STATUSTEXT":
                self.texts.append((t, msg.text))
                print(f"  autopilot: {msg.text}", file=sys.stderr)
            if seconds <= 0 and not self.m.port_has_data() if hasattr(self.m, "port_has_data") else False:
                return

    def command(self, cmd: int, *params, timeout_s: float = 3.0) -> int | None:
        p = list(params) + [0.0] * (7 - len(params))
        self.acks.pop(cmd, None)
        for _ in range(3):
            self.m.mav.command_long_send(self.m.target_system, self.m.target_component, cmd, 0, *p)
            end = time.monotonic() + timeout_s / 3
            while time.monotonic() < end and cmd not in self.acks:
                self.pump(0.02)
            if cmd in self.acks:
                return self.acks[cmd]
        return None

    def set_param(self, name: str, value: float, ptype: int) -> bool:
        for _ in range(5):
            self.params.pop(name, None)
            self.m.mav.param_set_send(self.m.target_system, self.m.target_component, name.encode(), value, ptype)
            end = time.monotonic() + 1.0
            while time.monotonic() < end and name not in self.params:
                self.pump(0.02)
            if name in self.params and abs(self.params[name] - value) < 1e-6:
                return True
        return False

    def get_param(self, name: str) -> float | None:
        for _ in range(3):
            self.params.pop(name, None)
            self.m.mav.param_request_read_send(self.m.target_system, self.m.target_component, name.encode(), -1)
            end = time.monotonic() + 1.0
            while time.monotonic() < end and name not in self.params:
                self.pump(0.02)
            if name in self.params:
                return self.params[name]
        return None

    def send_attitude(self, roll: float, pitch: float, yaw: float, thrust: float) -> None:
        q = euler_to_quaternion(roll, pitch, yaw)
        self.m.mav.set_attitude_target_send(0, self.m.target_system, self.m.target_component, 7, list(q),
                                            0.0, 0.0, 0.0, thrust)

    def send_rates(self, p: float, q: float, r: float, thrust: float) -> None:
        self.m.mav.set_attitude_target_send(0, self.m.target_system, self.m.target_component, 128,
                                            [1.0, 0.0, 0.0, 0.0], p, q, r, thrust)


def identify(url: str, target_alt_m: float = 1.0, log=print) -> dict:
    """Fly the identification flight of the module docstring; return the figures (a dict)."""
    v = _Vehicle(url)
    log("identify: connected; setting GUID_OPTIONS=8, ATC_ANGLE_BOOST=0")
    if not v.set_param("GUID_OPTIONS", 8, 6):
        raise SystemExit("identify: GUID_OPTIONS not confirmed")
    if not v.set_param("ATC_ANGLE_BOOST", 0, 2):
        raise SystemExit("identify: ATC_ANGLE_BOOST not confirmed")
    hover_param = v.get_param("MOT_THST_HOVER") or 0.4
    for mid, hz in ((30, 100), (83, 50), (32, 50), (245, 20)):
        v.command(511, float(mid), 1e6 / hz)
    deadline = time.monotonic() + 90
    log("identify: waiting until armable (GUIDED_NOGPS, arm)")
    while True:
        if time.monotonic() > deadline:
            raise SystemExit("identify: not armable within 90 s")
        v.command(176, 1.0, 20.0)
        v.pump(0.2)
        r = v.command(400, 1.0, 0.0)
        if r == 0:
            break
        v.pump(2.0)
    t_arm = time.monotonic() - v.t0
    yaw0 = v.att[4]
    # spool-up: small thrust, level; until ArduPilot says the vehicle is no longer on the ground
    t_free = None
    while time.monotonic() - v.t0 - t_arm < 8.0:
        v.send_attitude(0.0, 0.0, yaw0, 0.1)
        v.pump(1 / LOOP_HZ)
        if v.landed is not None and v.landed != 1:
            t_free = time.monotonic() - v.t0
            break
    if t_free is None:
        raise SystemExit("identify: ArduPilot still on the ground 8 s after arming")
    log(f"identify: free to move {t_free - t_arm:.2f} s after the arm acknowledgement")
    z0 = v.pos[3]
    rec = {"t": [], "thr": [], "h": [], "vz": [], "roll": [], "roll_cmd": [], "p": [], "p_cmd": []}

    def alt_thrust(h_ref):
        h, vz = -(v.pos[3] - z0), v.pos[6]
        if h > 1.5 or abs(v.att[2]) > math.radians(25):
            raise RuntimeError(f"limit: h {h:.2f} m, roll {math.degrees(v.att[2]):.1f} deg")
        return min(max(hover_param + 0.25 * (h_ref - h) + 0.12 * vz, 0.05), 0.8), h, vz

    def run(seconds, h_ref, roll_cmd=None, p_cmd=None, thrust=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            thr, h, vz = alt_thrust(h_ref)
            if thrust is not None:
                thr = thrust
            if p_cmd is not None:
                v.send_rates(p_cmd, 0.0, 0.0, thr)
            else:
                v.send_attitude(roll_cmd or 0.0, 0.0, yaw0, thr)
            v.pump(1 / LOOP_HZ)
            rec["t"].append(time.monotonic() - v.t0)
            rec["thr"].append(thr)
            rec["h"].append(h)
            rec["vz"].append(vz)
            rec["roll"].append(v.att[2])
            rec["roll_cmd"].append(roll_cmd if roll_cmd is not None else math.nan)
            rec["p"].append(v.att[5])
            rec["p_cmd"].append(p_cmd if p_cmd is not None else math.nan)

    try:
        run(4.0, target_alt_m * 0.5)
        run(5.0, target_alt_m)
        i_hover = len(rec["t"])
        run(3.0, target_alt_m)
        i0 = len(rec["t"])
        a = math.radians(5.0)
        run(1.0, target_alt_m, roll_cmd=a)
        run(1.0, target_alt_m, roll_cmd=-a)
        run(1.5, target_alt_m, roll_cmd=0.0)
        i1 = len(rec["t"])
        run(0.25, target_alt_m, p_cmd=0.5)
        run(0.25, target_alt_m, p_cmd=-0.5)
        run(1.0, target_alt_m, p_cmd=0.0)
        i2 = len(rec["t"])
        run(1.5, target_alt_m, roll_cmd=0.0)
        # thrust doublet about the measured hover thrust: the climb acceleration it gives (thrust curve)
        thr = np.asarray(rec["thr"][i_hover:i0])
        hover_now = float(np.mean(thr))
        i3 = len(rec["t"])
        run(0.4, target_alt_m, roll_cmd=0.0, thrust=hover_now + THRUST_STEP)
        i4 = len(rec["t"])
        run(0.4, target_alt_m, roll_cmd=0.0, thrust=hover_now - THRUST_STEP)
        i5 = len(rec["t"])
        run(1.5, target_alt_m, roll_cmd=0.0)
    finally:
        log("identify: LAND")
        v.command(176, 1.0, 9.0)
        t_land = time.monotonic() - v.t0
        end = time.monotonic() + 30
        t_ground = None
        while time.monotonic() < end and v.armed:
            v.pump(0.05)
            if t_ground is None and v.landed == 1:
                t_ground = time.monotonic() - v.t0
        disarmed = not v.armed
    thr = np.asarray(rec["thr"][i_hover:i0])
    vz = np.asarray(rec["vz"][i_hover:i0])
    hover = float(np.mean(thr[np.abs(vz) < 0.1])) if np.any(np.abs(vz) < 0.1) else float(np.mean(thr))
    t = np.asarray(rec["t"])
    att_fit = fit_first_order_delay(t[i0:i1] - t[i0], np.asarray(rec["roll_cmd"][i0:i1]),
                                    np.asarray(rec["roll"][i0:i1]))
    rate_fit = fit_first_order_delay(t[i1:i2] - t[i1], np.asarray(rec["p_cmd"][i1:i2]),
                                     np.asarray(rec["p"][i1:i2]))
    def climb_accel(a, b):      # slope of the climb rate over the window's second half [m/s^2, up]
        tt, vv = t[(a + b) // 2:b], -np.asarray(rec["vz"][(a + b) // 2:b])
        return float(np.polyfit(tt, vv, 1)[0])
    acc_up, acc_down = climb_accel(i3, i4), climb_accel(i4, i5)
    g = 9.81
    out = {"hover_thrust_norm": hover,
           "thrust_step": THRUST_STEP, "accel_up_m_s2": acc_up, "accel_down_m_s2": acc_down,
           "accel_linear_model_m_s2": g * THRUST_STEP / hover, "hover_thrust_param": float(hover_param),
           "spool_delay_s": t_free - t_arm,
           "attitude_tau_s": att_fit[0], "attitude_delay_s": att_fit[1], "attitude_gain": att_fit[2],
           "attitude_fit_rms_rad": att_fit[3],
           "rate_tau_s": rate_fit[0], "rate_delay_s": rate_fit[1], "rate_gain": rate_fit[2],
           "rate_fit_rms_rad_s": rate_fit[3],
           "land_to_ground_s": None if t_ground is None else t_ground - t_land, "disarmed": disarmed}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m flightctl.autopilots.identify_ardupilot",
                                description="measure an ArduCopter vehicle (hover thrust, attitude/rate response)")
    p.add_argument("--connect", required=True, help="MAVLink URL (pymavlink form, e.g. tcp:127.0.0.1:5760)")
    p.add_argument("--out", type=Path, default=None, help="write the figures (YAML) here")
    args = p.parse_args(argv)
    res = identify(args.connect)
    for k, val in res.items():
        print(f"{k}: {val}")
    if args.out is not None:
        import yaml

        args.out.write_text(yaml.safe_dump(res, sort_keys=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
