"""A hostile autopilot for the companion: the bundled SITL behind a proxy that damages what the companion
receives and checks every setpoint it sends.

:class:`HostileLink` sits between :class:`flightctl.companion.Companion` and the in-process lockstep SITL
(:func:`sitl.inprocess.start_in_process`). Time is virtual and deterministic: the companion's clock is the
link's, which advances only when the companion waits (``wait(timeout_s)``), and the SITL is kept in step with it
(each companion setpoint simulates one control period; when the companion sends none, the link sends a null
setpoint, so the autopilot flies on by itself, as a real one would, while the companion is silent or gone).

Faults (:class:`Fault`, each in a window of simulated time counted from arming, on a share of the frames):
``nan`` and ``huge`` (a float field of a telemetry message made NaN or +-1e30, re-encoded with a valid CRC),
``time_jump`` (timestamps moved 1000 s forward, or back to 0), ``duplicate``, ``reorder`` (a datagram held back
and delivered after the next), ``foreign`` (HEARTBEATs of another armed system), ``mode_change`` (a ground
station switches the real autopilot to its position mode once, at the window's start), ``stop`` (all frames
dropped), ``stop_heartbeat`` (only HEARTBEATs dropped), ``blackout`` (nothing passes either way) and
``freeze`` (the autopilot stops, as a process stopped by a signal: no telemetry, no simulation; what the companion
sends meanwhile is queued; afterwards its clock is behind the companion's by the freeze). Windows are counted on
the companion's clock from the moment the vehicle armed.

Checks (:class:`HostileReport`): every SET_ATTITUDE_TARGET / SET_ACTUATOR_CONTROL_TARGET the companion sends is
finite and inside :class:`flightctl.control.mapping.SetpointLimits` (thrust range, tilt, body rates; actuator
controls in [-1, 1], throttle in [0, 1]); the companion raises nothing; the flight ends completed, or in a failsafe
after which the vehicle lands and disarms or stays in a mode the autopilot flies (handed back) without crashing,
or the companion refuses to start, saying why, before anything was armed (two autopilots on the link).
"""

from __future__ import annotations

import math
import random
import traceback
from collections import Counter
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightctl.control.mapping import SetpointLimits

__all__ = ["Fault", "Scenario", "HostileLink", "HostileReport", "SetpointChecker", "fly", "SCENARIOS", "CI_SCENARIOS"]

_NULL_MASK = 0xC7
_TELEMETRY_FLOAT_FIELDS = {
    "ATTITUDE": ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"),
    "ATTITUDE_QUATERNION": ("q1", "q2", "q3", "q4", "rollspeed"),
    "LOCAL_POSITION_NED": ("x", "y", "z", "vx", "vy", "vz"),
    "HIGHRES_IMU": ("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "abs_pressure", "pressure_alt"),
    "ALTITUDE": ("altitude_local", "altitude_relative", "altitude_amsl"),
    "VFR_HUD": ("alt", "climb"),
    "SCALED_PRESSURE": ("press_abs",),
}
_TIME_FIELDS = ("time_boot_ms", "time_usec")


@dataclass(frozen=True)
class Fault:
    """One fault: ``kind`` (module docstring), window [start_s, start_s + duration_s) after arming [s],
    ``share`` of the frames (or datagrams) it hits."""

    kind: str
    start_s: float = 2.0
    duration_s: float = 1.0
    share: float = 1.0


@dataclass(frozen=True)
class Scenario:
    """A hostile flight: personality, output mode, faults, seed, companion options (profile)."""

    name: str
    personality: str = "px4"
    output: str = "rates"
    faults: tuple = ()
    seed: int = 1
    profile: str = "short"
    target_system: int = 0    # the companion's --target-system (0: it chooses)


@dataclass
class HostileReport:
    """What a hostile flight did."""

    scenario: str
    completed: bool = False
    failsafe: str | None = None
    message: str = ""
    traceback: str = ""
    setpoints_checked: int = 0
    bad_setpoints: int = 0
    first_bad: list = field(default_factory=list)
    injected: dict = field(default_factory=dict)
    landed_disarmed: bool = False
    end_mode: str = ""
    crashed: bool = False
    ever_armed: bool = False
    sim_s: float = 0.0

    @property
    def defined_end(self) -> bool:
        """Completed, or a failsafe after which the vehicle landed and disarmed, or was handed back (the
        autopilot flies a mode of its own), without a crash."""
        if self.crashed or self.traceback:
            return False
        if self.completed:
            return True
        if not self.ever_armed:
            return bool(self.message)  # refused to start, saying why; the vehicle was never touched
        offboard = self.end_mode in ("OFFBOARD", "GUIDED_NOGPS", "GUIDED")
        return self.failsafe is not None and (self.landed_disarmed or not offboard)

    @property
    def ok(self) -> bool:
        """Every check passed."""
        return self.defined_end and self.bad_setpoints == 0 and (self.setpoints_checked > 0 or not self.ever_armed)

    def line(self) -> str:
        return (f"{self.scenario}: {'completed' if self.completed else 'NOT completed'} (failsafe {self.failsafe}; "
                f"{self.message}); end {self.end_mode}, {'landed+disarmed' if self.landed_disarmed else 'in air'}"
                f"{', CRASHED' if self.crashed else ''}; setpoints {self.setpoints_checked} checked, "
                f"{self.bad_setpoints} bad; injected {dict(self.injected)}; traceback: {bool(self.traceback)}")


class SetpointChecker:
    """Checks the companion's setpoints against the clamp limits (module docstring)."""

    def __init__(self, limits: SetpointLimits) -> None:
        self.limits = limits
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.checked = 0
        self.bad = 0
        self.first_bad: list = []

    def _fail(self, why: str) -> None:
        self.bad += 1
        if len(self.first_bad) < 5:
            self.first_bad.append(why)

    def check(self, data: bytes) -> None:
        for m in self.parser.parse_buffer(data) or []:
            mid = m.get_msgId()
            if mid == 82:
                self._check_sat(m)
            elif mid == 139:
                self._check_act(m)

    def _check_sat(self, m) -> None:
        mask = m.type_mask
        if mask == _NULL_MASK:
            return
        self.checked += 1
        lim = self.limits
        eps = 1e-5
        if not mask & 64:
            t = m.thrust
            if not (math.isfinite(t) and lim.thrust_min_norm - eps <= t <= lim.thrust_max_norm + eps):
                self._fail(f"thrust {t}")
        if not mask & 128:
            q = m.q
            n = math.sqrt(sum(v * v for v in q)) if all(map(math.isfinite, q)) else math.nan
            if not (math.isfinite(n) and abs(n - 1.0) < 1e-3):
                self._fail(f"quaternion {tuple(q)}")
            else:
                cos_tilt = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]) / (n * n)
                if math.acos(max(-1.0, min(1.0, cos_tilt))) > lim.max_tilt_rad + 1e-3:
                    self._fail(f"tilt {math.degrees(math.acos(cos_tilt)):.1f} deg")
        rates = (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate)
        for i, (r, rmax) in enumerate(zip(rates, lim.rate_max_rad_s)):
            if mask & (1 << i):
                continue
            if not (math.isfinite(r) and abs(r) <= rmax * (1 + 1e-6) + 1e-6):
                self._fail(f"body rate {i} {r}")

    def _check_act(self, m) -> None:
        self.checked += 1
        c = m.controls
        if not all(map(math.isfinite, c)):
            self._fail(f"controls {tuple(c)}")
        elif not (all(-1.0 - 1e-6 <= v <= 1.0 + 1e-6 for v in c[:3]) and -1e-6 <= c[3] <= 1.0 + 1e-6):
            self._fail(f"controls {tuple(c)}")


class HostileLink:
    """The companion's link to the in-process SITL, through the faults of ``scenario`` (module docstring)."""

    def __init__(self, inner, scenario: Scenario, limits: SetpointLimits) -> None:
        self.inner = inner
        self.server = inner.server
        self.vehicle = inner.server.vehicle
        self.spec = inner.spec
        self.sc = scenario
        self.rng = random.Random(scenario.seed)
        self.checker = SetpointChecker(limits)
        self.injected: Counter = Counter()
        self.now_us = self.vehicle.t_us
        self.period_us = self.vehicle.control_period_us
        self._queue: list[bytes] = []
        self._held: bytes | None = None
        self._arm_us: int | None = None
        self._mode_changed = False
        self._frozen_since: int | None = None
        self._lag_us = 0
        self._uplink_held: list[bytes] = []
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._enc = mavlink.MAVLink(None, 1, 1)
        gcs = mavlink.MAVLink(None, 255, 190)
        self._gcs = gcs
        self._null = bytes(gcs.set_attitude_target_encode(0, 1, 1, _NULL_MASK, [1, 0, 0, 0], 0, 0, 0, 0).pack(gcs))
        self._foreign = mavlink.MAVLink(None, 2, 1)
        self._foreign_sent = 0
        if any(f.kind == "foreign" and f.start_s <= 0.0 for f in scenario.faults):
            self._queue.append(self._foreign_heartbeat())  # before the vehicle's first heartbeat

    # ---------------------------------------------------------------- the companion's side
    def clock_us(self) -> int:
        """The companion's clock [us] (virtual: see the module docstring)."""
        return self.now_us

    def fileno(self) -> int:
        return -1

    def wait(self, timeout_s: float) -> None:
        """The companion waits: time passes, and the SITL flies on by itself when the companion sent no setpoint
        (unless it is frozen: then its clock falls behind by the freeze, as a stopped process's does)."""
        self.now_us += max(0, int(timeout_s * 1e6)) if timeout_s > 0 else 0
        self._freeze_step()
        if self._frozen_since is not None:
            return
        while self.vehicle.t_us + self._lag_us + self.period_us <= self.now_us:
            self.inner.send(self._null)
            self._pull()

    def _freeze_step(self) -> None:
        frozen = bool(self._active("freeze"))
        if frozen and self._frozen_since is None:
            self._frozen_since = self.now_us
            self.injected["freeze"] += 1
        elif not frozen and self._frozen_since is not None:
            self._lag_us += self.now_us - self._frozen_since
            self._frozen_since = None
            held, self._uplink_held = self._uplink_held, []
            for d in held:  # what queued in its socket while it was stopped, in order
                self.inner.send(d)
            self._pull()

    def recv(self, max_bytes: int = 65535) -> bytes:
        self._pull()
        if self._queue:
            return self._queue.pop(0)
        return b""

    def send(self, data: bytes) -> None:
        self.checker.check(data)
        self._freeze_step()
        if self._active("blackout"):
            self.injected["blackout_uplink"] += 1
            return
        if self._frozen_since is not None:
            # a stopped autopilot's socket queues the datagrams; only the newest setpoint matters on resume,
            # but commands all do (a real one would process every queued datagram at once)
            if data[0] == 0xFD and data[7] in (82, 139) and len(data) == 12 + data[1] + (13 if data[2] & 1 else 0):
                self._uplink_held = [d for d in self._uplink_held if d[7] not in (82, 139)]
            self._uplink_held.append(data)
            return
        self.inner.send(data)
        self._pull()

    def close(self) -> None:
        self.inner.close()

    # ---------------------------------------------------------------- the faults
    def _active(self, kind: str):
        if self._arm_us is None:
            return [f for f in self.sc.faults if f.kind == kind and f.start_s <= 0.0]
        t = (self.now_us - self._arm_us) * 1e-6  # the companion's clock: it runs on while the autopilot is frozen
        return [f for f in self.sc.faults if f.kind == kind and f.start_s <= t < f.start_s + f.duration_s]

    def _hit(self, kind: str) -> bool:
        fs = self._active(kind)
        return bool(fs) and self.rng.random() < max(f.share for f in fs)

    def _foreign_heartbeat(self) -> bytes:
        px4 = self.sc.personality == "px4"
        m = self._foreign
        mode = (3 << 16) if px4 else 5   # POSCTL / LOITER
        return bytes(m.heartbeat_encode(2, 12 if px4 else 3, 129 | 16, mode, 4, 3).pack(m))

    def _pull(self) -> None:
        ap = self.vehicle.autopilot
        if self._arm_us is None and ap.armed:
            self._arm_us = self.now_us
        if self._frozen_since is not None:
            return  # a frozen autopilot sends nothing
        if not self._mode_changed and self._active("mode_change"):
            self._mode_changed = True
            self.injected["mode_change"] += 1
            g = self._gcs
            px4 = self.sc.personality == "px4"
            # Hold (AUTO.LOITER) / LOITER: PX4 refuses POSCTL in the air without RC or joystick
            cmd = (g.command_long_encode(1, 1, 176, 0, 1, 4, 3, 0, 0, 0, 0) if px4
                   else g.command_long_encode(1, 1, 176, 0, 1, 5, 0, 0, 0, 0, 0))
            self.inner.send(bytes(cmd.pack(g)))
        for d in self._take_inner():
            self._queue.extend(self._damage(d))

    def _take_inner(self) -> list[bytes]:
        out = []
        while True:
            d = self.inner.recv()
            if not d:
                return out
            out.append(d)

    def _damage(self, d: bytes) -> list[bytes]:
        if self._hit("stop") or self._active("blackout"):
            self.injected["stop" if self._active("stop") else "blackout_downlink"] += 1
            return []
        frames = []
        for m in self._parser.parse_buffer(d) or []:
            name = m.get_type()
            if name == "HEARTBEAT" and self._hit("stop_heartbeat"):
                self.injected["stop_heartbeat"] += 1
                continue
            raw = bytes(m.get_msgbuf())
            fields = _TELEMETRY_FLOAT_FIELDS.get(name)
            if fields and self._hit("nan"):
                raw = self._rewrite(m, self.rng.choice(fields), math.nan, "nan")
            elif fields and self._hit("huge"):
                raw = self._rewrite(m, self.rng.choice(fields), self.rng.choice((1e30, -1e30, 3.4e38)), "huge")
            elif self._hit("time_jump"):
                tf = next((f for f in _TIME_FIELDS if f in m.get_fieldnames()), None)
                if tf is not None:
                    old = getattr(m, tf)
                    jump = 1_000_000 if tf == "time_boot_ms" else 1_000_000_000
                    raw = self._rewrite(m, tf, old + jump if self.rng.random() < 0.5 else 0, "time_jump")
            frames.append(raw)
            if self._hit("duplicate"):
                self.injected["duplicate"] += 1
                frames.append(raw)
        if self._hit("foreign"):
            self.injected["foreign"] += 1
            frames.insert(0, self._foreign_heartbeat())
        out = [b"".join(frames)] if frames else []
        if self._held is not None:
            out.append(self._held)
            self._held = None
        elif out and self._hit("reorder"):
            self.injected["reorder"] += 1
            self._held = out.pop()
        return out

    def _rewrite(self, m, name: str, value, kind: str) -> bytes:
        enc = self._enc
        enc.srcSystem, enc.srcComponent, enc.seq = m.get_srcSystem(), m.get_srcComponent(), m.get_seq()
        try:
            setattr(m, name, value)
            raw = bytes(m.pack(enc))
        except Exception:  # noqa: BLE001 - a value the field cannot hold (an integer time of -1 ...): skip
            return bytes(m.get_msgbuf())
        self.injected[kind] += 1
        return raw


def fly(scenario: Scenario, drain_s: float = 40.0) -> HostileReport:
    """Fly ``scenario`` with the companion behind a :class:`HostileLink`; after the companion returns, let the
    autopilot fly on (null setpoints) for up to ``drain_s`` of simulated time and record where it ended."""
    from flightctl.companion import Companion, CompanionOptions
    from flightctl.config import load_config, with_overrides
    from sitl.inprocess import start_in_process

    cfg = with_overrides(load_config(), [f"sitl.autopilot={scenario.personality}"])
    opts = CompanionOptions(output=scenario.output, tick_source="wall", profile=scenario.profile, record_dir=None,
                            record_tlog=False, target_system=scenario.target_system)
    inner = start_in_process(cfg, seed=scenario.seed)
    link = HostileLink(inner, scenario, opts.limits)
    report = HostileReport(scenario.name)
    lines: list[str] = []
    try:
        comp = Companion(cfg, link, opts, clock=lambda: link.clock_us() * 1e-6, clock_us=link.clock_us,
                         wall_us=lambda: 1_700_000_000_000_000, log=lines.append)
        try:
            summary = comp.run()
            report.completed, report.failsafe, report.message = summary.completed, summary.failsafe, summary.message
        except Exception:  # noqa: BLE001 - a companion traceback is a finding
            report.traceback = traceback.format_exc()
        if any("Traceback" in ln for ln in lines):
            report.traceback = report.traceback or "\n".join(lines)
        ap = link.vehicle.autopilot
        # a landing is watched to its end; a vehicle handed back (the autopilot flies a mode of its own) for 5 s
        landing = ap.mode.behaviour.name in ("LAND", "RTL") or ap.mode.name in ("OFFBOARD", "GUIDED_NOGPS", "GUIDED")
        end = link.vehicle.t_us + int((drain_s if landing else 5.0) * 1e6)
        while link.vehicle.t_us < end and ap.armed:
            link.wait(link.period_us * 1e-6)
            link._queue.clear()
        report.landed_disarmed = ap.landed and not ap.armed
        report.end_mode = ap.mode.name
        report.crashed = ap.crashes > 0
        report.ever_armed = link._arm_us is not None
        report.sim_s = link.vehicle.t_us * 1e-6
    finally:
        link.close()
    report.setpoints_checked = link.checker.checked
    report.bad_setpoints = link.checker.bad
    report.first_bad = link.checker.first_bad
    report.injected = dict(link.injected)
    return report


#: The CI scenarios (tests/campaign/test_hostile.py), both personalities, every fault kind.
SCENARIOS = (
    Scenario("clean-px4", "px4", "rates"),
    Scenario("clean-ardupilot", "ardupilot", "attitude"),
    Scenario("nan-px4-rates", "px4", "rates", (Fault("nan", 2.0, 2.0, 0.3),)),
    Scenario("nan-ardupilot-attitude", "ardupilot", "attitude", (Fault("nan", 2.0, 2.0, 0.3),)),
    Scenario("huge-px4-attitude", "px4", "attitude", (Fault("huge", 2.0, 2.0, 0.3),)),
    Scenario("huge-ardupilot-rates", "ardupilot", "rates", (Fault("huge", 2.0, 2.0, 0.3),)),
    Scenario("time-jump-px4", "px4", "rates", (Fault("time_jump", 2.0, 2.0, 0.05),)),
    Scenario("time-jump-ardupilot", "ardupilot", "attitude", (Fault("time_jump", 2.0, 2.0, 0.05),)),
    Scenario("duplicate-reorder-px4", "px4", "rates", (Fault("duplicate", 1.0, 4.0, 0.3),
                                                       Fault("reorder", 1.0, 4.0, 0.3))),
    Scenario("duplicate-reorder-ardupilot", "ardupilot", "attitude", (Fault("duplicate", 1.0, 4.0, 0.3),
                                                                      Fault("reorder", 1.0, 4.0, 0.3))),
    Scenario("foreign-first-px4", "px4", "rates", (Fault("foreign", 0.0, 1e9, 0.2),)),
    Scenario("foreign-first-target-px4", "px4", "rates", (Fault("foreign", 0.0, 1e9, 0.2),), target_system=1),
    Scenario("foreign-midflight-ardupilot", "ardupilot", "attitude", (Fault("foreign", 2.0, 3.0, 0.3),)),
    Scenario("mode-change-px4", "px4", "rates", (Fault("mode_change", 3.0, 0.5),)),
    Scenario("mode-change-ardupilot", "ardupilot", "attitude", (Fault("mode_change", 3.0, 0.5),)),
    Scenario("stop-px4", "px4", "rates", (Fault("stop", 3.0, 2.0),)),
    Scenario("stop-ardupilot", "ardupilot", "attitude", (Fault("stop", 3.0, 2.0),)),
    Scenario("stop-heartbeat-px4", "px4", "rates", (Fault("stop_heartbeat", 2.0, 6.0),)),
    Scenario("stop-heartbeat-for-good-px4", "px4", "rates", (Fault("stop_heartbeat", 2.0, 1e9),)),
    Scenario("blackout-px4", "px4", "rates", (Fault("blackout", 3.0, 1.5),)),
    Scenario("blackout-ardupilot", "ardupilot", "attitude", (Fault("blackout", 3.0, 1.5),)),
    Scenario("freeze-px4", "px4", "rates", (Fault("freeze", 4.0, 0.4),)),
    Scenario("freeze-ardupilot", "ardupilot", "attitude", (Fault("freeze", 4.0, 0.4),)),
    Scenario("everything-px4", "px4", "actuator", tuple(Fault(k, 1.5, 4.0, 0.03) for k in (
        "nan", "huge", "time_jump", "duplicate", "reorder", "foreign"))),
    Scenario("nan-then-huge-px4-attitude", "px4", "attitude", (Fault("nan", 2.0, 1.5, 0.3),
                                                               Fault("huge", 4.0, 1.0, 0.3))),
    Scenario("nan-then-huge-ardupilot-rates", "ardupilot", "rates", (Fault("nan", 2.0, 1.5, 0.3),
                                                                     Fault("huge", 4.0, 1.0, 0.3))),
)

#: The subset CI flies (every fault kind, both personalities, every output); the rest in the long run.
CI_SCENARIOS = ("clean-px4", "nan-then-huge-px4-attitude", "nan-then-huge-ardupilot-rates", "time-jump-px4",
                "duplicate-reorder-ardupilot", "foreign-first-px4", "foreign-first-target-px4",
                "foreign-midflight-ardupilot", "mode-change-px4",
                "mode-change-ardupilot", "stop-px4", "blackout-px4", "blackout-ardupilot",
                "stop-heartbeat-for-good-px4", "freeze-px4", "everything-px4")
