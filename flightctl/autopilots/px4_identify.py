"""Measure what flightctl's controller needs from a PX4 vehicle: hover thrust and the closed-loop body-rate
response (delay, time constant, gain), in one short, bounded flight; write a vehicle params file.

Run it against PX4 SITL (or, with care, a tethered vehicle)::

    python -m flightctl.autopilots.px4_identify --connect udpin:127.0.0.1:14540 \\
        --out params/vehicles/px4-sih-quadx.yaml

The flight: arm, PX4's own take-off to ``--alt`` m and hover in AUTO.LOITER (hover thrust: the mean of
ATTITUDE_TARGET.thrust, PX4's own thrust setpoint, while |vz| < 0.1 m/s); then OFFBOARD body-rate setpoints
at 100 Hz, a levelling attitude loop (rate = -2.5/s x angle, thrust = hover, |vz| damped) with roll and pitch
rate doublets of +-``--step`` rad/s for 0.25 s each; then AUTO.LAND and disarm. Tilt stays below ~10 deg.
The rate response is fitted (first order plus dead time) between the setpoint PX4 echoes in
ATTITUDE_TARGET and ATTITUDE's measured rate, both on PX4's clock, so the link's delay is not in it;
the telemetry's lag on top of that is what the companion's clock handling covers.

It talks MAVLink through pymavlink's mavutil directly (it is a measuring tool, not the companion).
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

PX4_OFFBOARD = (1 | 128, 6, 0)
#: (base mode flags, PX4 main mode, sub mode)
PX4_MODES = {"OFFBOARD": (6, 0), "AUTO.LOITER": (4, 3), "AUTO.LAND": (4, 6), "AUTO.TAKEOFF": (4, 2)}


def fit_first_order_delay(t_s, u, y, delays_s=np.arange(0.0, 0.121, 0.004), taus_s=np.arange(0.01, 0.301, 0.005)):
    """Fit y' = (K u(t - d) - y) / tau to sampled command u and response y (least squares over d, tau; K closed
    form). t_s: sample times [s] (uniform grid); returns (delay_s, tau_s, gain, rms residual)."""
    t_s, u, y = map(np.asarray, (t_s, u, y))
    dt = float(np.median(np.diff(t_s)))
    best = None
    for d in delays_s:
        k = int(round(d / dt))
        ud = np.concatenate([np.full(k, u[0]), u[:len(u) - k]]) if k else u
        for tau in taus_s:
            a = math.exp(-dt / tau)
            x = np.zeros_like(y)          # unit-gain response to ud
            for i in range(1, len(y)):
                x[i] = a * x[i - 1] + (1 - a) * ud[i - 1]
            den = float(x @ x)
            if den <= 0:
                continue
            gain = float(x @ y) / den
            res = float(np.sqrt(np.mean((gain * x - y) ** 2)))
            if best is None or res < best[3]:
                best = (float(d), float(tau), gain, res)
    return best


class Px4Session:
    """A pymavlink link to PX4 with our own 1 Hz onboard-controller heartbeat."""

    def __init__(self, url: str) -> None:
        from pymavlink import mavutil

        self.mavutil = mavutil
        self.m = mavutil.mavlink_connection(url, source_system=245, source_component=191, dialect="common")
        self.hb = None
        self._hb_sent = 0.0
        self.log = {"ATTITUDE": [], "ATTITUDE_TARGET": [], "LOCAL_POSITION_NED": []}
        self.acks = {}

    def heartbeat(self) -> None:
        now = time.monotonic()
        if now - self._hb_sent >= 1.0:
            self._hb_sent = now
            self.m.mav.heartbeat_send(18, 8, 0, 0, 4)     # MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID

    def pump(self, dt_s: float) -> None:
        end = time.monotonic() + dt_s
        while True:
            self.heartbeat()
            msg = self.m.recv_match(blocking=True, timeout=max(0.0, min(0.01, end - time.monotonic())))
            if msg is not None:
                msg.rx_s = time.monotonic()
                t = msg.get_type()
                if t == "HEARTBEAT" and msg.autopilot == 12:
                    self.hb = msg
                elif t in self.log:
                    self.log[t].append(msg)
                elif t == "COMMAND_ACK":
                    self.acks[msg.command] = msg.result
            if time.monotonic() >= end:
                return

    def armed(self) -> bool:
        return bool(self.hb and self.hb.base_mode & 128)

    def mode(self):
        return None if self.hb is None else ((self.hb.custom_mode >> 16) & 0xFF, (self.hb.custom_mode >> 24) & 0xFF)

    def command(self, cmd: int, *params) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.m.mav.command_long_send(self.m.target_system, 1, cmd, 0, *p)

    def set_mode(self, name: str) -> None:
        main, sub = PX4_MODES[name]
        self.command(176, 1, main, sub)

    def wait(self, cond, timeout_s: float, what: str) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.pump(0.02)
            if cond():
                return
        raise RuntimeError(f"timeout ({timeout_s:.0f} s) {what}")


def identify(url: str, alt_m: float = 2.5, step_rad_s: float = 0.5, log=print) -> dict:
    """The identification flight (module docstring); returns the measured figures."""
    s = Px4Session(url)
    s.wait(lambda: s.hb is not None, 15.0, "waiting for the PX4 heartbeat")
    s.m.target_system = s.hb.get_srcSystem()
    for mid, us in ((30, 5000), (83, 10000), (32, 20000)):      # ATTITUDE, ATTITUDE_TARGET, LOCAL_POSITION_NED
        s.command(511, mid, us)
        s.pump(0.05)
    s.m.mav.param_set_send(s.m.target_system, 1, b"MIS_TAKEOFF_ALT", alt_m, 9)
    s.pump(0.5)
    s.command(400, 1)
    s.wait(s.armed, 10.0, "arming")
    s.command(22, 0, 0, 0, float("nan"), float("nan"), float("nan"), float("nan"))
    lp = s.log["LOCAL_POSITION_NED"]
    s.wait(lambda: lp and -lp[-1].z > alt_m - 0.15 and abs(lp[-1].vz) < 0.1, 30.0, "taking off")
    s.pump(3.0)                       # settle in AUTO.LOITER
    t_hover0 = lp[-1].time_boot_ms
    s.pump(4.0)
    att_t = [m for m in s.log["ATTITUDE_TARGET"] if m.time_boot_ms >= t_hover0]
    vz = [m.vz for m in lp if m.time_boot_ms >= t_hover0]
    hover = float(np.mean([m.thrust for m in att_t]))
    log(f"hover thrust {hover:.4f} from {len(att_t)} ATTITUDE_TARGET samples (|vz| max {max(map(abs, vz)):.3f} m/s)")

    # offboard rate doublets
    z0 = lp[-1].z
    plan = []                         # (t from start [s], axis, rate [rad/s])
    t = 1.0
    for axis in (0, 1, 0, 1, 0, 1):
        plan += [(t, axis, step_rad_s), (t + 0.25, axis, -step_rad_s), (t + 0.5, axis, 0.0)]
        t += 2.0
    t_end = t + 0.5
    start = None
    offboard_sent = False
    step_idx = 0
    cmd = [0.0, 0.0]
    sent = []                         # (our clock at send [s], p, q [rad/s], thrust)
    att = s.log["ATTITUDE"]
    while True:
        now = time.monotonic()
        if start is None:
            start = now
        el = now - start
        while step_idx < len(plan) and el >= plan[step_idx][0] + 0.3:     # 0.3 s of stream before offboard
            _, axis, rate = plan[step_idx]
            cmd = [0.0, 0.0]
            cmd[axis] = rate
            step_idx += 1
        a = att[-1]
        p = lp[-1]
        rates = [cmd[0] - 2.5 * a.roll if cmd[0] == 0.0 else cmd[0],
                 cmd[1] - 2.5 * a.pitch if cmd[1] == 0.0 else cmd[1], -1.0 * 0.0]
        thrust = hover * (1.0 + 0.15 * p.vz + 0.1 * (p.z - z0))
        thrust = min(max(thrust, 0.2), 0.8)
        s.m.mav.set_attitude_target_send(int(el * 1000), s.m.target_system, 1, 128, [1, 0, 0, 0],
                                         rates[0], rates[1], rates[2], thrust)
        sent.append((time.monotonic(), rates[0], rates[1], thrust))
        if not offboard_sent and el > 0.3:
            s.set_mode("OFFBOARD")
            offboard_sent = True
        if math.degrees(max(abs(a.roll), abs(a.pitch))) > 25.0:
            s.set_mode("AUTO.LAND")
            raise RuntimeError("tilt over 25 deg: identification aborted, AUTO.LAND commanded")
        if el > t_end + 0.3:
            break
        s.pump(0.01)
    s.set_mode("AUTO.LAND")
    s.wait(lambda: s.mode() == (4, 6), 5.0, "entering AUTO.LAND")
    s.wait(lambda: not s.armed(), 40.0, "landing and disarming")

    # Fit the rate response end to end, as the companion's loop sees it: the rate we sent (held until the
    # next one) against ATTITUDE's rate, both on our clock (send time, arrival time); the delay therefore
    # includes the uplink, PX4's scheduling and the telemetry's lag.
    sent_a = np.array(sent)
    t_att = np.array([m.rx_s for m in att])
    out = {"hover_thrust": hover, "raw": {"t_sent": sent_a[:, 0], "p_sent": sent_a[:, 1], "q_sent": sent_a[:, 2],
           "thrust_sent": sent_a[:, 3], "t_att": t_att,
           **{f: np.array([getattr(m, f) for m in att]) for f in ("roll", "pitch", "rollspeed", "pitchspeed")}}}
    for axis, y_f in enumerate(("rollspeed", "pitchspeed")):
        sp = sent_a[:, 1 + axis]
        y = out["raw"][y_f]
        fits = []
        for tp0 in rising_edges(sent_a[:, 0], sp, step_rad_s):
            grid = np.arange(tp0 - 0.1, tp0 + 0.9, 0.004)
            u_g = sp[np.clip(np.searchsorted(sent_a[:, 0], grid, side="right") - 1, 0, len(sp) - 1)]
            y_g = np.interp(grid, t_att, y)
            fits.append(fit_first_order_delay(grid, u_g - u_g[0], y_g - y_g[0]))
        fits = [f for f in fits if f is not None]
        if fits:
            med = np.median(np.array(fits), axis=0)
            out[("roll", "pitch")[axis]] = {"delay_s": float(med[0]), "tau_s": float(med[1]), "gain": float(med[2]),
                                            "rms_rad_s": float(med[3]), "n": len(fits)}
            log(f"{('roll', 'pitch')[axis]} rate: delay {med[0] * 1e3:.0f} ms, tau {med[1] * 1e3:.0f} ms, "
                f"gain {med[2]:.2f} ({len(fits)} doublets)")
    return out


def rising_edges(t_s, sp, level: float) -> list:
    """Times [s] where the sent setpoint ``sp`` steps up to exactly ``level`` (a planned step) from below half
    of it: the time of the first sample at the new level."""
    out = []
    for i in range(1, len(sp)):
        if sp[i - 1] < 0.5 * level <= sp[i] and abs(sp[i] - level) < 1e-9:
            out.append(float(t_s[i]))
    return out


def write_params(path, fig: dict, url: str) -> None:
    """Write the vehicle params file the flights take (``--params-file vehicle=PATH``)."""
    import yaml

    r, p = fig.get("roll", {}), fig.get("pitch", {})
    tau = float(np.mean([r.get("tau_s", 0.1), p.get("tau_s", 0.1)]))
    delay = float(np.mean([r.get("delay_s", 0.05), p.get("delay_s", 0.05)]))
    gain = float(np.mean([r.get("gain", 1.0), p.get("gain", 1.0)]))
    doc = {"identified": {"by": "python -m flightctl.autopilots.px4_identify", "connect": url,
                          "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                          "hover_thrust": round(fig["hover_thrust"], 4),
                          "rate_loop": {"delay_s": round(delay, 3), "time_constant_s": round(tau, 3),
                                        "gain": round(gain, 3)},
                          "per_axis": {k: fig[k] for k in ("roll", "pitch") if k in fig}}}
    with open(path, "w") as f:
        yaml.safe_dump(doc, f, sort_keys=False)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--connect", required=True)
    ap.add_argument("--out", default=None, help="write the figures as YAML here")
    ap.add_argument("--alt", type=float, default=2.5)
    ap.add_argument("--step", type=float, default=0.5)
    ap.add_argument("--raw", default=None, help="save the raw samples (.npz) here")
    a = ap.parse_args(argv)
    try:
        fig = identify(a.connect, a.alt, a.step)
    except RuntimeError as exc:
        print(f"px4_identify: {exc}", file=sys.stderr)
        return 1
    if a.raw:
        np.savez(a.raw, **fig["raw"])
    if a.out:
        write_params(a.out, fig, a.connect)
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
