"""The simulated vehicle: truth physics, wind, sensors, faults, battery and the emulated autopilot, stepped
at the physics rate on an integer-microsecond simulation clock.

One physics tick ``j`` (period ``h = 1 / sim.physics_rate_hz``, a whole number of microseconds):

1. the autopilot runs the loops due at tick ``j`` on the state at ``t_j`` and allocates the resulting
   (U1..U4) to rotor speeds through the mixer (docs/model.md §5), or returns ``None`` (disarmed: rotors stopped);
2. a per-rotor thrust loss ``L_i`` scales rotor ``i``'s
   speed by ``sqrt(1 - L_i)`` (thrust and drag torque both scale by ``1 - L_i``);
3. RK4 physics with the wind at ``t_{j+1}`` advances to ``t_{j+1}`` (docs/model.md §3);
4. the sensors due at tick ``j + 1`` sample the new state (params/sensors.yaml rates; faults from
   params/sitl.yaml). The reported NED velocity is the truth plus white noise
   (``telemetry.velocity_noise_std_m_s``), sampled with the position sensor: it stands for the emulated
   EKF's velocity, which the sensor suite does not model.

A control period (``sim.control_rate_hz``) is a whole number of physics ticks; :meth:`SimVehicle.step_period`
advances one. Randomness: ``numpy.random.SeedSequence(seed).spawn(4)`` gives independent streams for the
sensors, the wind, the velocity noise and the link faults (:attr:`SimVehicle.rng_link`).

A crash (touchdown faster than 2 m/s or a tilt beyond 90 degrees) stops the motors, reports it, and puts the
vehicle back at rest, level, on the ground below the crash site.
"""

from __future__ import annotations

import math

import numpy as np

from flightctl.frames import wrap_pi
from sitl.apparams import build_param_store
from sitl.autopilot import Autopilot, Severity, StatusText
from sitl.battery import CHARGE_STATE_CRITICAL, CHARGE_STATE_LOW, Battery
from sitl.dynamics import QuadDynamics
from sitl.estimate import FusedEstimate
from sitl.mixer import Mixer
from sitl.modes import Personality
from sitl.sensors import SENSOR_NAMES, SensorSuite, specific_force_frd
from sitl.wind import Wind

__all__ = ["SimVehicle", "SensorState", "VehicleError"]

_BLOCK = 4096


class VehicleError(ValueError):
    """The configuration cannot be simulated (e.g. a physics period that is not a whole microsecond)."""


class SensorState:
    """Latest sensor samples, as reported over MAVLink (noisy; not the truth).

    Attributes
    ----------
    gyro_t_us, accel_t_us, att_t_us, baro_t_us, pos_t_us : int
        Simulation time of the latest valid sample of each sensor [us] (-1: none yet).
    gyro_rad_s : tuple of 3 float
        Body rates p, q, r, FRD [rad/s].
    accel_m_s2 : tuple of 3 float
        Specific force, FRD [m/s^2] ((0, 0, -g) at rest).
    euler_rad : tuple of 3 float
        AHRS roll, pitch, yaw (ZYX) [rad].
    baro_alt_m : float
        Barometric altitude above home, up positive [m].
    north_m, east_m : float
        Horizontal position, NED [m].
    vel_ned_m_s : tuple of 3 float
        Reported NED velocity [m/s] (truth + noise).
    fused : bool
        Whether the autopilot reports a fused estimate (below) rather than these raw samples as its position.
    est_north_m, est_east_m, est_alt_m : float
        The autopilot's fused position estimate (:mod:`sitl.estimate`): north, east [m], altitude above home,
        up positive [m]; what LOCAL_POSITION_NED and GLOBAL_POSITION_INT report when ``fused``.
    est_vel_ned_m_s : tuple of 3 float
        Its NED velocity [m/s], consistent with the position.
    healthy : dict of str to bool
        Per sensor name (:data:`sitl.sensors.SENSOR_NAMES`): a valid sample within ``sensor_timeout_s``.
    """

    __slots__ = ("gyro_t_us", "accel_t_us", "att_t_us", "baro_t_us", "pos_t_us", "gyro_rad_s", "accel_m_s2",
                 "euler_rad", "baro_alt_m", "north_m", "east_m", "vel_ned_m_s", "healthy", "fused", "est_north_m",
                 "est_east_m", "est_alt_m", "est_vel_ned_m_s")

    def __init__(self) -> None:
        self.gyro_t_us = self.accel_t_us = self.att_t_us = self.baro_t_us = self.pos_t_us = -1
        self.gyro_rad_s = (0.0, 0.0, 0.0)
        self.accel_m_s2 = (0.0, 0.0, 0.0)
        self.euler_rad = (0.0, 0.0, 0.0)
        self.baro_alt_m = 0.0
        self.north_m = self.east_m = 0.0
        self.vel_ned_m_s = (0.0, 0.0, 0.0)
        self.healthy = {name: True for name in SENSOR_NAMES}
        self.fused = False
        self.est_north_m = self.est_east_m = self.est_alt_m = 0.0
        self.est_vel_ned_m_s = (0.0, 0.0, 0.0)

    def reported_position(self) -> tuple:
        """What the autopilot reports as its position: ((north, east) [m], altitude up [m], NED velocity
        [m/s]); the fused estimate when ``fused``, else the raw samples."""
        if self.fused:
            return (self.est_north_m, self.est_east_m), self.est_alt_m, self.est_vel_ned_m_s
        return (self.north_m, self.east_m), self.baro_alt_m, self.vel_ned_m_s


class SimVehicle:
    """Physics + sensors + wind + faults + battery + autopilot (module docstring).

    Parameters
    ----------
    cfg : Config (flightctl.config)
        The whole configuration; ``cfg.sitl`` selects the personality, loops, faults, battery and home.
    seed : int, optional
        Noise seed (default ``cfg.sim.seed``).

    Attributes
    ----------
    t_us : int
        Simulation time [us].
    tick : int
        Physics tick index.
    physics_period_us, control_period_us : int
        Physics step and control period [us].
    autopilot : Autopilot
    params : ParamStore
    dyn : QuadDynamics
        The truth (for tests and logs; telemetry uses :attr:`sensed`).
    sensed : SensorState
    battery : Battery
    rng_link : numpy.random.Generator
        Stream reserved for the link-fault model of the server.
    """

    def __init__(self, cfg, seed: int | None = None) -> None:
        self.cfg = cfg
        sim, sitl = cfg.sim, cfg.sitl
        self.sitl = sitl
        self.personality = Personality(sitl.autopilot)
        h_us = 1e6 / sim.physics_rate_hz
        if abs(h_us - round(h_us)) > 1e-9:
            raise VehicleError(f"sim.physics_rate_hz = {sim.physics_rate_hz:g} Hz gives a physics step of "
                               f"{h_us:g} us; the SITL needs a whole number of microseconds")
        self.physics_period_us = int(round(h_us))
        self.physics_rate_hz = sim.physics_rate_hz
        self.n_sub = sim.physics_substeps
        self.control_period_us = self.n_sub * self.physics_period_us
        self._h_s = self.physics_period_us * 1e-6
        self.seed = sim.seed if seed is None else int(seed)
        ss = np.random.SeedSequence(self.seed)
        rng_sensors, rng_wind, rng_vel, self.rng_link = (np.random.Generator(np.random.PCG64(s)) for s in ss.spawn(4))
        faults = sitl.faults
        spike = {name: faults.sensor_spike_sigma * getattr(cfg.sensors, name).noise_std for name in SENSOR_NAMES}
        self.sensors = SensorSuite.from_config(cfg.sensors, rng_sensors, noise_scale=faults.sensor_noise_scale,
                                               dropout_prob=faults.sensor_dropout_prob,
                                               spike_prob=faults.sensor_spike_prob, spike_magnitude=spike)
        self._due = self.sensors.check_rates(sim.physics_rate_hz)
        self.wind = Wind.from_config(sim.wind, rng_wind, self._h_s)
        self._rng_vel = rng_vel
        self._vel_sigma = sitl.telemetry.velocity_noise_std_m_s * faults.sensor_noise_scale
        self._vbuf: list[float] = []
        self._vi = 0
        self.dyn = QuadDynamics(cfg.vehicle)
        self._yaw0 = wrap_pi(math.radians(sitl.home.heading_deg))
        self.dyn.reset((0.0, 0.0, 0.0), (0.0, 0.0, self._yaw0))
        self.mixer = Mixer(cfg.vehicle)
        self._kt = cfg.vehicle.thrust_coeff_n_s2_per_rad2
        loss = tuple(faults.motor_thrust_loss)
        self._motor_gain = tuple(math.sqrt(1.0 - v) for v in loss)
        self._motor_fault = any(v > 0.0 for v in loss)
        self.battery = Battery(sitl.battery)
        self._hover_n = cfg.vehicle.mass_kg * cfg.vehicle.gravity_m_s2
        self.params = build_param_store(self.personality, sitl, cfg.vehicle)
        self.autopilot = Autopilot(self.personality, cfg.vehicle, sitl, self.params, sim.physics_rate_hz, self.mixer)
        self.autopilot.observe(self.dyn.x, 0.0, 0)
        self.sensed = SensorState()
        tau = sitl.ardupilot.ekf_time_constant_s if self.personality.value != "px4" else 0.0
        self._fused = FusedEstimate(tau) if tau > 0.0 else None
        self.sensed.fused = self._fused is not None
        self._fused_baro_t_us = -1
        self._last_ok = {name: 0 for name in SENSOR_NAMES}
        self._sensor_timeout_us = int(sitl.telemetry.sensor_timeout_s * 1e6)
        self._g = cfg.vehicle.gravity_m_s2
        self._events: list[StatusText] = []
        self._battery_state_reported = 1
        self.t_us = 0
        self.tick = 0
        self.omega_r_rad_s = 0.0
        self.rotor_rad_s = (0.0, 0.0, 0.0, 0.0)
        self.last_mix = None
        self._sample(0)

    # ------------------------------------------------------------------------------------------ stepping
    def step_period(self) -> None:
        """Advance one control period (``n_sub`` physics ticks), then update battery and health."""
        for _ in range(self.n_sub):
            self.step_physics()
        dt = self.control_period_us * 1e-6
        w = self.rotor_rad_s
        thrust = self._kt * (w[0] * w[0] + w[1] * w[1] + w[2] * w[2] + w[3] * w[3])
        self.battery.step(thrust, self._hover_n, self.autopilot.armed, dt)
        self._update_health()
        self._battery_events()

    def step_physics(self) -> None:
        """Advance one physics tick (module docstring)."""
        ap = self.autopilot
        dyn = self.dyn
        mix = ap.control(self.tick, self.t_us, dyn.x, self.omega_r_rad_s)
        if mix is None:
            rotor = (0.0, 0.0, 0.0, 0.0)
            self.omega_r_rad_s = 0.0
        else:
            self.last_mix = mix
            rotor = mix.rotor_rad_s
            self.omega_r_rad_s = mix.omega_r_rad_s
            if self._motor_fault:
                rotor = tuple(w * k for w, k in zip(rotor, self._motor_gain))
        self.rotor_rad_s = rotor
        self.tick += 1
        self.t_us += self.physics_period_us
        dyn.step(rotor, self.wind.velocity_ned(self.t_us * 1e-6), self._h_s)
        if dyn.crashed:
            x = dyn.x
            ap.on_crash(self.t_us)
            n, e = (x[0], x[1]) if math.isfinite(x[0]) and math.isfinite(x[1]) else (0.0, 0.0)
            yaw = x[8] if math.isfinite(x[8]) else self._yaw0
            dyn.reset((n, e, 0.0), (0.0, 0.0, wrap_pi(yaw)))
            self.omega_r_rad_s = 0.0
            ap.observe(dyn.x, 0.0, self.t_us)
        self._sample(self.tick)

    # ------------------------------------------------------------------------------------------ sensors
    def _sample(self, j: int) -> None:
        x = self.dyn.x
        s = self.sensed
        t = self.t_us
        due = self._due
        sensors = self.sensors
        ok = self._last_ok
        if j % due["gyro"] == 0:
            v = sensors.gyro(x[9:12])
            if v is not None:
                s.gyro_rad_s, s.gyro_t_us = v, t
                ok["gyro"] = t
        if j % due["accelerometer"] == 0:
            v = sensors.accelerometer(specific_force_frd(self.dyn.accel_ned_m_s2, x[6:9], self._g))
            if v is not None:
                s.accel_m_s2, s.accel_t_us = v, t
                ok["accelerometer"] = t
        if j % due["attitude"] == 0:
            v = sensors.attitude(x[6:9])
            if v is not None:
                s.euler_rad, s.att_t_us = v, t
                ok["attitude"] = t
        if j % due["barometer"] == 0:
            v = sensors.barometer(-x[2])
            if v is not None:
                s.baro_alt_m, s.baro_t_us = v, t
                ok["barometer"] = t
        if j % due["position"] == 0:
            v = sensors.position(x[0], x[1])
            n = self._normals3()
            sig = self._vel_sigma
            s.vel_ned_m_s = (x[3] + sig * n[0], x[4] + sig * n[1], x[5] + sig * n[2])
            if v is not None:
                s.north_m, s.east_m = v
                s.pos_t_us = t
                ok["position"] = t
            if self._fused is not None:
                baro = s.baro_alt_m if s.baro_t_us > self._fused_baro_t_us else None   # (only a new sample)
                self._fused_baro_t_us = s.baro_t_us
                sensed = (None, None, baro) if v is None else (v[0], v[1], baro)
                (s.est_north_m, s.est_east_m, s.est_alt_m), s.est_vel_ned_m_s = self._fused.update(
                    t, (x[0], x[1], -x[2]), (x[3], x[4], x[5]), sensed)

    def _normals3(self) -> list[float]:
        i = self._vi
        if i + 3 > len(self._vbuf):
            self._vbuf = self._rng_vel.standard_normal(_BLOCK - _BLOCK % 3).tolist()
            i = 0
        self._vi = i + 3
        return self._vbuf[i:i + 3]

    def _update_health(self) -> None:
        t = self.t_us
        s = self.sensed
        bad = []
        for name, last in self._last_ok.items():
            good = t - last <= self._sensor_timeout_us
            if good != s.healthy[name]:
                s.healthy[name] = good
                self._events.append(StatusText(int(Severity.INFO if good else Severity.WARNING),
                                               f"Sensor {name} {'recovered' if good else 'unhealthy'}", t))
            if not good:
                bad.append(name)
        ap = self.autopilot
        ap.sensors_healthy = not bad
        ap.unhealthy_sensors = tuple(bad)
        ap.battery_pct = self.battery.remaining_pct

    def _battery_events(self) -> None:
        state = self.battery.charge_state
        if state > self._battery_state_reported and state >= CHARGE_STATE_LOW:
            self._battery_state_reported = state
            label = "Low battery" if state == CHARGE_STATE_LOW else (
                "Critical battery" if state == CHARGE_STATE_CRITICAL else "Battery empty")
            self._events.append(StatusText(int(Severity.WARNING if state == CHARGE_STATE_LOW else Severity.CRITICAL),
                                           f"{label}: {self.battery.remaining_pct:.0f} % remaining", self.t_us))

    # ------------------------------------------------------------------------------------------ outputs
    def pop_events(self) -> list[StatusText]:
        """Events (STATUSTEXT) since the last call, in time order."""
        ev = self._events + self.autopilot.pop_events()
        self._events = []
        ev.sort(key=lambda e: e.t_us)
        return ev

    @property
    def t_s(self) -> float:
        """Simulation time [s]."""
        return self.t_us * 1e-6
