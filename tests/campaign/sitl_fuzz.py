"""The SITL fuzzer: hostile datagrams into the bundled SITL, with the checks of the reliability campaign.

Two targets:

* :func:`fuzz_sans_io` feeds the sans-IO endpoint (:class:`sitl.endpoint.VehicleEndpoint` on a
  :class:`sitl.vehicle.SimVehicle`), or with ``lockstep=True`` the in-process lockstep server
  (:class:`sitl.server.SitlServer` with a memory link, whose dispatch advances time on setpoints). Time is
  simulated, so a run is deterministic for its seed.
* :func:`fuzz_udp` sends datagrams over loopback UDP to a ``python -m sitl`` process running in real time.

Checks (a :class:`FuzzReport`):

* **deaths**: an exception out of the SITL (sans-IO), or the process exiting (UDP); the run goes on with a
  fresh SITL and records the first datagram that killed it;
* **handler errors**: messages whose handler raised and that the endpoint dropped (the SITL survives them since
  F1, but each is a bug);
* **NaN in physics**: a non-finite rotor command, wind or state handed to the rigid-body integrator;
* **heartbeat silence**: the longest gap between HEARTBEATs, against 1.5 s (simulated time sans-IO, wall time over
  UDP), except while an accepted SET_MESSAGE_INTERVAL has changed the HEARTBEAT interval (then the limit is that
  interval).
"""

from __future__ import annotations

import math
import time
import traceback
from dataclasses import dataclass, field

from tests.campaign.frames import frame_stream

__all__ = ["FuzzReport", "fuzz_sans_io", "fuzz_udp", "HEARTBEAT_LIMIT_S", "frame_ids"]

HEARTBEAT_LIMIT_S = 1.5
_NULL_SETPOINT_MASK = 0xC7  # attitude, rates and thrust ignored: advances lockstep, applies nothing


@dataclass
class FuzzReport:
    """Outcome of one fuzz run (see the module docstring for the checks)."""

    personality: str
    target: str
    seed: int
    frames: int = 0
    kinds: dict = field(default_factory=dict)
    deaths: int = 0
    first_death: str = ""
    first_death_frame: str = ""
    handler_errors: int = 0
    nan_to_physics: int = 0
    max_heartbeat_gap_s: float = 0.0
    heartbeat_violations: int = 0
    sim_s: float = 0.0
    armed_s: float = 0.0
    max_alt_m: float = 0.0
    wall_s: float = 0.0
    counters: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """All checks passed."""
        return not (self.deaths or self.handler_errors or self.nan_to_physics or self.heartbeat_violations)

    def line(self) -> str:
        """A one-line summary."""
        return (f"{self.personality:9s} {self.target:8s} seed {self.seed}: {self.frames} frames "
                f"({', '.join(f'{k} {n}' for k, n in sorted(self.kinds.items()))}), deaths {self.deaths}, "
                f"handler errors {self.handler_errors}, NaN to physics {self.nan_to_physics}, longest heartbeat "
                f"gap {self.max_heartbeat_gap_s:.3f} s (violations {self.heartbeat_violations}), "
                f"{self.sim_s:.0f} s simulated ({self.armed_s:.0f} s armed, up to {self.max_alt_m:.1f} m) in "
                f"{self.wall_s:.1f} s")


def frame_ids(datagram: bytes) -> list[int]:
    """Message ids of the (well-formed, unsigned or signed) MAVLink 2 frames in one of the SITL's datagrams."""
    ids = []
    i, n = 0, len(datagram)
    while i + 10 <= n and datagram[i] == 0xFD:
        ln, inc = datagram[i + 1], datagram[i + 2]
        ids.append(datagram[i + 7] | (datagram[i + 8] << 8) | (datagram[i + 9] << 16))
        i += 12 + ln + (13 if inc & 1 else 0)
    return ids


class _HeartbeatWatch:
    """Longest gap between HEARTBEATs, and gaps over the limit while the interval is the default."""

    def __init__(self, default_iv_us: int) -> None:
        self.default_iv_us = default_iv_us
        self.last_us = 0
        self.iv_us = default_iv_us
        self.max_gap_us = 0
        self.violations = 0
        self._in_violation = False

    def reset(self, now_us: int) -> None:
        self.last_us = now_us
        self.iv_us = self.default_iv_us
        self._in_violation = False

    def limit_us(self) -> float:
        iv = self.iv_us
        if iv == self.default_iv_us:
            return HEARTBEAT_LIMIT_S * 1e6
        if iv <= 0:
            return math.inf  # stopped by a valid command
        return max(HEARTBEAT_LIMIT_S * 1e6, 1.1 * iv + 10_000)

    def update(self, now_us: int, sent: bool, iv_us: int) -> None:
        if iv_us != self.iv_us:  # an accepted SET_MESSAGE_INTERVAL changed it: measure from here
            self.iv_us = iv_us
            self.last_us = now_us
        if sent:
            self.max_gap_us = max(self.max_gap_us, now_us - self.last_us) if self.iv_us == self.default_iv_us \
                else self.max_gap_us
            self.last_us = now_us
            self._in_violation = False
            return
        if now_us - self.last_us > self.limit_us() and not self._in_violation:
            self.violations += 1
            self._in_violation = True
            if self.iv_us == self.default_iv_us:
                self.max_gap_us = max(self.max_gap_us, now_us - self.last_us)


class _SansIoTarget:
    """A vehicle with the endpoint (or the lockstep in-process server), NaN guard on the integrator."""

    def __init__(self, cfg, seed: int, lockstep: bool, report: FuzzReport) -> None:
        from sitl.endpoint import VehicleEndpoint
        from sitl.server import SitlServer
        from sitl.vehicle import SimVehicle

        self.report = report
        self.lockstep = lockstep
        if lockstep:
            self.server = SitlServer(cfg, lockstep=True, speed=0.0, udp_links=[], tcp_port=0, seed=seed,
                                     stats_interval_s=0.0, memory_links=[("fuzz", "onboard")])
            self.server.start_in_process()
            self.vehicle = self.server.vehicle
            self.ep = self.server.links[0].endpoint
        else:
            self.server = None
            self.vehicle = SimVehicle(cfg, seed=seed)
            self.ep = VehicleEndpoint(self.vehicle, cfg.sitl.streams.onboard, name="fuzz")
        self._guard_integrator()
        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        self.personality = cfg.sitl.autopilot
        self._mav = mavlink.MAVLink(None, 255, 190)
        self._hover = self.vehicle.params["hover_thrust"]
        self._null = bytes(mavlink.MAVLink(None, 255, 190).set_attitude_target_encode(
            0, 1, 1, _NULL_SETPOINT_MASK, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0).pack(
            mavlink.MAVLink(None, 255, 190)))

    def _guard_integrator(self) -> None:
        dyn = self.vehicle.dyn
        step = dyn.step
        report = self.report

        def guarded(rotor, wind, dt_s):
            if not (all(map(math.isfinite, rotor)) and all(map(math.isfinite, wind))
                    and all(map(math.isfinite, dyn.x))):
                report.nan_to_physics += 1
            step(rotor, wind, dt_s)

        dyn.step = guarded

    def pilot(self, k: int) -> bytes:
        """The frames of a companion that flies this vehicle (k-th period of a flying episode): PX4 streams
        attitude setpoints, switches to OFFBOARD and arms after 1.25 s; ArduPilot switches to GUIDED_NOGPS and
        arms at once, and again each second it finds the vehicle disarmed. Thrust holds 2 m with a P-D law on the true altitude (this is a fuzz harness, not a
        controller), so the hostile datagrams hit a vehicle in the air."""
        mav = self._mav
        v = self.vehicle
        out = []
        px4 = self.personality == "px4"
        # (ArduPilot stays on the ground for its 2.5 s arming delay and spool-up, where a hostile disarm is
        # accepted: like a companion, the pilot arms again while the vehicle is disarmed)
        if (px4 and k == 250) or (not px4 and (k == 0 or (k % 200 == 0 and not v.autopilot.armed))):
            out.append(mav.command_long_encode(1, 1, 176, 0, 1, 6 if px4 else 20, 0, 0, 0, 0, 0))
            out.append(mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        alt, climb = -v.dyn.x[2], -v.dyn.x[5]
        err = 2.0 - alt
        if px4:
            thrust = min(max(self._hover + 0.08 * err - 0.1 * climb, 0.0), 1.0)
        else:
            thrust = min(max(0.5 + 0.2 * err - 0.1 * climb, 0.0), 1.0)
        out.append(mav.set_attitude_target_encode(0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, thrust))
        return b"".join(bytes(m.pack(mav)) for m in out)

    def hb_interval_us(self) -> int:
        return self.ep.interval_us(0)

    def feed(self, data: bytes, pilot: bytes = b"") -> bool:
        """One hostile datagram (and the pilot's frames), then (sans-IO) one control period or (lockstep) the
        pilot's setpoint or a null setpoint; True if a HEARTBEAT went out."""
        if self.lockstep:
            self.server.memory_input("fuzz", data)
            self.server.memory_input("fuzz", pilot or self._null)
            out = self.server.memory_output("fuzz")
        else:
            v, ep = self.vehicle, self.ep
            ep.receive(data, v.t_us)
            if pilot:
                ep.receive(pilot, v.t_us)
            v.step_period()
            for ev in v.pop_events():
                ep.statustext(ev)
            ep.poll(v.t_us)
            out = ep.data_to_send()
        return any(0 in frame_ids(d) for d in out)


def fuzz_sans_io(personality: str, n_frames: int, seed: int, *, lockstep: bool = False,
                 episode_frames: int = 2000, cfg=None) -> FuzzReport:
    """Feed ``n_frames`` hostile datagrams (:func:`tests.campaign.frames.frame_stream`) to the SITL in simulated
    time, one per control period, on a fresh vehicle every ``episode_frames``; returns the report.

    Parameters
    ----------
    personality : {'px4', 'ardupilot'}
    n_frames : int
        Datagrams to send.
    seed : int
        Seed of the datagrams and of the simulation noise.
    lockstep : bool, optional
        Through the in-process lockstep server instead of the bare endpoint.
    episode_frames : int, optional
        Datagrams per vehicle (a fresh one then starts, so a terminated or crashed vehicle does not end coverage).
    cfg : Config, optional
        Base configuration (default: the project's params).
    """
    from flightctl.config import load_config, with_overrides

    base = load_config() if cfg is None else cfg
    cfg = with_overrides(base, [f"sitl.autopilot={personality}"])
    report = FuzzReport(personality, "lockstep" if lockstep else "sans-io", seed)
    t0 = time.monotonic()
    target = watch = None
    sim_us = 0
    for k, (kind, data) in enumerate(frame_stream(seed, n_frames)):
        if target is None or k % episode_frames == 0:
            if target is not None:
                sim_us += target.vehicle.t_us
                _collect(report, target)
            target = _SansIoTarget(cfg, seed + k, lockstep, report)
            watch = _HeartbeatWatch(target.hb_interval_us())
            watch.reset(target.vehicle.t_us)
        report.frames += 1
        report.kinds[kind] = report.kinds.get(kind, 0) + 1
        k_ep = k % episode_frames
        flying = (k // episode_frames) % 2 == 0  # every other episode flies; the others stay on the ground
        try:
            sent = target.feed(data, target.pilot(k_ep) if flying else b"")
        except Exception:  # noqa: BLE001 - a death: record it and go on with a fresh SITL
            report.deaths += 1
            if not report.first_death:
                report.first_death = traceback.format_exc(limit=6)
                report.first_death_frame = data.hex()
            sim_us += target.vehicle.t_us
            _collect(report, target)
            target = _SansIoTarget(cfg, seed + k + 1, lockstep, report)
            watch = _HeartbeatWatch(target.hb_interval_us())
            watch.reset(target.vehicle.t_us)
            continue
        v = target.vehicle
        watch.update(v.t_us, sent, target.hb_interval_us())
        if v.autopilot.armed:  # coverage: the fuzz must also fly the vehicle, not only talk to it on the ground
            report.armed_s += v.control_period_us * 1e-6
            report.max_alt_m = max(report.max_alt_m, -v.dyn.x[2])
        report.max_heartbeat_gap_s = max(report.max_heartbeat_gap_s, watch.max_gap_us * 1e-6)
        if watch.violations:
            report.heartbeat_violations += watch.violations
            watch.violations = 0
    if target is not None:
        sim_us += target.vehicle.t_us
        _collect(report, target)
    report.sim_s = sim_us * 1e-6
    report.wall_s = time.monotonic() - t0
    return report


def _collect(report: FuzzReport, target: _SansIoTarget) -> None:
    c = target.ep.counters
    counts = c.as_dict()
    report.handler_errors += counts.get("handler_errors", 0)
    for name, n in counts.items():
        report.counters[name] = report.counters.get(name, 0) + n
        setattr(c, name, 0)  # collected once, even if collected again after a death


def fuzz_udp(personality: str, n_frames: int, seed: int, *, rate_hz: float = 400.0, timeout_s: float = 60.0,
             python: str | None = None, cwd: str | None = None) -> FuzzReport:
    """Send ``n_frames`` hostile datagrams at ``rate_hz`` over loopback UDP to a ``python -m sitl`` process (real
    time); check it stays alive and keeps its heartbeat (wall time); stop it (SIGTERM, then kill) at the end."""
    import os
    import socket
    import subprocess
    import sys
    import tempfile

    report = FuzzReport(personality, "udp", seed)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.0)
    port = sock.getsockname()[1]
    env = dict(os.environ)
    if cwd:
        env["PYTHONPATH"] = cwd + os.pathsep + env.get("PYTHONPATH", "")
    errlog = tempfile.TemporaryFile()  # a file, not a pipe: a chatty SITL must not block on a full pipe
    proc = subprocess.Popen([python or sys.executable, "-m", "sitl", "--autopilot", personality, "--udp-out",
                             f"127.0.0.1:{port},onboard", "--seed", str(seed), "-q"], cwd=cwd, env=env,
                            stdout=subprocess.DEVNULL, stderr=errlog)
    t0 = time.monotonic()
    try:
        server = None
        deadline = t0 + timeout_s
        while server is None and time.monotonic() < deadline and proc.poll() is None:  # learn its address
            try:
                _, server = sock.recvfrom(65535)
            except BlockingIOError:
                time.sleep(0.01)
        if server is None:
            report.deaths = 1
            report.first_death = "no datagram from the SITL before the timeout"
            return report
        last_hb = time.monotonic()
        hb_asked = False  # a valid SET_MESSAGE_INTERVAL for HEARTBEAT was sent: silence may be legitimate
        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        mine = mavlink.MAVLink(None)
        mine.robust_parsing = True
        period = 1.0 / rate_hz
        nxt = time.monotonic()
        frames = frame_stream(seed, n_frames)
        done = False
        while not done:
            now = time.monotonic()
            if now > deadline:
                report.first_death = report.first_death or "timed out"
                break
            if proc.poll() is not None:
                report.deaths += 1
                report.first_death = report.first_death or f"exited {proc.returncode}"
                break
            while now >= nxt:
                try:
                    kind, data = next(frames)
                except StopIteration:
                    done = True
                    break
                sock.sendto(data, server)
                if not hb_asked:
                    hb_asked = _asks_heartbeat_interval(mine, data)
                report.frames += 1
                report.kinds[kind] = report.kinds.get(kind, 0) + 1
                nxt += period
            while True:
                try:
                    d, _ = sock.recvfrom(65535)
                except BlockingIOError:
                    break
                if 0 in frame_ids(d):
                    t = time.monotonic()
                    report.max_heartbeat_gap_s = max(report.max_heartbeat_gap_s, t - last_hb)
                    last_hb = t
            if time.monotonic() - last_hb > HEARTBEAT_LIMIT_S and not hb_asked:
                report.heartbeat_violations += 1
                last_hb = time.monotonic()
            time.sleep(min(period, 0.002))
        if proc.poll() is not None and not report.deaths:
            report.deaths += 1
            report.first_death = f"exited {proc.returncode}"
    finally:
        report.wall_s = time.monotonic() - t0
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5.0)
        errlog.seek(0)
        err = errlog.read().decode(errors="replace")
        errlog.close()
        dropped = err.count("failed; dropped")  # a handler error the SITL survived (logged once per link)
        if dropped:
            report.handler_errors += dropped
            report.first_death = report.first_death or err[-2000:]
        if err.count("Traceback") > dropped and not report.deaths:  # any other traceback: it stopped serving
            report.deaths += 1
            report.first_death = err[-2000:]
        sock.close()
    return report


def _asks_heartbeat_interval(parser, data: bytes) -> bool:
    """True if ``data`` holds a valid COMMAND_LONG / COMMAND_INT SET_MESSAGE_INTERVAL naming HEARTBEAT (0)."""
    try:
        msgs = parser.parse_buffer(data) or []
    except Exception:  # noqa: BLE001 - our own hostile bytes; pymavlink may refuse them any way it likes
        return False
    return any(m.get_msgId() in (75, 76) and m.command == 511 and m.param1 == 0.0 for m in msgs)
