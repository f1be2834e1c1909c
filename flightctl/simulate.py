"""In-process closed loop: the bundled simulator's truth physics and sensors, and the FlightCore on
their measurements, with no MAVLink (the runner of ``flightctl study``).

Timing (docs/model.md §3, §7): physics RK4 at ``sim.physics_rate_hz``, the core at
``sim.control_rate_hz`` (a whole multiple, checked when the params load). At physics step j the
sensors that are due are sampled from the state at time j*h; the samples gathered since the last
control tick are handed to the core at the next tick (so 200 Hz sensors arrive at the tick they were
taken). The rotor commands are held over the control period (zero-order hold). The applied U and
Omega_r of the mixer are fed back to the core as actuator telemetry (docs/model.md §5 step 4).

Randomness: one ``numpy.random.SeedSequence(seed)`` spawns independent streams for the sensors and
the wind, so every configuration of a study sees the same noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from flightctl.core import FlightCore
from flightctl.frames import wrap_pi
from flightctl.records import RunRecord
from flightctl.types import AttitudeSample, BaroSample, ImuSample, PositionSample
from sitl.dynamics import QuadDynamics
from sitl.mixer import Mixer
from sitl.sensors import SensorSuite, specific_force_frd
from sitl.wind import Wind

#: study configurations: name -> (estimator, switching law); the paper's names: ``raw_*`` fly the controller on
#: the raw measurements (estimator ``measured``), ``kf_*`` on the Kalman filters (docs/model.md §7)
CONFIGS = {
    "raw_sign": ("measured", "sign"),
    "kf_sign": ("kf", "sign"),
    "raw_sat": ("measured", "sat"),
    "kf_sat": ("kf", "sat"),
    "kf_sta": ("kf", "super_twisting"),
}


@dataclass(frozen=True)
class Scenario:
    """Options of one simulated flight (the study's command-line options).

    seed : noise seed; wind : None (params) or none|constant|gust|turbulence; noise_scale : factor
    on every sensor sigma; mass_scale : true mass / nominal mass; duration_s : None = the profile's.
    link : 'typed' (default: the core is fed the sensor models' samples directly, no MAVLink) or 'mavlink'
    (the inputs of a lockstep companion flight: the in-process SITL's telemetry decoded by the companion's
    codec, its pre-flight, actuator setpoints; :mod:`flightctl.simulate_mavlink`).
    """

    seed: int | None = None
    wind: str | None = None
    noise_scale: float = 1.0
    mass_scale: float = 1.0
    duration_s: float | None = None
    profile: str | None = None
    link: str = "typed"


LINKS = ("typed", "mavlink")


def simulate(cfg, estimator: str, switching: str, scenario: Scenario = Scenario(), name: str = "") -> RunRecord:
    """Fly one mission in-process and return its per-tick record (true states, estimates, U).

    Parameters
    ----------
    cfg : Config (flightctl.config).
    estimator : 'kf' or 'measured' (the raw measurements; :mod:`flightctl.estimation.names`).  switching : 'sign' | 'sat' | 'super_twisting'.
    scenario : seed, wind, noise and mass-mismatch options; ``scenario.link='mavlink'`` runs
        :func:`flightctl.simulate_mavlink.simulate_mavlink` instead (the record then starts after mission time 0).
    """
    if scenario.link != "typed":
        if scenario.link not in LINKS:
            raise ValueError(f"link must be one of {LINKS}, got {scenario.link!r}")
        from flightctl.simulate_mavlink import simulate_mavlink

        return simulate_mavlink(cfg, estimator, switching, scenario, name)
    sim = cfg.sim
    seed = sim.seed if scenario.seed is None else scenario.seed
    wind_cfg = sim.wind if scenario.wind is None else replace(sim.wind, kind=scenario.wind)
    profile = cfg.mission.profiles[scenario.profile or cfg.mission.default]
    duration = profile.duration_s if scenario.duration_s is None else scenario.duration_s

    n_sub = int(round(sim.physics_rate_hz / sim.control_rate_hz))
    h = 1.0 / sim.physics_rate_hz
    h_us = int(round(1e6 / sim.physics_rate_hz))
    ss = np.random.SeedSequence(seed)
    rng_sensors, rng_wind = (np.random.Generator(np.random.PCG64(s)) for s in ss.spawn(2))
    sensors = SensorSuite.from_config(cfg.sensors, rng_sensors, noise_scale=scenario.noise_scale)
    wind = Wind.from_config(wind_cfg, rng_wind, h)
    dyn = QuadDynamics(cfg.vehicle, mass_scale=scenario.mass_scale)
    yaw0 = np.radians(profile.heading_deg)
    dyn.reset(tuple(profile.start_ned_m), (0.0, 0.0, float(wrap_pi(yaw0))))
    mixer = Mixer(cfg.vehicle)
    core = FlightCore(cfg, estimator, switching, scenario.profile)
    g = cfg.vehicle.gravity_m_s2
    pr = sim.physics_rate_hz
    due = {name_: sensors.ticks_per_sample(name_, pr) for name_ in ("gyro", "accelerometer", "attitude", "barometer", "position")}

    sample_every = math.gcd(*due.values())   # no sensor is due between multiples of this
    hold_whole_period = sample_every % n_sub == 0
    n_ticks = int(round(duration * sim.control_rate_hz))
    cols = {k: [] for k in ("t", "x", "rpos", "reul", "epos", "eeul", "ucmd", "uapp", "sat", "ydes")}
    pending = []
    j = 0
    _sample(sensors, due, dyn, 0, 0, g, pending)
    for k in range(n_ticks):
        t_us = j * h_us
        core.on_samples(pending)
        pending = []
        tick = core.step(t_us)
        out = tick.out
        mix = mixer.mix(out.u1_n, out.u2_nm, out.u3_nm, out.u4_nm)
        core.on_actuators(mix.u_applied, mix.omega_r_rad_s)
        cols["t"].append(tick.t_s)
        cols["x"].append(dyn.x)           # a new list every physics step, never changed afterwards
        cols["rpos"].append(tick.ref.pos_ned_m)
        cols["reul"].append(out.euler_des_rad)
        cols["epos"].append(tick.est.pos_ned_m)
        cols["eeul"].append(tick.est.euler_rad)
        cols["ucmd"].append((out.u1_n, out.u2_nm, out.u3_nm, out.u4_nm))
        cols["uapp"].append(mix.u_applied)
        cols["sat"].append(mix.rotor_sat)
        cols["ydes"].append(mix.yaw_desat)
        if dyn.crashed:
            break
        rotor = mix.rotor_rad_s
        if hold_whole_period:
            # no sensor is due inside the period: its physics steps run as one compiled loop
            dyn.step_hold(rotor, [wind.velocity_ned((j + i) * h) for i in range(1, n_sub + 1)], h)
            j += n_sub
            if j % sample_every == 0:
                _sample(sensors, due, dyn, j, j * h_us, g, pending)
            continue
        for _ in range(n_sub):
            j += 1
            dyn.step(rotor, wind.velocity_ned(j * h), h)
            if j % sample_every == 0:
                _sample(sensors, due, dyn, j, j * h_us, g, pending)
    target = np.array(core.mission.final_goto_target_ned_m, dtype=float)
    a = {k: np.asarray(v, dtype=float) for k, v in cols.items() if k not in ("sat", "ydes")}
    x_all = a["x"].reshape(-1, 12)
    a.update(pos=x_all[:, 0:3], vel=x_all[:, 3:6], eul=x_all[:, 6:9], rat=x_all[:, 9:12])
    return RunRecord(
        t_s=a["t"], pos_ned_m=a["pos"], vel_ned_m_s=a["vel"], euler_rad=a["eul"], rates_frd_rad_s=a["rat"],
        ref_pos_ned_m=a["rpos"], ref_euler_rad=a["reul"], est_pos_ned_m=a["epos"], est_euler_rad=a["eeul"],
        u_cmd=a["ucmd"], u_applied=a["uapp"], rotor_sat=np.asarray(cols["sat"], dtype=bool),
        yaw_desat=np.asarray(cols["ydes"], dtype=bool), start_ned_m=np.array(profile.start_ned_m, dtype=float),
        target_ned_m=target, heading_ref_rad=float(yaw0), control_rate_hz=sim.control_rate_hz,
        crashed=bool(dyn.crashed),
        meta={"config": name, "estimator": estimator, "switching": switching, "seed": seed,
              "wind": wind_cfg.kind, "noise_scale": scenario.noise_scale, "mass_scale": scenario.mass_scale,
              "duration_s": duration, "rejected": dict(getattr(core.estimator, "rejected", {}))},
    )


def _sample(sensors, due, dyn, j: int, t_us: int, g: float, out: list) -> None:
    """Append the samples due at physics step j (time t_us) to ``out``."""
    x = dyn.x
    if j % due["gyro"] == 0:
        gy = sensors.gyro(x[9:12])
        acc = sensors.accelerometer(specific_force_frd(dyn.accel_ned_m_s2, x[6:9], g)) if j % due["accelerometer"] == 0 else None
        if gy is not None and acc is not None:
            out.append(ImuSample(t_us, gy, acc))
    if j % due["attitude"] == 0:
        att = sensors.attitude(x[6:9])
        if att is not None:
            out.append(AttitudeSample(t_us, att))
    if j % due["position"] == 0:
        p = sensors.position(x[0], x[1])
        if p is not None:
            out.append(PositionSample(t_us, p[0], p[1]))
    if j % due["barometer"] == 0:
        b = sensors.barometer(-x[2])
        if b is not None:
            out.append(BaroSample(t_us, b))
