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
* **The study's side is the companion itself**: the lockstep driver (:class:`flightctl.companion.Companion`,
  ``tick_source='telemetry'``) running a :class:`flightctl.session.flight.FlightSession` with ``actuator``
  output (the paper's U1..U4, normalised by :func:`flightctl.control.mapping.actuator_controls`, clamped and
  sent as SET_ACTUATOR_CONTROL_TARGET) and the failsafe off. There is no second sequence or tick loop here:
  this module only reads the SITL's truth at each mission tick (before the setpoint that advances it) and its
  mixer's applied U after it, and ends the run after ``duration_s`` of mission time (or where the flight
  itself ends: landed and disarmed).

Time is simulation time throughout (integer microseconds); nothing here reads a clock or opens a socket.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from flightctl.companion import Companion, CompanionOptions
from flightctl.records import RunRecord
from sitl.inprocess import start_in_process

__all__ = ["simulate_mavlink", "MavlinkRunError"]


class MavlinkRunError(RuntimeError):
    """The SITL refused or never confirmed a step of the pre-flight sequence (the message says which)."""


def simulate_mavlink(cfg, estimator: str, switching: str | None, scenario, name: str = "") -> RunRecord:
    """Fly one mission of the study over the MAVLink path against the in-process lockstep SITL (module
    docstring) and return its per-tick record, from the first tick after mission time 0.

    Parameters
    ----------
    cfg : Config (flightctl.config); its SITL personality is forced to PX4 (actuator controls are PX4's).
    estimator : 'kf' | 'measured' | 'sensor_ekf' (:mod:`flightctl.estimation.names`).  switching : 'sign' | 'sat' | 'super_twisting' | None (params).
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
        run = _LockstepRun(cfg, link, estimator, switching, scenario.profile, n_ticks)
        run.fly()
    finally:
        link.close()
    c = run.cols
    a = {k: np.asarray(v, dtype=float) for k, v in c.items() if k not in ("sat", "ydes")}
    x_all = a["x"].reshape(-1, 12)
    core = run.session.core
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
              "mission_t0_us": run.session.mission_t0_us, "rejected": dict(core.estimator.rejected)},
    )


class _Flown(Exception):
    """The run's mission ticks are flown (not a failure: ends the driver's loop)."""


class _LockstepRun(Companion):
    """The companion's lockstep driver on the in-process link (module docstring), with the SITL's truth and
    mixer recorded at each mission tick and the run ended after ``n_ticks`` of them."""

    def __init__(self, cfg, link, estimator: str, switching: str | None, profile: str | None, n_ticks: int) -> None:
        opts = CompanionOptions(output="actuator", tick_source="telemetry", estimator=estimator, profile=profile,
                                switching=switching, failsafe_enabled=False)
        super().__init__(cfg, link, opts, log=lambda _line: None)
        self.vehicle = link.server.vehicle
        self.n_ticks = n_ticks
        self.cols = {k: [] for k in ("t", "x", "rpos", "reul", "epos", "eeul", "ucmd", "uapp", "sat", "ydes")}

    def _tick(self) -> None:
        s = self.session
        recorded = len(s.records["t"])
        x_now = self.vehicle.dyn.x          # the truth at the tick (the setpoint sent in it simulates a period)
        super()._tick()
        if len(s.records["t"]) == recorded:
            return                          # not a mission tick
        tick, mix, c = s.last_tick[1], self.vehicle.last_mix, self.cols
        out = tick.out
        c["t"].append(tick.t_s)
        c["x"].append(x_now)
        c["rpos"].append(tick.ref.pos_ned_m)
        c["reul"].append(out.euler_des_rad)
        c["epos"].append(tick.est.pos_ned_m)
        c["eeul"].append(tick.est.euler_rad)
        c["ucmd"].append((out.u1_n, out.u2_nm, out.u3_nm, out.u4_nm))
        c["uapp"].append(mix.u_applied)
        c["sat"].append(mix.rotor_sat)
        c["ydes"].append(mix.yaw_desat)
        if len(c["t"]) >= self.n_ticks:
            raise _Flown

    def fly(self) -> None:
        """Fly the pre-flight and then ``n_ticks`` mission ticks (fewer if the flight ends first)."""
        try:
            self.run()
        except _Flown:
            pass
        if not self.session.mission_started:
            raise MavlinkRunError(f"the SITL refused or never confirmed the pre-flight: {self.session.summary.message}")
