"""The identification flight over MAVLink: a thin setpoint source plugged into the companion's own
flight sequence (heartbeat, streams, hover-thrust parameter, arming, offboard / guided, failsafe), and
the analysis of what it recorded.

:class:`IdentifySource` is the companion's ``setpoints`` hook: after offboard is confirmed it flies
:func:`flightctl.identify.plan.hold_step` (body rates + thrust) instead of the mission, records the
telemetry it sees and the commands it sends, and at the end (or at any limit) commands the autopilot's
own land mode and waits for the disarm. :func:`analyse` turns the records into an
:class:`IdentifyResult` with :mod:`flightctl.identify.fit`; :func:`vehicle_file_dict` writes it as a
vehicle params file (the current vehicle section plus an ``identification`` block).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from flightctl.control import mapping
from flightctl.identify import fit
from flightctl.identify.plan import ATTITUDE_AXES, AXES, HoldState, IdentifyPlan, Measured, hold_step, schedule
from flightctl.io.clock import utc_now
from flightctl.mavlink import events as ev
from flightctl.types import AttitudeSample, ImuSample

MAV_CMD_REQUEST_MESSAGE_AUTOPILOT_VERSION = 148
_LAND_RETRY_S = 1.0


class IdentifySource:
    """The identification flight as the companion's setpoint source (``CompanionOptions.setpoints``).

    The companion calls :meth:`on_event` with every decoded event, :meth:`setpoint` once per control
    tick after offboard is confirmed, and :meth:`over` to know whether the flight is over.
    """

    def __init__(self, plan: IdentifyPlan = IdentifyPlan(), hover_prior: float | None = None,
                 g_m_s2: float = 9.81) -> None:
        self.plan, self.segments, self.g = plan, schedule(plan), g_m_s2
        self.hover_prior = hover_prior
        self.state = HoldState()
        self.att: list = []          # (t_us, roll, pitch, yaw)
        self.imu: list = []          # (t_us, gx, gy, gz, ax, ay, az)
        self.lpos: list = []         # (t_us, n, e, d, vn, ve, vd)
        self.cmd: list = []          # (t_us, p, q, r, thrust, cos_tilt, phase, segment)
        self.att_cmd: list = []      # (t_us, roll_d, pitch_d) the desired attitude of each tick [rad]
        self.rx_marks: list = []     # (label, newest telemetry t_us, rx_by_type copy)
        self.start_ned = None        # local position when offboard was confirmed (on the ground) [m]
        self.land_sent_s = None
        self.land_seen = False
        self.started = False

    # ---------------------------------------------------------------------------- companion hooks
    def on_event(self, e) -> None:
        """Record one decoded event (attitude, IMU, local position)."""
        if isinstance(e, AttitudeSample):
            self.att.append((e.t_us, *e.euler_rad))
        elif isinstance(e, ImuSample):
            self.imu.append((e.t_us, *e.gyro_frd_rad_s, *e.accel_frd_m_s2))
        elif isinstance(e, ev.LocalPosition):
            self.lpos.append((e.t_us, *e.pos_ned_m, *e.vel_ned_m_s))

    def _mark(self, comp, label: str) -> None:
        t = self.lpos[-1][0] if self.lpos else None
        self.rx_marks.append((label, t, dict(comp.codec.stats.rx_by_type)))

    def setpoint(self, comp, tick, t_us: int):
        """The setpoint of this tick and the U the estimator should assume (thrust as hover-scaled m g,
        no torque)."""
        if not self.started:
            self.started = True
            if self.hover_prior is None:
                self.hover_prior = comp.thrust.hover_thrust_norm
            comp.emit(comp.codec.request_message(MAV_CMD_REQUEST_MESSAGE_AUTOPILOT_VERSION))
            if self.lpos:
                # heights count from where the vehicle stands now, not from the first position heard (an
                # autopilot's altitude estimate drifts on the ground: 0.2 m before arming on PX4 SIH)
                self.start_ned = tuple(self.lpos[-1][1:4])
        t_s = (t_us - comp.mission_t0_us) * 1e-6
        m = self._measured(comp)
        if m is None:          # (no local position or attitude yet: cannot happen after the telemetry wait)
            rates, thrust = (0.0, 0.0, 0.0), 0.0
        else:
            before = self.state.phase
            rates, thrust, _ = hold_step(self.plan, self.segments, self.state, t_s, m, self.hover_prior, self.g)
            if before != "excite" and self.state.phase == "excite":
                self._mark(comp, "excite")
            if self.state.phase == "land" and before != "land":
                self._mark(comp, "land")
                comp.log("identify: " + (f"limit: {self.state.abort}; landing" if self.state.abort else
                                         "excitation done; landing"))
                # the autopilot's land mode lands and disarms; the failsafe stays as it was (leaving
                # offboard for land is what we asked for)
                comp.mission_done = True
            if self.state.phase == "land":
                self._land(comp, t_s)
            roll, pitch = m.euler_rad[0], m.euler_rad[1]
            self.cmd.append((t_us, *rates, thrust, math.cos(roll) * math.cos(pitch), self.state.phase,
                             self.state.segment))
            self.att_cmd.append((t_us, *self.state.attitude_rad[:2]))
        v = comp.cfg.vehicle
        u1 = thrust / max(self.hover_prior, 1e-3) * v.mass_kg * v.gravity_m_s2
        if m is not None and self.state.attitude_output and self.state.phase == "excite":
            # an attitude doublet: the autopilot's own attitude loop flies it (its response is what is fitted)
            return mapping.attitude_setpoint(self.state.attitude_rad, thrust, t_us, None), (u1, 0.0, 0.0, 0.0)
        return mapping.rates_setpoint(rates, thrust, t_us), (u1, 0.0, 0.0, 0.0)

    def _land(self, comp, t_s: float) -> None:
        hb = comp.hb
        if hb is not None and hb.in_land_mode:
            self.land_seen = True
            return
        if hb is not None and self.land_seen and hb.armed and not hb.in_offboard:
            from flightctl.companion import HandbackError

            raise HandbackError(f"handed back to the autopilot during the identification's landing: mode {hb.mode}")
        if self.land_sent_s is None or t_s - self.land_sent_s >= _LAND_RETRY_S:
            self.land_sent_s = t_s
            comp.command_land()         # retried until the heartbeat shows the land mode

    def over(self, comp) -> bool:
        """The flight is over: landed (the autopilot disarmed) after the land phase began."""
        return self.state.phase == "land" and comp.hb is not None and not comp.hb.armed

    def _measured(self, comp) -> Measured | None:
        if not self.lpos or not self.att or self.start_ned is None:
            return None
        p = self.lpos[-1]
        o = self.start_ned
        return Measured((p[1] - o[0], p[2] - o[1], p[3] - o[2]), (p[4], p[5], p[6]), tuple(self.att[-1][1:]))


# ------------------------------------------------------------------------------------------- analysis
@dataclass
class IdentifyResult:
    """What the identification measured (units in the names; fits as :class:`fit.FopdtFit` dicts)."""

    completed: bool = False
    abort: str | None = None
    hover_thrust: float | None = None
    hover_samples: int = 0
    thrust_fit: dict | None = None
    hover_thrust_fit: float | None = None
    rate_fits: dict = field(default_factory=dict)       # axis -> FopdtFit dict
    attitude_fits: dict = field(default_factory=dict)   # 'roll' / 'pitch' -> FopdtFit dict (attitude setpoints)
    telemetry_hz: dict = field(default_factory=dict)    # message name -> rate delivered
    clock_lag_ms: dict | None = None
    max_tilt_deg: float | None = None
    alt_range_m: tuple | None = None                     # (min, max) altitude during the excitation
    notes: list = field(default_factory=list)


def _arr(rows, ncols):
    return np.asarray(rows, dtype=float).reshape(-1, ncols) if rows else np.zeros((0, ncols))


def analyse(src: IdentifySource, clock_lag_us=(), g_m_s2: float = 9.81) -> IdentifyResult:
    """Fit what an :class:`IdentifySource` recorded.

    Hover thrust: mean of thrust x cos(tilt) over the hold's last ``hold_s`` seconds where the
    climb rate was under 0.15 m/s. Thrust curve: :func:`fit.fit_fopdt` from thrust x cos(tilt) to the
    vertical acceleration (:func:`fit.vertical_accel_up`) over the thrust doublets; its zero crossing
    is a second hover estimate. Rate response: :func:`fit.fit_fopdt` from each axis's commanded body
    rate to the gyro over that axis's doublets. Telemetry rates: messages counted between the start of
    the excitation and the land, over the telemetry's own time. ``clock_lag_us``: the companion's
    TIMESYNC-vs-telemetry lag samples [us].
    """
    res = IdentifyResult(abort=src.state.abort)
    plan = src.plan
    cmd_t = np.asarray([c[0] for c in src.cmd], dtype=float) * 1e-6
    if cmd_t.size == 0:
        res.notes.append("no commands were sent")
        return res
    cmd = np.asarray([c[1:6] for c in src.cmd], dtype=float)
    seg = np.asarray([c[7] for c in src.cmd])
    phase = np.asarray([c[6] for c in src.cmd])
    excite = np.flatnonzero(phase == "excite")
    if excite.size == 0:
        res.notes.append("the hover altitude was never reached")
        return res
    t_ex0 = cmd_t[excite[0]]
    att, imu, lpos = _arr(src.att, 4), _arr(src.imu, 7), _arr(src.lpos, 7)
    att[:, 0] *= 1e-6
    imu[:, 0] *= 1e-6
    lpos[:, 0] *= 1e-6
    in_ex = (lpos[:, 0] >= t_ex0) & (lpos[:, 0] <= cmd_t[excite[-1]])
    if in_ex.any():
        alt = -(lpos[in_ex, 3] - (src_origin_d(src)))
        res.alt_range_m = (float(alt.min()), float(alt.max()))
    ain = (att[:, 0] >= t_ex0) & (att[:, 0] <= cmd_t[excite[-1]])
    if ain.any():
        ct = np.cos(att[ain, 1]) * np.cos(att[ain, 2])
        res.max_tilt_deg = float(np.degrees(np.arccos(np.clip(ct, -1, 1))).max())

    # hover thrust: the hold's last hold_s seconds
    hold_lo = t_ex0 + plan.settle_s
    hold = (seg == "hold") & (cmd_t >= hold_lo) & (phase == "excite")
    if hold.any() and len(lpos):
        vz = np.interp(cmd_t[hold], lpos[:, 0], lpos[:, 6])
        ok = np.abs(vz) < 0.15
        if ok.sum() >= 10:
            res.hover_thrust = float(np.mean(cmd[hold][ok, 3] * cmd[hold][ok, 4]))
            res.hover_samples = int(ok.sum())
    # thrust curve
    thr_idx = np.flatnonzero(seg == "thrust")
    if thr_idx.size and len(imu) and len(att):
        lo, hi = cmd_t[thr_idx[0]] - 0.3, cmd_t[thr_idx[-1]] + 0.3
        w = (cmd_t >= lo) & (cmd_t <= hi)
        wi = (imu[:, 0] >= lo) & (imu[:, 0] <= hi)
        eul = np.column_stack([np.interp(imu[wi, 0], att[:, 0], att[:, k]) for k in (1, 2, 3)])
        a_up = fit.vertical_accel_up(imu[wi, 4:7], eul, g_m_s2)
        try:
            f = fit.fit_fopdt(cmd_t[w], cmd[w, 3] * cmd[w, 4], imu[wi, 0], a_up, tau_bounds_s=(0.002, 0.5),
                              delay_bounds_s=(0.0, 0.2))
            res.thrust_fit = asdict(f)
            if f.gain > 0:
                res.hover_thrust_fit = fit.hover_thrust_from_fit(f)
        except ValueError as exc:
            res.notes.append(f"thrust curve not fitted: {exc}")
    # rate responses
    for k, axis in enumerate(AXES):
        idx = np.flatnonzero(seg == axis)
        if not idx.size or not len(imu):
            res.notes.append(f"{axis}: no doublet flown")
            continue
        lo, hi = cmd_t[idx[0]] - 0.3, cmd_t[idx[-1]] + 0.3
        w = (cmd_t >= lo) & (cmd_t <= hi)
        wi = (imu[:, 0] >= lo) & (imu[:, 0] <= hi)
        try:
            res.rate_fits[axis] = asdict(fit.fit_fopdt(cmd_t[w], cmd[w, k], imu[wi, 0], imu[wi, 1 + k]))
        except ValueError as exc:
            res.notes.append(f"{axis}: not fitted: {exc}")
    # attitude responses: the desired angle sent (attitude setpoints) to the autopilot's attitude
    att_cmd = _arr(src.att_cmd, 3)
    att_cmd[:, 0] *= 1e-6
    for k, (axis, segname) in enumerate(zip(("roll", "pitch"), ATTITUDE_AXES)):
        idx = np.flatnonzero(seg == segname)
        if not idx.size or not len(att) or len(att_cmd) != len(cmd_t):
            res.notes.append(f"{axis} attitude: no doublet flown")
            continue
        lo, hi = cmd_t[idx[0]] - 0.3, cmd_t[idx[-1]] + 0.3
        w = (cmd_t >= lo) & (cmd_t <= hi)
        wa = (att[:, 0] >= lo) & (att[:, 0] <= hi)
        try:
            res.attitude_fits[axis] = asdict(fit.fit_fopdt(cmd_t[w], att_cmd[w, 1 + k], att[wa, 0], att[wa, 1 + k],
                                                           tau_bounds_s=(0.01, 1.0), delay_bounds_s=(0.0, 0.3)))
        except ValueError as exc:
            res.notes.append(f"{axis} attitude: not fitted: {exc}")
    # telemetry rates between the excitation's start and the land
    marks = {m[0]: m for m in src.rx_marks}
    if "excite" in marks and "land" in marks and marks["land"][1] and marks["excite"][1]:
        (_, t0, c0), (_, t1, c1) = marks["excite"], marks["land"]
        span = (t1 - t0) * 1e-6
        if span > 1.0:
            res.telemetry_hz = {k: (c1.get(k, 0) - c0.get(k, 0)) / span for k in sorted(c1)
                                if c1.get(k, 0) > c0.get(k, 0)}
    res.clock_lag_ms = fit.percentiles_ms(list(clock_lag_us))
    res.completed = (res.abort is None and res.hover_thrust is not None and res.thrust_fit is not None
                     and len(res.rate_fits) == 3 and len(res.attitude_fits) == 2)
    return res


def src_origin_d(src: IdentifySource) -> float:
    """Down coordinate of the flight's start point [m] (the local position when offboard was confirmed)."""
    if src.start_ned is not None:
        return src.start_ned[2]
    return src.lpos[0][3] if src.lpos else 0.0


def firmware_from_tlog(path) -> str:
    """The autopilot's firmware version from the first AUTOPILOT_VERSION in a .tlog, e.g. '1.17.0 alpha'
    ('unknown' when there is none)."""
    from pymavlink import mavutil

    try:
        log = mavutil.mavlink_connection(str(path))
    except OSError:
        return "unknown"
    try:
        m = log.recv_match(type="AUTOPILOT_VERSION")
    finally:
        log.close()
    if m is None:
        return "unknown"
    v = int(m.flight_sw_version)
    kind = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}.get(v & 0xFF, str(v & 0xFF))
    return f"{v >> 24 & 0xFF}.{v >> 16 & 0xFF}.{v >> 8 & 0xFF} {kind}"


def identified_block(res: IdentifyResult, autopilot: str, firmware: str, now_utc=None) -> dict:
    """The ``identification`` block of a vehicle file (keys of :class:`flightctl.config.IdentifiedVehicle`)."""
    now_utc = now_utc or utc_now()
    tf = res.thrust_fit
    rf = [res.rate_fits[a] for a in AXES]
    af = [res.attitude_fits[a] for a in ("roll", "pitch")]
    hz = res.telemetry_hz
    return {
        "autopilot": autopilot, "firmware": firmware, "date_utc": now_utc.strftime("%Y-%m-%dT%H:%M:%SZ"),
        "hover_thrust": round(res.hover_thrust, 4), "hover_thrust_fit": round(res.hover_thrust_fit, 4),
        "thrust_slope_m_s2": round(tf["gain"], 3), "thrust_tau_s": round(tf["tau_s"], 4),
        "thrust_delay_s": round(tf["delay_s"], 4), "thrust_fit_r2": round(tf["r2"], 3),
        "rate_tau_s": [round(f["tau_s"], 4) for f in rf], "rate_delay_s": [round(f["delay_s"], 4) for f in rf],
        "rate_gain": [round(f["gain"], 3) for f in rf], "rate_fit_r2": [round(f["r2"], 3) for f in rf],
        "attitude_tau_s": [round(f["tau_s"], 4) for f in af], "attitude_delay_s": [round(f["delay_s"], 4) for f in af],
        "attitude_gain": [round(f["gain"], 3) for f in af], "attitude_fit_r2": [round(f["r2"], 3) for f in af],
        "attitude_hz": round(hz.get("ATTITUDE", 0.0) + hz.get("ATTITUDE_QUATERNION", 0.0), 1),
        "imu_hz": round(hz.get("HIGHRES_IMU", 0.0), 1), "local_position_hz": round(hz.get("LOCAL_POSITION_NED", 0.0), 1),
        "clock_lag_ms_p50": round(res.clock_lag_ms["p50"], 1) if res.clock_lag_ms else 0.0,
    }


def rate_tau_for_mapping(ident) -> float:
    """The single rate-loop time constant the rate mapping (a first-order model) takes from an identified
    vehicle [s]: tau + delay, the first-order lag with the same mean response time as the fitted
    first-order-plus-dead-time loop (exp(-s d) / (1 + s tau) ~ 1 / (1 + s (tau + d))), averaged over roll and
    pitch (yaw's loop is slower and matters less to the position loops)."""
    return 0.5 * (ident.rate_tau_s[0] + ident.rate_delay_s[0] + ident.rate_tau_s[1] + ident.rate_delay_s[1])


def save_records(src: IdentifySource, path) -> None:
    """Write what the flight recorded (the fits' inputs) as a NumPy .npz: att (t_us, roll, pitch, yaw),
    imu (t_us, gyro FRD, accel FRD), lpos (t_us, NED position, NED velocity), cmd (t_us, p, q, r, thrust,
    cos tilt), att_cmd (t_us, desired roll, pitch), cmd_phase and cmd_segment (strings), clock: autopilot
    microseconds."""
    from pathlib import Path

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, att=_arr(src.att, 4), imu=_arr(src.imu, 7), lpos=_arr(src.lpos, 7),
                        att_cmd=_arr(src.att_cmd, 3),
                        cmd=_arr([c[:6] for c in src.cmd], 6), cmd_phase=np.asarray([c[6] for c in src.cmd]),
                        cmd_segment=np.asarray([c[7] for c in src.cmd]))
