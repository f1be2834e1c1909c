"""The study's runner over the MAVLink path: ``simulate(..., Scenario(link='mavlink'))``, ``flightctl study
--link mavlink``.

The default study (:func:`flightctl.simulate.simulate`) hands the core typed samples straight from the sensor
models. A companion flight sees other inputs: telemetry at the streams' rates and phases, rounded to float32
on the wire, a pre-flight on the pad, the SITL autopilot's own handling of the setpoints. This runner gives the
study those inputs, so that its setpoints can be compared with a lockstep companion flight's
(tests/integration/test_study_lockstep.py, issue 4).

What is the SITL and what is the study here
-------------------------------------------
* **The SITL** (unchanged, reused whole): :func:`sitl.inprocess.start_in_process`, the lockstep
  :class:`sitl.server.SitlServer` with one in-process memory link (stream profile 'onboard'), i.e. the truth
  physics, sensors, noise streams (``SeedSequence(seed).spawn(4)``), wind, the emulated PX4 autopilot and
  its telemetry encoders. Its bytes are those of a UDP lockstep flight (tests/integration/test_inprocess.py).
* **The study** (this module): decodes the telemetry with the companion's codec
  (:class:`flightctl.mavlink.codec.Codec`), builds the core as a companion does (:func:`flightctl.companion.flight_core`),
  flies the companion's lockstep pre-flight sequence (restated below without I/O, with the companion's
  defaults), then the mission in ``actuator`` output: the paper's U1..U4, normalised by
  :func:`flightctl.control.mapping.actuator_controls`, clamped by :func:`~flightctl.control.mapping.clamp_setpoint`
  and sent as SET_ACTUATOR_CONTROL_TARGET (float32 controls, which the SITL scales by U_max into its
  mixer). The core is fed back the commanded U and Omega_r = 0, as the companion does (the companion does not
  know the autopilot's mixer). There is no failsafe and no landing wait: the run ends after ``duration_s``
  of mission time.

Pre-flight (the companion's lockstep sequence, :meth:`flightctl.companion.Companion._sequence`): wait for a
heartbeat; request the telemetry rates (:data:`flightctl.companion.STREAMS_US`) and MPC_THR_HOVER; wait for
every needed stream and estimator convergence; stream idle rate setpoints for ``stream_before_offboard_s``;
arm (acknowledged and shown armed by a HEARTBEAT); OFFBOARD (the same); mission time 0 = the period marker
of the tick at which OFFBOARD shows. Each wait looks at its condition on entry and after each tick only, as
the companion does in lockstep. Before mission time 0 the core is fed U = 0.

Time is simulation time throughout (integer microseconds); nothing here reads a clock or opens a socket.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from flightctl.companion import MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_MODE, MAV_RESULT_ACCEPTED, STREAMS_US
from flightctl.companion import CompanionOptions, flight_core, needed_telemetry
from flightctl.control import mapping
from flightctl.mavlink import events as ev
from flightctl.mavlink.codec import Codec
from flightctl.records import RunRecord
from flightctl.types import AttitudeSample, BaroSample, ImuSample, MagSample, PositionSample
from sitl.inprocess import start_in_process

_SAMPLES = (ImuSample, AttitudeSample, PositionSample, BaroSample, MagSample)
_COMMAND_ATTEMPTS = 8          # as the companion's _command
_HOVER_PARAM = "MPC_THR_HOVER"

__all__ = ["simulate_mavlink", "MavlinkRunError"]


class MavlinkRunError(RuntimeError):
    """The SITL refused or never confirmed a step of the pre-flight sequence (the message says which)."""


def simulate_mavlink(cfg, estimator: str, switching: str | None, scenario, name: str = "") -> RunRecord:
    """Fly one mission of the study over the MAVLink path against the in-process lockstep SITL (module
    docstring) and return its per-tick record, from the first tick after mission time 0.

    Parameters
    ----------
    cfg : Config (flightctl.config); its SITL personality is forced to PX4 (actuator controls are PX4's).
    estimator : 'kf' | 'none' | 'raw'.  switching : 'sign' | 'sat' | 'super_twisting' | None (params).
    scenario : :class:`flightctl.simulate.Scenario`: seed (None = ``sim.seed``), wind (None = params),
        noise_scale (a factor on ``sitl.faults.sensor_noise_scale``), duration_s of mission time (None = the
        profile's), profile. ``mass_scale`` must be 1 (the SITL's vehicle has no mass mismatch).

    Returns
    -------
    RunRecord
        Truth states from the SITL's physics (SITL frame: home at the origin), estimates, references, the
        commanded U (``u_cmd``) and the SITL mixer's applied U per mission tick; ``t_s`` is mission time [s].
    """
    if scenario.mass_scale != 1.0:
        raise ValueError("link='mavlink' flies the SITL's vehicle, which has no mass mismatch: mass_scale must be 1")
    sim, sitl = cfg.sim, cfg.sitl
    seed = sim.seed if scenario.seed is None else scenario.seed
    wind_cfg = sim.wind if scenario.wind is None else replace(sim.wind, kind=scenario.wind)
    faults = replace(sitl.faults, sensor_noise_scale=sitl.faults.sensor_noise_scale * scenario.noise_scale)
    cfg = replace(cfg, sim=replace(sim, wind=wind_cfg), sitl=replace(sitl, autopilot="px4", faults=faults))
    profile = cfg.mission.profiles[scenario.profile or cfg.mission.default]
    duration = profile.duration_s if scenario.duration_s is None else scenario.duration_s
    n_ticks = int(round(duration * sim.control_rate_hz))
    link = start_in_process(cfg, seed=seed)
    try:
        run = _LockstepRun(cfg, link, estimator, switching, scenario.profile)
        run.fly(n_ticks)
    finally:
        link.close()
    c = run.cols
    a = {k: np.asarray(v, dtype=float) for k, v in c.items() if k not in ("sat", "ydes")}
    x_all = a["x"].reshape(-1, 12)
    core = run.core
    return RunRecord(
        t_s=a["t"], pos_ned_m=x_all[:, 0:3], vel_ned_m_s=x_all[:, 3:6], euler_rad=x_all[:, 6:9],
        rates_frd_rad_s=x_all[:, 9:12], ref_pos_ned_m=a["rpos"], ref_euler_rad=a["reul"], est_pos_ned_m=a["epos"],
        est_euler_rad=a["eeul"], u_cmd=a["ucmd"], u_applied=a["uapp"],
        rotor_sat=np.asarray(c["sat"], dtype=bool).reshape(-1, 4), yaw_desat=np.asarray(c["ydes"], dtype=bool),
        start_ned_m=np.array(core.profile.start_ned_m, dtype=float),
        target_ned_m=np.array(core.mission.final_goto_target_ned_m, dtype=float),
        heading_ref_rad=math.radians(profile.heading_deg), control_rate_hz=sim.control_rate_hz,
        crashed=run.vehicle.autopilot.crashes > 0,
        meta={"config": name, "estimator": estimator, "switching": switching or cfg.controller.switching,
              "seed": seed, "wind": wind_cfg.kind, "noise_scale": scenario.noise_scale,
              "mass_scale": scenario.mass_scale, "duration_s": duration, "link": "mavlink",
              "mission_t0_us": run.mission_t0_us, "rejected": dict(getattr(core.estimator, "rejected", {}))},
    )


class _LockstepRun:
    """The study's side of one lockstep flight: the companion's sequence and tick, without I/O or failsafe."""

    def __init__(self, cfg, link, estimator: str, switching: str | None, profile: str | None) -> None:
        self.cfg, self.link = cfg, link
        self.vehicle = link.server.vehicle
        self.estimator, self.switching, self.profile = estimator, switching, profile
        self.opts = CompanionOptions(output="actuator", tick_source="telemetry", estimator=estimator)
        # the companion's codec: no BodyRates (nothing here reads them), MagSample for the raw-sensor EKF only
        self.codec = Codec(body_rates=False, mag=estimator == "raw")
        self.core = None
        self.hb = None
        self.acks: dict = {}
        self.params: dict = {}
        self.prearm_ok = None
        self.pending: list = []
        self.last_t_us: dict = {}
        self.newest_t_us = None          # newest sample timestamp [us] (the companion's ap_clock)
        self.origin = None
        self.marker_us = None            # simulation time of the last period marker [us]
        self.streaming = False
        self.mission_started = False
        self.mission_t0_us = None
        self.cols = {k: [] for k in ("t", "x", "rpos", "reul", "epos", "eeul", "ucmd", "uapp", "sat", "ydes")}

    # ------------------------------------------------------------------------------ link
    def _send(self, data: bytes) -> None:
        self.link.send(data)

    def _pump(self) -> None:
        """Decode everything the SITL sent since the last pump (in lockstep: one period's output)."""
        while True:
            data = self.link.recv()
            if not data:
                return
            for e in self.codec.feed(data, datagram=True):
                self._on_event(e)

    def _on_event(self, e) -> None:
        if isinstance(e, _SAMPLES):
            self.last_t_us[type(e).__name__] = e.t_us
            if self.newest_t_us is None or e.t_us >= self.newest_t_us:
                self.newest_t_us = e.t_us
            self.pending.append(e)
        elif isinstance(e, ev.LocalPosition):
            if self.origin is None:
                self.origin = e.pos_ned_m
        elif isinstance(e, ev.Heartbeat):
            if e.is_autopilot:
                self.hb = e
        elif isinstance(e, ev.CommandAck):
            self.acks[e.command] = e
        elif isinstance(e, ev.ParamValue):
            self.params[e.name] = e
        elif isinstance(e, ev.SysStatus):
            self.prearm_ok = e.prearm_ok
        elif isinstance(e, ev.Timesync) and e.tc1_ns == 0:
            self.marker_us = e.ts1_ns // 1000        # lockstep end-of-period marker: one tick is due

    # ------------------------------------------------------------------------------ the tick
    def _tick(self) -> None:
        """One control tick at the last period marker (the companion's lockstep tick, without failsafe)."""
        t_us = self.marker_us
        if self.core is None and self.origin is not None and self.newest_t_us is not None:
            self.core = flight_core(self.cfg, self.estimator, self.profile, "actuator", self.pending, self.origin,
                                    self.newest_t_us, switching=self.switching)
        if self.core is None:
            self._null_setpoint()
            return
        core = self.core
        samples, self.pending = self.pending, []
        core.on_samples(samples)
        tick = core.step(t_us, predict=True)
        out, v = tick.out, self.cfg.vehicle
        if self.mission_started:
            u = (out.u1_n, out.u2_nm, out.u3_nm, out.u4_nm)
            sp = mapping.actuator_setpoint(mapping.actuator_controls(*u, v.u1_max_n, v.u2_max_nm, v.u3_max_nm,
                                                                     v.u4_max_nm), t_us)
        else:
            u = (0.0, 0.0, 0.0, 0.0)
            sp = mapping.rates_setpoint((0.0, 0.0, 0.0), 0.0, t_us)
        sp, _ = mapping.clamp_setpoint(sp, self.opts.limits)
        x_now = self.vehicle.dyn.x          # the truth at t_us (a new list every physics step)
        if self.streaming:
            self._send(self.codec.encode_setpoint(sp))     # the SITL applies it and simulates one period
        else:
            self._null_setpoint()
        core.on_actuators(u, 0.0, t_us)
        if self.mission_started:
            mix = self.vehicle.last_mix
            c = self.cols
            c["t"].append(tick.t_s)
            c["x"].append(x_now)
            c["rpos"].append(tick.ref.pos_ned_m)
            c["reul"].append(out.euler_des_rad)
            c["epos"].append(tick.est.pos_ned_m)
            c["eeul"].append(tick.est.euler_rad)
            c["ucmd"].append(u)
            c["uapp"].append(mix.u_applied)
            c["sat"].append(mix.rotor_sat)
            c["ydes"].append(mix.yaw_desat)

    def _null_setpoint(self) -> None:
        """A tick that streams no setpoint still advances lockstep time (type_mask 0xC7, docs/sitl.md)."""
        t = self.marker_us or 0
        self._send(self.codec.set_attitude_target(t // 1000, 0xC7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0))

    # ------------------------------------------------------------------------------ waiting
    def _wait(self, seconds: float, until=None):
        """Generator: tick until ``until()`` holds (True) or ``seconds`` of simulation time have passed
        (False); ``until`` is looked at on entry and after each tick (the companion's lockstep _run_for)."""
        start = self.marker_us
        while True:
            if until is not None and until():
                return True
            if start is None:
                start = self.marker_us
            if start is not None and self.marker_us - start >= seconds * 1e6:
                return False
            yield

    def _command(self, data: bytes, command: int, what: str, accept):
        """Generator: send a command until acknowledged (the companion's _command), then wait for its effect."""
        step = self.opts.step_timeout_s
        self.acks.pop(command, None)
        for _ in range(_COMMAND_ATTEMPTS):
            self._send(data)
            if (yield from self._wait(step / _COMMAND_ATTEMPTS, lambda: command in self.acks or accept())):
                break
        ack = self.acks.get(command)
        if ack is None:
            if accept():
                return
            raise MavlinkRunError(f"{what}: no COMMAND_ACK within {step:.1f} s")
        if ack.result != MAV_RESULT_ACCEPTED:
            raise MavlinkRunError(f"{what} denied: {ack.result_name}")
        if not (yield from self._wait(step, accept)):
            raise MavlinkRunError(f"{what}: acknowledged but not in effect after {step:.1f} s")

    def _ready(self) -> bool:
        return (all(k in self.last_t_us for k in needed_telemetry(self.estimator)) and self.core is not None
                and bool(self.core.estimator.converged(in_flight=False)))

    def _sequence(self):
        """Generator: the companion's lockstep flight sequence up to mission time 0 (module docstring)."""
        o = self.opts
        if not (yield from self._wait(o.heartbeat_timeout_s, lambda: self.hb is not None)):
            raise MavlinkRunError("no heartbeat from the SITL")
        for mid, us in STREAMS_US.items():
            self._send(self.codec.set_message_interval(mid, us))
        self._send(self.codec.param_request_read(_HOVER_PARAM))     # as the companion's thrust calibration
        yield from self._wait(2.0, lambda: _HOVER_PARAM in self.params)
        if not (yield from self._wait(o.telemetry_timeout_s, self._ready)):
            raise MavlinkRunError("telemetry incomplete or estimator not converged")
        if self.prearm_ok is False:
            raise MavlinkRunError("the SITL reports pre-arm checks failing")
        self.streaming = True
        yield from self._wait(o.stream_before_offboard_s, None)
        yield from self._command(self.codec.arm(), MAV_CMD_COMPONENT_ARM_DISARM, "arming", lambda: self.hb.armed)
        yield from self._command(self.codec.set_mode_px4("OFFBOARD"), MAV_CMD_DO_SET_MODE, "offboard",
                                 lambda: self.hb.in_offboard)

    def fly(self, n_ticks: int) -> None:
        """Fly the pre-flight, start the mission at the marker OFFBOARD showed at, then ``n_ticks`` mission ticks."""
        for _ in self._sequence():
            self._pump()
            self._tick()
        self.mission_t0_us = self.marker_us
        self.core.start_mission(self.mission_t0_us)
        self.mission_started = True
        for _ in range(n_ticks):
            self._pump()
            self._tick()
