"""The emulated autopilot (PX4 or ArduPilot Copter): modes, arming, offboard rules, failsafes, landing, loops.

Pure logic: no sockets, no clock. Time is passed in as integer microseconds of simulation time, and the
vehicle state as the truth state list of :class:`sitl.dynamics.QuadDynamics` (``x = [n, e, d, v_n, v_e, v_d,
roll, pitch, yaw, p, q, r]``, NED/FRD, SI). The emulated autopilot's own estimator is taken to be perfect
(its inner loops see the true state); what it *reports* over MAVLink comes from the sensor models
(:mod:`sitl.telemetry`). See docs/sitl.md for the behaviour and its sources.

Loops (rates from ``params/sitl.yaml``; each divides the physics rate and is scheduled on the physics
tick index): the mode logic and the position controller at ``position_loop.loop_hz``, the attitude loop at
``inner_loops.attitude_loop_hz``, the first-order rate loop at ``inner_loops.rate_loop_hz``
(:mod:`sitl.loops`, docs/model.md §10). :meth:`Autopilot.control` returns the mixer's allocation
(:class:`sitl.mixer.MixResult`) of the (U1, U2, U3, U4) command [N, N m], or ``None`` when the motors are off.

Offboard (PX4, ``docs/en/flight_modes/offboard.md``):

* every SET_ATTITUDE_TARGET carrying thrust and every SET_ACTUATOR_CONTROL_TARGET refreshes the setpoint
  stream, in any mode; a gap longer than ``1 / offboard_min_rate_hz`` restarts it;
* OFFBOARD is accepted only when the stream is alive and has run for more than ``offboard_min_stream_s``;
* in OFFBOARD, no setpoint for COM_OF_LOSS_T triggers the COM_OBL_RC_ACT failsafe (0 Position, 1 Altitude,
  2 Stabilized, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm).

ArduPilot (``GCS_MAVLink_Copter.cpp``, ``mode_guided.cpp``): SET_ATTITUDE_TARGET is used in GUIDED and
GUIDED_NOGPS only; the quaternion must be unit length within 1e-3; body rates are all or none; ``thrust`` is a
climb-rate demand (0.5 holds, 1 = WPNAV_SPEED_UP, 0 = -WPNAV_SPEED_DN) unless GUID_OPTIONS bit 3 makes it
thrust; after GUID_TIMEOUT without a target the vehicle levels and holds its altitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from flightctl.frames import euler_to_quaternion
from sitl import ardupilot_rules as apr
from sitl.apparams import ParamStore
from sitl.loops import (PositionController, RigidBodyModel, attitude_rate_setpoint, gyro_yaw_limit_nm, quat_yaw,
                        rate_loop_torque_nm, roll_pitch_priority, thrust_vector_attitude, vertical_thrust)
from sitl.mixer import Mixer, MixResult
from sitl.px4_rate import Px4RateResponse
from sitl import px4_rules
from sitl.modes import PX4_FAILSAFE_MODES, Behaviour, ModeSpec, Personality, find_mode

__all__ = [
    "Autopilot", "CommandResult", "LandedState", "StatusText", "MavResult", "Severity", "PX4_FORCE_MAGIC",
    "ARDUPILOT_FORCE_ARM_MAGIC", "LAND_DETECT_TIME_S",
]

PX4_FORCE_MAGIC = 21196
ARDUPILOT_FORCE_ARM_MAGIC = 2989
LAND_DETECT_TIME_S = 0.3
_CONTACT_ALT_M = 0.05
_TAKEOFF_ALT_M = 0.10
_TAKEOFF_DONE_TOL_M = 0.15
_LAND_ALT_FAST_M, _LAND_ALT_SLOW_M = 10.0, 5.0
_TRACK_TAU_S = 0.01  # the body follows the PX4 rate model's reference with this lag (and its feed-forward)


class MavResult(IntEnum):
    """MAV_RESULT values used in COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Severity(IntEnum):
    """MAV_SEVERITY of STATUSTEXT."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class LandedState(IntEnum):
    """MAV_LANDED_STATE of EXTENDED_SYS_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@dataclass(frozen=True)
class StatusText:
    """An event for STATUSTEXT: severity (MAV_SEVERITY), text, simulation time [us]."""

    severity: int
    text: str
    t_us: int


@dataclass(frozen=True)
class CommandResult:
    """Outcome of a command: MAV_RESULT and a human-readable reason (empty when accepted)."""

    result: MavResult
    reason: str = ""

    @property
    def accepted(self) -> bool:
        """True if MAV_RESULT_ACCEPTED."""
        return self.result is MavResult.ACCEPTED


_ACCEPTED = CommandResult(MavResult.ACCEPTED)


@dataclass(frozen=True)
class _External:
    """The companion's latest setpoint (EXTERNAL modes)."""

    kind: str                 # "att", "rate", "act"
    t_us: int
    q: tuple | None = None    # attitude setpoint (w, x, y, z)
    rates: tuple | None = None  # body rates (rate mode) or body-rate feedforward (ArduPilot attitude mode)
    yaw_rate_ff: float = 0.0  # PX4 attitude mode: heading-rate feedforward [rad/s]
    thrust: float | None = None  # normalised collective thrust 0..1
    climb_rate_m_s: float | None = None  # ArduPilot climb-rate demand, up positive
    controls: tuple | None = None  # SET_ACTUATOR_CONTROL_TARGET group 0 controls[0..3]


class _Stream:
    """Offboard proof-of-life stream: start and last time of the current unbroken run [us]."""

    __slots__ = ("first_us", "last_us")

    def __init__(self) -> None:
        self.first_us: int | None = None
        self.last_us: int | None = None

    def refresh(self, t_us: int, max_gap_us: int) -> None:
        if self.last_us is None or t_us - self.last_us > max_gap_us:
            self.first_us = t_us
        self.last_us = t_us

    def available(self, now_us: int, max_gap_us: int, min_stream_us: int) -> bool:
        return (self.last_us is not None and now_us - self.last_us <= max_gap_us
                and now_us - self.first_us > min_stream_us)

    def age_us(self, now_us: int) -> float:
        return math.inf if self.last_us is None else now_us - self.last_us


class Autopilot:
    """Emulated PX4 / ArduPilot Copter (module docstring).

    Parameters
    ----------
    personality : Personality
        PX4 or ArduPilot.
    vehicle_cfg : VehicleConfig (flightctl.config)
        The simulated vehicle (mass, inertia, rotor limits: U1_max .. U4_max).
    sitl_cfg : SitlConfig (flightctl.config)
        Loop rates and gains, personality defaults.
    params : ParamStore
        The live parameter table (PARAM_SET changes take effect at once).
    physics_rate_hz : float
        Rate of :meth:`control` calls [Hz]; every loop rate must divide it.
    mixer : Mixer, optional
        The control allocation (default: one built from ``vehicle_cfg``).

    Attributes
    ----------
    mode : ModeSpec
        Current flight mode.
    armed, landed, failsafe, terminated : bool
        Vehicle state flags.
    home_ned_m : tuple of 3 float
        Home in the local NED frame [m] (set at arming); ``home_seq`` counts its changes.
    """

    def __init__(self, personality: Personality, vehicle_cfg, sitl_cfg, params: ParamStore,
                 physics_rate_hz: float, mixer: Mixer | None = None) -> None:
        self.personality = personality
        self.mixer = Mixer(vehicle_cfg) if mixer is None else mixer
        self.params = params
        self._px4 = personality is Personality.PX4
        self.model = RigidBodyModel.from_vehicle(vehicle_cfg)
        self.g = vehicle_cfg.gravity_m_s2
        self.u1_max_n = vehicle_cfg.u1_max_n
        self.u_max = (vehicle_cfg.u1_max_n, vehicle_cfg.u2_max_nm, vehicle_cfg.u3_max_nm, vehicle_cfg.u4_max_nm)
        self.hover_thrust_n = vehicle_cfg.mass_kg * vehicle_cfg.gravity_m_s2
        il, pl = sitl_cfg.inner_loops, sitl_cfg.position_loop
        self._cfg_gains = tuple(il.attitude_gain_per_s)
        self._n_rate = self._divisor(physics_rate_hz, il.rate_loop_hz)
        self._n_att = self._divisor(physics_rate_hz, il.attitude_loop_hz)
        self._n_pos = self._divisor(physics_rate_hz, pl.loop_hz)
        self._dt_rate = self._n_rate / physics_rate_hz
        self._dt_pos = self._n_pos / physics_rate_hz
        self._offboard_gap_us = int(round(1e6 / sitl_cfg.px4.offboard_min_rate_hz))
        self._offboard_min_s = sitl_cfg.px4.offboard_min_stream_s
        self._home_amsl_m = sitl_cfg.home.alt_amsl_m  # (texts only)
        px = sitl_cfg.px4
        self._px4_rate = (Px4RateResponse(self._dt_rate, px.rate_delay_s, px.rate_natural_freq_rad_s, px.rate_damping)
                          if self._px4 and px.rate_model == "px4" else None)
        self._px4_rate_fresh = True  # restart the rate model from the body rates at the next rate-loop tick
        self.pos_ctrl = PositionController(pl.pos_gain_xy_per_s, pl.pos_gain_z_per_s, pl.vel_gain_xy_per_s,
                                           pl.vel_gain_z_per_s, pl.vel_int_xy_per_s2, pl.vel_int_z_per_s2)
        self.mode: ModeSpec = find_mode(personality, "AUTO.LOITER" if self._px4 else "STABILIZE")
        self.armed = False
        self.landed = True
        self.failsafe = False
        self.terminated = False
        self.crashes = 0
        self.home_ned_m = (0.0, 0.0, 0.0)
        self.home_seq = 0
        self.sensors_healthy = True
        self.unhealthy_sensors: tuple[str, ...] = ()
        self.battery_pct = 100.0
        self.battery_critical_pct = sitl_cfg.battery.critical_pct
        self.events: list[StatusText] = []
        self.stream = _Stream()
        self._ext: _External | None = None
        self._guided_timed_out = False
        self._px4_after_disarm = "AUTO.LOITER"  # PX4: the mode it returns to after a disarm (sitl.px4_rules)
        self._x = [0.0] * 12
        self._omega_r = 0.0
        self._t_us = 0
        self._flown = False
        self._armed_us = 0
        self._contact_us: int | None = None
        self._landed_since_us = 0
        # ArduPilot (sitl.ardupilot_rules): time spooled up after the arming delay [s]; the attitude target
        # that body-rate setpoints are integrated into, and the shaped rate [rad/s]
        self._spool_s = 0.0
        self._ap_q_t: tuple | None = None
        self._ap_w = (0.0, 0.0, 0.0)
        # behaviour state
        self._behaviour = self.mode.behaviour
        self._target: list = [None, None, None]
        self._yaw_sp = 0.0
        self._rtl_phase = ""
        self._guided_takeoff = False
        self._takeoff_alt_m: float | None = None
        self._idle = True
        self._source = "internal"   # internal | att | rate | act
        # loop outputs
        self._q_sp = (1.0, 0.0, 0.0, 0.0)
        self._yaw_ff = 0.0
        self._thrust = 0.0
        self._rates_sp = (0.0, 0.0, 0.0)
        self._u = (0.0, 0.0, 0.0, 0.0)
        self._mix: MixResult | None = None
        self._idle_mix = self.mixer.mix(0.0, 0.0, 0.0, 0.0)
        self._refresh_params()

    # ------------------------------------------------------------------------------------------ helpers
    @staticmethod
    def _divisor(physics_rate_hz: float, rate_hz: float) -> int:
        n = physics_rate_hz / rate_hz
        if round(n) < 1 or abs(n - round(n)) > 1e-9 * n:
            raise ValueError(f"loop rate {rate_hz:g} Hz does not divide the physics rate {physics_rate_hz:g} Hz")
        return int(round(n))

    def _say(self, severity: Severity, text: str) -> None:
        self.events.append(StatusText(int(severity), text, self._t_us))

    def pop_events(self) -> list[StatusText]:
        """Events since the last call, oldest first (for STATUSTEXT)."""
        ev, self.events = self.events, []
        return ev

    def _reject(self, reason: str) -> CommandResult:
        """A command refused in the present state: PX4 answers TEMPORARILY_REJECTED, ArduPilot FAILED."""
        return CommandResult(MavResult.TEMPORARILY_REJECTED if self._px4 else MavResult.FAILED, reason)

    @property
    def behaviour(self) -> Behaviour:
        """What the vehicle is executing now (the mode's behaviour, or its idle behaviour)."""
        return self._behaviour

    @property
    def landed_state(self) -> LandedState:
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE."""
        if self.landed:
            # (ArduPilot: "landed" until the spool-up after the arming delay is complete, sitl.ardupilot_rules)
            return LandedState.ON_GROUND
        if self._behaviour is Behaviour.TAKEOFF or self._guided_takeoff:
            return LandedState.TAKEOFF
        if self._behaviour is Behaviour.LAND or (self._behaviour is Behaviour.RTL and self._rtl_phase == "land"):
            return LandedState.LANDING
        return LandedState.IN_AIR

    @property
    def system_status(self) -> int:
        """MAV_STATE: CRITICAL (5) in failsafe, ACTIVE (4) armed, STANDBY (3) otherwise (PX4: UNINIT (0) while
        arming would be refused)."""
        if self._px4:
            return px4_rules.system_status(self.armed, self.failsafe, "" if self.armed else self.prearm_failure())
        if self.failsafe:
            return 5
        return 4 if self.armed else 3

    @property
    def offboard_available(self) -> bool:
        """PX4: OFFBOARD can run (the last setpoint is younger than COM_OF_LOSS_T; sitl.px4_rules)."""
        return px4_rules.offboard_available(self._t_us, self.stream.last_us, self.params["of_loss_timeout_s"],
                                            self.stream.first_us, self._offboard_min_s)

    @property
    def external_setpoint(self):
        """The companion's latest setpoint (kind 'att', 'rate' or 'act'; q, rates, thrust, controls), or None."""
        return self._ext

    @property
    def u_command(self) -> tuple:
        """Last (U1, U2, U3, U4) command [N, N m] (zeros when the motors are off)."""
        return self._u if self.armed else (0.0, 0.0, 0.0, 0.0)

    @property
    def rates_setpoint_rad_s(self) -> tuple:
        """Last body-rate setpoint of the rate loop, FRD [rad/s]."""
        return self._rates_sp

    @property
    def attitude_setpoint(self) -> tuple:
        """Last attitude setpoint (w, x, y, z) of the attitude loop."""
        return self._q_sp

    @property
    def target_rates_rad_s(self) -> tuple:
        """ArduPilot's ATTITUDE_TARGET body rates: the shaped rate command (body-rate setpoints), else the
        attitude loop's rate setpoint, FRD [rad/s]."""
        if not self._px4 and self._ext is not None and self._ext.kind == "rate":
            return self._ap_w
        return self._rates_sp

    @property
    def thrust_setpoint(self) -> float:
        """Last normalised collective thrust setpoint [-]."""
        return self._thrust

    def observe(self, x, omega_r_rad_s: float = 0.0, t_us: int | None = None) -> None:
        """Give the autopilot the current state without running the loops (initialisation, resets)."""
        self._x = x
        self._omega_r = omega_r_rad_s
        if t_us is not None:
            self._t_us = t_us

    # ------------------------------------------------------------------------------------------ commands
    def arm(self, t_us: int, force: bool = False) -> CommandResult:
        """MAV_CMD_COMPONENT_ARM_DISARM param1 = 1; ``force`` (param2 magic) skips the pre-arm checks."""
        self._t_us = t_us
        if self.armed:
            return _ACCEPTED
        if not force:
            reason = self.prearm_failure()
            if reason:
                self._say(Severity.CRITICAL, ("Arming denied: " if self._px4 else "PreArm: ") + reason)
                return self._reject(reason)
        self.armed = True
        self._armed_us = t_us
        self._spool_s = 0.0
        self._flown = not self.landed  # (force-)armed in the air: it is flying
        self._landed_since_us = t_us
        self.pos_ctrl.reset()
        self.home_ned_m = tuple(self._x[0:3])
        self.home_seq += 1
        self._enter(self.mode.behaviour if self._ext is not None or self.mode.idle_behaviour is None
                    else self.mode.idle_behaviour)
        self._say(Severity.INFO, "Armed by external command" if self._px4 else "Arming motors")
        return _ACCEPTED

    @property
    def motors_free(self) -> bool:
        """ArduPilot: the arming delay is over and the motors have spooled up (always true on PX4)."""
        return self._px4 or self._spool_s >= self.params.get("spool_time_s", apr.SPOOL_TIME_S)

    def disarm(self, t_us: int, force: bool = False) -> CommandResult:
        """MAV_CMD_COMPONENT_ARM_DISARM param1 = 0; refused in the air unless forced (21196)."""
        self._t_us = t_us
        if not self.armed:
            return _ACCEPTED
        if not self.landed and not force:
            if self._px4:
                self._say(Severity.CRITICAL, "Disarming denied: not landed")
            return self._reject("not landed")  # (ArduCopter refuses a GCS disarm while flying without a text)
        self._disarm("Disarmed by external command" if self._px4 else "Disarming motors")
        return _ACCEPTED

    def _disarm(self, text: str) -> None:
        self.armed = False
        self.failsafe = False
        self._u = (0.0, 0.0, 0.0, 0.0)
        self.pos_ctrl.reset()
        self._say(Severity.INFO, text)
        if self._px4 and not self.terminated and self.mode.name != self._px4_after_disarm:
            self._switch(find_mode(self.personality, self._px4_after_disarm))

    def prearm_failure(self) -> str:
        """Why arming (without force) would be refused now; "" if the pre-arm checks pass."""
        if self.terminated:
            return "flight termination active"
        if not self.sensors_healthy:
            return "sensors unhealthy: " + ", ".join(self.unhealthy_sensors)
        if not self.landed:
            return "vehicle not landed"
        if self.failsafe:
            return "failsafe active"
        if self.battery_pct < self.battery_critical_pct:
            return f"battery critical ({self.battery_pct:.0f} %)"
        if not self.mode.arming_allowed:
            return f"{self.mode.name} mode does not allow arming" if self._px4 else "Mode not armable"
        if self._px4 and self.mode.behaviour is Behaviour.EXTERNAL and not self.offboard_available:
            return "offboard setpoints not streaming"
        if self._px4:
            return px4_rules.mode_arming_failure(self.mode.name)
        return ""

    def set_mode(self, spec: ModeSpec, t_us: int) -> CommandResult:
        """Switch to a mode at the user's request (DO_SET_MODE, SET_MODE); clears an active failsafe."""
        self._t_us = t_us
        if self._px4:
            why = self._px4_cannot_run(spec)
            if not px4_rules.mode_change_allowed(self.armed, not why):
                if spec.behaviour is Behaviour.EXTERNAL:
                    self._say(Severity.CRITICAL, "Switching to Offboard is currently not available")
                return self._reject(why)
            if px4_rules.mode_after_disarm_candidate(spec.name, spec.arming_allowed):
                self._px4_after_disarm = spec.name
        if self.terminated and spec.behaviour is not Behaviour.LAND:
            return self._reject("flight termination active")
        if not self._px4 and self.armed and spec.name in apr.ACCEPTED_WHILE_DISARMED_ONLY:
            return self._reject(f"{spec.name} needs a mission")
        self.failsafe = False
        self._takeoff_alt_m = None
        self._switch(spec)
        return _ACCEPTED

    def _px4_cannot_run(self, spec: ModeSpec) -> str:
        """PX4: why a mode cannot run now ("" if it can): OFFBOARD needs a recent setpoint, pilot modes manual
        control, AUTO.MISSION a mission (sitl.px4_rules)."""
        if spec.behaviour is Behaviour.EXTERNAL and not self.offboard_available:
            return f"no offboard setpoint within COM_OF_LOSS_T ({self.params['of_loss_timeout_s']:g} s)"
        return px4_rules.mode_arming_failure(spec.name)

    def _switch(self, spec: ModeSpec) -> None:
        """Enter a mode. PX4 keeps the last offboard setpoint (the stream); ArduPilot starts GUIDED afresh."""
        self.mode = spec
        if not self._px4 and self._ext is not None:
            # The inner loops run between outer-loop ticks on whatever source the outer loop chose; with the
            # setpoint gone they must fly an internal one until the new mode's first outer tick: the last
            # commanded attitude (or level, after body rates) and the thrust already applied.
            e = self._ext
            self._ext = None
            self._source = "internal"
            self._q_sp = e.q if e.q is not None else quat_yaw(self._x[8])
        self._guided_timed_out = False
        self._guided_takeoff = False
        b = spec.behaviour
        if b is Behaviour.EXTERNAL and self._ext is None and spec.idle_behaviour is not None:
            b = spec.idle_behaviour
        self._enter(b)

    def takeoff(self, t_us: int, alt_rel_m: float | None = None) -> CommandResult:
        """MAV_CMD_NAV_TAKEOFF; ``alt_rel_m`` above home [m] (None: MIS_TAKEOFF_ALT / PILOT_TKOFF_ALT).

        PX4 switches to AUTO.TAKEOFF (the climb starts once armed) and holds (AUTO.LOITER) at the altitude.
        ArduPilot takes off in GUIDED only, armed, and then holds in GUIDED.
        """
        self._t_us = t_us
        if not self._px4 and (alt_rel_m is None or not math.isfinite(alt_rel_m) or alt_rel_m <= 0.0):
            return self._reject("takeoff altitude must be above the vehicle")  # (do_user_takeoff refuses it)
        alt = self.params["takeoff_alt_m"] if alt_rel_m is None or not math.isfinite(alt_rel_m) else alt_rel_m
        if not 0.1 <= alt <= 1000.0:
            return CommandResult(MavResult.DENIED, f"takeoff altitude {alt:g} m out of range")
        if self._px4:
            if self.terminated:
                return self._reject("flight termination active")
            if alt_rel_m is None or not math.isfinite(alt_rel_m):
                self._say(Severity.INFO, f"Using default takeoff altitude: {alt:.1f} m")
            self.failsafe = False
            self._takeoff_alt_m = alt
            self._switch(find_mode(self.personality, "AUTO.TAKEOFF"))
            return _ACCEPTED
        if self.mode.name != "GUIDED":
            return self._reject("takeoff requires GUIDED")
        if not self.armed:
            return self._reject("takeoff requires armed")
        if not self.landed:
            return self._reject("already flying")
        self._takeoff_alt_m = alt
        self._ext = None
        self._guided_takeoff = True
        self._enter(Behaviour.TAKEOFF)
        return _ACCEPTED

    def land(self, t_us: int) -> CommandResult:
        """MAV_CMD_NAV_LAND: AUTO.LAND (PX4) or LAND (ArduPilot)."""
        return self.set_mode(find_mode(self.personality, "AUTO.LAND" if self._px4 else "LAND"), t_us)

    def return_to_launch(self, t_us: int) -> CommandResult:
        """MAV_CMD_NAV_RETURN_TO_LAUNCH: AUTO.RTL (PX4) or RTL (ArduPilot)."""
        return self.set_mode(find_mode(self.personality, "AUTO.RTL" if self._px4 else "RTL"), t_us)

    # ------------------------------------------------------------------------------------------ setpoints
    def attitude_target(self, t_us: int, type_mask: int, q, body_rates_rad_s, thrust: float,
                        thrust_body_z: float | None = None) -> str:
        """SET_ATTITUDE_TARGET with the personality's type_mask semantics (module docstring).

        Parameters
        ----------
        t_us : int
            Arrival time [us].
        type_mask : int
            ATTITUDE_TARGET_TYPEMASK bits: 1, 2, 4 ignore body roll/pitch/yaw rate, 32 thrust_body set,
            64 thrust ignore, 128 attitude ignore.
        q : sequence of 4 float
            Attitude (w, x, y, z), FRD -> NED.
        body_rates_rad_s : sequence of 3 float
            Body rates (p, q, r), FRD [rad/s].
        thrust : float
            Normalised thrust (PX4 0..1; ArduPilot: climb-rate demand or thrust, see GUID_OPTIONS).
        thrust_body_z : float or None
            ``thrust_body[2]`` (MAVLink 2 extension), used when bit 32 is set (PX4: thrust = -thrust_body[2]).

        Returns
        -------
        str
            "" if applied, else why the setpoint was ignored.
        """
        self._t_us = t_us
        return (self._px4_attitude_target if self._px4 else self._ap_attitude_target)(
            t_us, int(type_mask), q, body_rates_rad_s, thrust, thrust_body_z)

    def _px4_attitude_target(self, t_us, mask, q, rates, thrust, thrust_body_z) -> str:
        if mask & 64:
            thr = None
        elif mask & 32:
            if thrust_body_z is None or not math.isfinite(thrust_body_z):
                return "thrust_body requested but not present"
            thr = min(max(-thrust_body_z, 0.0), 1.0)
        else:
            if not math.isfinite(thrust):
                return "non-finite thrust"
            thr = min(max(thrust, 0.0), 1.0)
        if not mask & 128:
            qn = _normalised(q)
            if qn is None:
                return "invalid attitude quaternion"
            yaw_ff = 0.0 if mask & 4 else float(rates[2])
            ext = _External("att", t_us, q=qn, yaw_rate_ff=yaw_ff if math.isfinite(yaw_ff) else 0.0)
        elif not mask & 3:
            r = tuple(0.0 if (mask & (1 << i)) or not math.isfinite(v) else float(v) for i, v in enumerate(rates))
            ext = _External("rate", t_us, rates=r)
        else:
            return "type_mask selects neither attitude nor body rates"
        if thr is None:
            if self._ext is None or self._ext.thrust is None:
                return "no thrust (thrust ignored and none before)"
            thr = self._ext.thrust
        else:
            self.stream.refresh(t_us, self._offboard_gap_us)
        self._ext = _External(ext.kind, t_us, q=ext.q, rates=ext.rates, yaw_rate_ff=ext.yaw_rate_ff, thrust=thr)
        return ""

    def _ap_attitude_target(self, t_us, mask, q, rates, thrust, thrust_body_z) -> str:
        if self.mode.behaviour is not Behaviour.EXTERNAL:
            return f"not in GUIDED ({self.mode.name})"
        why = apr.attitude_target_rule(mask, q, thrust)
        if why and why != apr.NULL_SETPOINT_REASON:
            # ArduCopter drops it and re-initialises GUIDED (mode_guided.init): the vehicle levels and holds
            if self._ext is not None or self._behaviour is Behaviour.EXTERNAL:
                self._switch(self.mode)
        if why:
            return why
        use_att = not mask & 128
        use_rates = not mask & 7
        qn = None
        if use_att:
            n = math.sqrt(sum(float(v) * float(v) for v in q))
            qn = tuple(float(v) / n for v in q)
        r = tuple(float(v) for v in rates) if use_rates else None
        if r is not None and not all(map(math.isfinite, r)):
            return "non-finite body rates"
        if not math.isfinite(thrust):
            return "non-finite thrust"
        if int(self.params["guid_options"]) & 8:
            thr, climb = max(min(thrust, 1.0), -1.0), None
            thr = max(thr, 0.0)
        else:
            t = min(max(thrust, 0.0), 1.0)
            if t == 0.5:
                climb = 0.0
            elif t > 0.5:
                climb = (t - 0.5) * 2.0 * self.params["climb_rate_up_m_s"]
            else:
                climb = -(0.5 - t) * 2.0 * self.params["climb_rate_dn_m_s"]
            thr = None
        kind = "att" if use_att else "rate"
        first = self._ext is None
        if kind == "rate" and (first or self._ext.kind != "rate"):
            # rates are integrated into the attitude target, which starts where the controller's target is
            x = self._x
            self._ap_q_t = (self._ext.q if not first and self._ext.q is not None
                            else euler_to_quaternion(x[6], x[7], x[8]) if first else self._q_sp)
            self._ap_w = (x[9], x[10], x[11])
        self._ext = _External(kind, t_us, q=qn, rates=r, thrust=thr, climb_rate_m_s=climb)
        self._guided_timed_out = False
        if first or self._guided_takeoff:
            self._guided_takeoff = False
            self._enter(Behaviour.EXTERNAL)
        return ""

    def actuator_controls(self, t_us: int, group: int, controls) -> str:
        """SET_ACTUATOR_CONTROL_TARGET (PX4 <= 1.13): group 0 controls[0..2] roll, pitch, yaw torque (-1..1),
        controls[3] thrust (0..1), scaled by U2_max, U3_max, U4_max and U1_max straight into the mixer.

        Returns
        -------
        str
            "" if applied, else why it was ignored.
        """
        self._t_us = t_us
        if not self._px4:
            return "SET_ACTUATOR_CONTROL_TARGET is not supported by ArduPilot"
        if group != 0:
            return f"control group {group} not supported (only 0)"
        c = [float(v) for v in controls[:4]]
        if not all(map(math.isfinite, c)):
            return "non-finite actuator controls"
        c = (min(max(c[0], -1.0), 1.0), min(max(c[1], -1.0), 1.0), min(max(c[2], -1.0), 1.0),
             min(max(c[3], 0.0), 1.0))
        self.stream.refresh(t_us, self._offboard_gap_us)
        self._ext = _External("act", t_us, controls=c, thrust=c[3])
        return ""

    # ------------------------------------------------------------------------------------------ events
    def on_crash(self, t_us: int) -> None:
        """The physics reported a crash (the caller resets the vehicle on the ground): ArduPilot stops the motors
        and says so; PX4 notices nothing (it stays armed in its mode)."""
        self._t_us = t_us
        self.crashes += 1
        if self._px4:
            # real PX4 SIH hit the ground at 6 m/s and stayed armed in its mode, with no text: it has no crash
            # check of this kind; its land detector then decides on the vehicle at rest on the ground
            self._contact_us = None
            return
        self._say(Severity.EMERGENCY, "Crash: Disarming")
        if self.armed:
            self._disarm("Disarming motors")
        self.landed = True
        self._contact_us = None

    # ------------------------------------------------------------------------------------------ loops
    def control(self, j: int, t_us: int, x, omega_r_rad_s: float) -> MixResult | None:
        """Run the loops that are due at physics tick ``j`` and allocate the result to the rotors.

        Parameters
        ----------
        j : int
            Physics tick index (0 at start).
        t_us : int
            Simulation time of the tick [us].
        x : list of 12 float
            State ``[n, e, d, v_n, v_e, v_d, roll, pitch, yaw, p, q, r]`` (NED/FRD, SI).
        omega_r_rad_s : float
            w1 - w2 + w3 - w4 of the rotors now [rad/s].

        Returns
        -------
        MixResult or None
            The mixer's allocation of the (U1 [N], U2, U3, U4 [N m]) command (held between rate-loop ticks),
            or None when disarmed (motors stopped).

        Notes
        -----
        The rate loop's gyroscopic compensation uses the rotor-speed sum Omega_r of the rotors now (the
        previous allocation); the yaw torque is limited by :func:`sitl.loops.gyro_yaw_limit_nm`.
        """
        self._t_us = t_us
        self._x = x
        self._omega_r = omega_r_rad_s
        if j % self._n_pos == 0:
            self._outer(t_us, x)
        if not self.armed:
            self._mix = None
            self._px4_rate_fresh = True
            return None
        if self._idle:
            self._u = (0.0, 0.0, 0.0, 0.0)
            self._mix = self._idle_mix
            self._px4_rate_fresh = True
            return self._mix
        src = self._source
        e = self._ext
        if e is None:  # no external setpoint to fly (cleared by a mode change): never index a missing one
            src = "internal"
        if src != "internal":
            src = e.kind
            if e.thrust is not None:
                self._thrust = e.thrust
                if not self._px4 and src != "act" and self.params["angle_boost"]:
                    # ArduCopter's set_throttle_out(thrust, apply_angle_boost=true): thrust / cos(tilt)
                    self._thrust = apr.angle_boost(e.thrust, math.cos(x[6]) * math.cos(x[7]))
            if src == "act":
                self._px4_rate_fresh = True
                c = e.controls
                um = self.u_max
                u = (c[3] * um[0], c[0] * um[1], c[1] * um[2], c[2] * um[3])
                if u != self._u or self._mix is None:
                    self._u = u
                    self._mix = self.mixer.mix(*u)
                return self._mix
        p = self.params
        if p.version != self._pver:
            self._refresh_params()
        ap_rate = src == "rate" and not self._px4
        if (src != "rate" or ap_rate) and j % self._n_att == 0:
            q = euler_to_quaternion(x[6], x[7], x[8])
            rates_ff = None
            yaw_ff = self._yaw_ff
            if ap_rate:
                # ArduPilot: the rate command, slewed by its acceleration limits, turns the attitude target;
                # the attitude controller flies that target with the shaped rate as feed-forward
                dt_att = self._n_att * self._dt_rate / self._n_rate
                self._ap_w = apr.shape_rate(self._ap_w, e.rates, apr.ACCEL_MAX_RAD_S2, dt_att)
                self._ap_q_t = apr.integrate_target(self._ap_q_t or q, self._ap_w, dt_att)
                q_sp = self._q_sp = self._ap_q_t
                yaw_ff = 0.0
                rates_ff = self._ap_w
            elif src == "att":
                q_sp = e.q
                yaw_ff = e.yaw_rate_ff
                rates_ff = e.rates
            else:
                q_sp = self._q_sp
            m = self._maxr
            sp = attitude_rate_setpoint(q, q_sp, self._gains, yaw_ff, m)
            if rates_ff is not None:
                sp = tuple(min(max(a + b, -mm), mm) for a, b, mm in zip(sp, rates_ff, m))
            self._rates_sp = sp
        if j % self._n_rate == 0 or self._mix is None:
            if src == "rate" and not ap_rate:
                m = self._maxr
                r = e.rates
                self._rates_sp = (min(max(r[0], -m[0]), m[0]), min(max(r[1], -m[1]), m[1]),
                                  min(max(r[2], -m[2]), m[2]))
            rates = (x[9], x[10], x[11])
            u1 = self._thrust * self.u1_max_n
            if not self._px4 and self._expo != apr.THST_EXPO:
                u1 = apr.thrust_after_curve(self._thrust, self._expo) * self.u1_max_n
            if self._px4_rate is not None:  # PX4's slower, delayed closed-loop rate response (sitl/px4_rate.py)
                if self._px4_rate_fresh:
                    self._px4_rate.reset(rates)
                    self._px4_rate_fresh = False
                tq = rate_loop_torque_nm(self.model, self._px4_rate.step(self._rates_sp, _TRACK_TAU_S), rates,
                                         omega_r_rad_s, _TRACK_TAU_S, self._dt_rate)
            else:
                tq = rate_loop_torque_nm(self.model, self._rates_sp, rates, omega_r_rad_s, self._tau_rate_s,
                                         self._dt_rate)
            mx = self.mixer
            u1, t_roll, t_pitch = roll_pitch_priority(u1, tq[0], tq[1], mx.u1_min_n, mx.u1_max_n, mx.arm_m)
            tq = (t_roll, t_pitch, tq[2])
            tr = tq[2]
            if tr:
                lim = gyro_yaw_limit_nm(self.model, rates, u1, self.u_max[1])
                tr = min(max(tr, -lim), lim)
            mix = self.mixer.mix(u1, tq[0], tq[1], tr)
            tq = (tq[0], tq[1], tr)
            self._u = (u1, tq[0], tq[1], tq[2])
            self._mix = mix
        return self._mix

    def _refresh_params(self) -> None:
        """Cache the loop parameters (re-read whenever a PARAM_SET changed the store)."""
        p = self.params
        self._pver = p.version
        self._maxr = (p["max_rate_p_rad_s"], p["max_rate_q_rad_s"], p["max_rate_r_rad_s"])
        self._gains = (p.get("att_gain_roll_per_s", self._cfg_gains[0]),
                       p.get("att_gain_pitch_per_s", self._cfg_gains[1]),
                       p.get("att_gain_yaw_per_s", self._cfg_gains[2]))
        self._tau_rate_s = p["rate_tau_s"]
        if not self._px4:   # ArduPilot: a rate limit of 0 is no limit; MOT_THST_EXPO
            self._maxr = tuple(v if v > 0.0 else math.inf for v in self._maxr)
            self._expo = p.get("thrust_expo", apr.THST_EXPO)

    def _max_rates(self) -> tuple:
        if self.params.version != self._pver:
            self._refresh_params()
        return self._maxr

    def _outer(self, t_us: int, x) -> None:
        """Mode logic and the position controller (at the position-loop rate)."""
        if self._px4:
            self._land_detector(t_us, x)
        else:
            self._ap_land_detector(t_us, x)
        self._auto_disarm(t_us)
        self._failsafes(t_us)
        self._run_behaviour(t_us, x)
        if not self._px4 and self.armed and not self.landed and not self._idle:
            self._ap_learn_hover(x)

    def _ap_learn_hover(self, x) -> None:
        """MOT_HOVER_LEARN: the throttle of a level, steady flight filtered into MOT_THST_HOVER (not in the
        manual-throttle modes, which here are the levelled ones)."""
        p = self.params
        if p.get("hover_learn", 0) < 1 or self._behaviour is Behaviour.LEVEL:
            return
        h = p["hover_thrust"]
        new = apr.learn_hover(h, self._thrust, self._dt_pos, x[5], x[6], x[7])
        if new != h:
            p.set("hover_thrust", new)

    def _land_detector(self, t_us: int, x) -> None:
        alt = -x[2]
        if self.landed:
            if alt > _TAKEOFF_ALT_M:
                self.landed = False
                self._contact_us = None
                if self.armed:
                    self._flown = True
                    self._say(Severity.INFO, "Takeoff detected")
            return
        thrust_cmd = self._u[0] / self.u1_max_n if self.armed else 0.0
        contact = (alt < _CONTACT_ALT_M and abs(x[5]) < 0.3 and math.hypot(x[3], x[4]) < 0.5
                   and thrust_cmd < 0.9 * self.params["hover_thrust"])
        if not contact:
            self._contact_us = None
            return
        detect_s = (px4_rules.land_detect_time_s(self._behaviour is not Behaviour.EXTERNAL) if self._px4
                    else LAND_DETECT_TIME_S)
        if self._contact_us is None:
            self._contact_us = t_us
        elif t_us - self._contact_us >= detect_s * 1e6:
            self.landed = True
            self._landed_since_us = t_us
            self._contact_us = None
            self._say(Severity.INFO, "Landing detected")
            self.pos_ctrl.reset()

    def _ap_thrust_demand(self, x) -> bool:
        """ArduPilot: something asks the motors for more than ground idle (a positive thrust or climb in
        GUIDED, a takeoff), or the vehicle is already off the ground."""
        if -x[2] > _TAKEOFF_ALT_M:
            return True
        b = self._behaviour
        if b is Behaviour.TAKEOFF:
            return True
        e = self._ext
        if b is Behaviour.EXTERNAL and e is not None and not self._guided_timed_out:
            return (e.thrust or 0.0) > 0.0 if e.climb_rate_m_s is None else e.climb_rate_m_s > 0.0
        return False

    def _ap_land_detector(self, t_us: int, x) -> None:
        """ArduCopter's land_complete (sitl.ardupilot_rules): set while disarmed and until the spool-up after
        the arming delay is complete with a thrust demand; set again by the land detector, which needs the
        throttle mix at its minimum (a descent its own position controller demands) for 1 s."""
        if not self.armed:
            self.landed = True
            self._contact_us = None
            self._spool_s = 0.0
            return
        if self.landed:
            if t_us - self._armed_us < apr.ARMING_DELAY_S * 1e6:
                return
            if not self._ap_thrust_demand(x):
                self._spool_s = 0.0          # ground idle
                return
            self._spool_s += self._dt_pos
            if self.motors_free:
                self.landed = False
                self._contact_us = None
                self._flown = True
            return
        b = self._behaviour
        landing = b is Behaviour.LAND or (b is Behaviour.RTL and self._rtl_phase == "land")
        e = self._ext
        descent = landing or (b is Behaviour.EXTERNAL and e is not None and not self._guided_timed_out
                              and e.climb_rate_m_s is not None and e.climb_rate_m_s < 0.0)
        qt = e.q if (e is not None and e.q is not None) else self._q_sp
        tilt = math.acos(min(max(1.0 - 2.0 * (qt[1] * qt[1] + qt[2] * qt[2]), -1.0), 1.0))
        thrust_cmd = self._u[0] / self.u1_max_n
        contact = (-x[2] < _CONTACT_ALT_M and abs(x[5]) < 0.3 and math.hypot(x[3], x[4]) < 0.5
                   and (thrust_cmd < 0.9 * self.params["hover_thrust"] or self.pos_ctrl.z_limit == -1)
                   and apr.throttle_mix_min(landing, descent, tilt))
        if not contact:
            self._contact_us = None
            return
        if self._contact_us is None:
            self._contact_us = t_us
        elif t_us - self._contact_us >= apr.LAND_DETECTOR_TRIGGER_S * 1e6:
            self.landed = True
            self._landed_since_us = t_us
            self._contact_us = None
            self._spool_s = 0.0
            self.pos_ctrl.reset()

    def _auto_disarm(self, t_us: int) -> None:
        if not (self.armed and self.landed):
            return
        since = max(self._landed_since_us, self._armed_us)
        b = self._behaviour
        if not self._px4 and (b is Behaviour.LAND or (b is Behaviour.RTL and self._rtl_phase == "land")):
            self._disarm("Disarming motors")
            return
        if self._px4:
            delay = self.params["disarm_land_s"] if self._flown else self.params["disarm_preflight_s"]
        else:
            delay = self.params["disarm_land_s"]
        if delay > 0.0 and t_us - since >= delay * 1e6:
            if not self._px4:
                self._disarm("Disarming motors")
                return
            self._disarm("Disarmed by landing" if self._flown else "Disarmed by auto preflight disarming")

    def _failsafes(self, t_us: int) -> None:
        if self.mode.behaviour is not Behaviour.EXTERNAL:
            return
        if self._px4:
            if self.stream.age_us(t_us) <= self.params["of_loss_timeout_s"] * 1e6:
                return
            if not self.armed:  # PX4 takes no failsafe action while disarmed: it stays in OFFBOARD
                return
            action = int(self.params["of_loss_action"])
            name = px4_rules.offboard_loss_mode(action) if action in PX4_FAILSAFE_MODES else None
            self.failsafe = True
            if name is None:
                self._say(Severity.CRITICAL, "Failsafe activated")  # PX4's text (the action is in its events)
                if action == 6:
                    self.terminated = True
                self._disarm("Disarmed by failsafe")
                self.failsafe = action == 6
                self._switch(find_mode(self.personality, "AUTO.LOITER"))
                return
            spec = find_mode(self.personality, name)
            self._say(Severity.CRITICAL, "Failsafe activated")
            self._switch(spec)
            return
        e = self._ext
        if e is not None and not self._guided_timed_out and t_us - e.t_us > self.params["guid_timeout_s"] * 1e6:
            self._guided_timed_out = True   # (ArduCopter says nothing)
            self.pos_ctrl.reset()
            self._yaw_sp = self._x[8]
            self._target = [None, None, self._x[2]]

    def _enter(self, b: Behaviour) -> None:
        """Initialise a behaviour from the current state."""
        x = self._x
        self._behaviour = b
        self._yaw_sp = x[8]
        self._rtl_phase = ""
        self.pos_ctrl.reset()
        if b is Behaviour.POS_HOLD:
            self._target = [x[0], x[1], x[2]]
        elif b is Behaviour.ALT_HOLD:
            self._target = [None, None, x[2]]
        elif b is Behaviour.TAKEOFF:
            alt = self._takeoff_alt_m if self._takeoff_alt_m is not None else self.params["takeoff_alt_m"]
            self._target = [x[0], x[1], self.home_ned_m[2] - alt]
        elif b is Behaviour.LAND:
            self._target = [x[0], x[1], None]
        elif b is Behaviour.RTL:
            self._rtl_phase = "climb"
            home = self.home_ned_m
            if self._px4:  # PX4's return-altitude cone: near home it returns at its altitude
                up = px4_rules.rtl_return_alt_m(math.hypot(x[0] - home[0], x[1] - home[1]), home[2] - x[2],
                                                self.params["rtl_alt_m"])
                self._target = [x[0], x[1], home[2] - up]
                self._say(Severity.INFO, f"RTL: start return at {self._home_amsl_m + up:.0f} m ({up:.0f} m above "
                                         "destination)")
            else:
                self._target = [x[0], x[1], min(x[2], home[2] - self.params["rtl_alt_m"])]
        else:
            self._target = [None, None, None]

    def _land_speed(self, alt_m: float) -> float:
        if self._px4 and alt_m <= px4_rules.LAND_CRAWL_ALT_M:
            return px4_rules.LAND_CRAWL_SPEED_M_S
        slow = self.params["land_speed_m_s"]
        fast = max(self.params.get("max_descent_m_s", self.params.get("climb_rate_dn_m_s", slow)), slow)
        if alt_m <= _LAND_ALT_SLOW_M:
            return slow
        if alt_m >= _LAND_ALT_FAST_M:
            return fast
        return slow + (fast - slow) * (alt_m - _LAND_ALT_SLOW_M) / (_LAND_ALT_FAST_M - _LAND_ALT_SLOW_M)

    def _run_behaviour(self, t_us: int, x) -> None:
        b = self._behaviour
        p = self.params
        self._source = "internal"
        self._idle = False
        self._yaw_ff = 0.0
        if not self.armed or (not self._px4 and self.landed and b is not Behaviour.TAKEOFF
                                  and (b is not Behaviour.EXTERNAL or not self._ap_thrust_demand(x))):
            # (ArduPilot on the ground: ground idle until the spool-up after the arming delay is complete)
            self._idle = True
            return
        if not self._px4 and not self.motors_free:
            self._idle = True
            return
        if b is Behaviour.EXTERNAL:
            e = self._ext
            if e is None:  # PX4 OFFBOARD without any setpoint cannot happen (entry needs the stream)
                self._enter(Behaviour.POS_HOLD)
                b = Behaviour.POS_HOLD
            elif not self._px4 and self._guided_timed_out:
                self._level_alt_hold(x)
                return
            elif not self._px4 and e.climb_rate_m_s is not None:
                self._source = e.kind
                self._climb_rate_thrust(x, e.climb_rate_m_s)
                return
            else:
                self._source = e.kind
                return
        if b is Behaviour.TAKEOFF:
            speed = p.get("takeoff_speed_m_s", p.get("climb_rate_up_m_s", 1.0))
            self._position_step(x, self._target, (None, None, None), max_climb=speed)
            if abs(x[2] - self._target[2]) < _TAKEOFF_DONE_TOL_M:
                target = list(self._target)
                if self._px4:
                    self._say(Severity.INFO, "Takeoff complete, holding")
                    self._switch(find_mode(self.personality, "AUTO.LOITER"))
                else:
                    self._guided_takeoff = False
                    self._enter(Behaviour.POS_HOLD)
                self._target = target  # hold at the takeoff setpoint, not where the climb was cut
            return
        if self.landed and b in (Behaviour.POS_HOLD, Behaviour.ALT_HOLD, Behaviour.LEVEL, Behaviour.LAND):
            self._idle = True
            return
        if b is Behaviour.POS_HOLD:
            self._position_step(x, self._target, (None, None, None))
        elif b is Behaviour.ALT_HOLD:
            self._level_alt_hold(x)
        elif b is Behaviour.LEVEL:
            self._q_sp = quat_yaw(self._yaw_sp)
            self._thrust = p["hover_thrust"]
        elif b is Behaviour.LAND:
            self._position_step(x, self._target, (None, None, self._land_speed(-x[2])))
        elif b is Behaviour.RTL:
            self._rtl_step(x)

    def _level_alt_hold(self, x) -> None:
        p = self.params
        acc = self.pos_ctrl.update(x[0:3], x[3:6], (None, None, self._target[2]), (None, None, None),
                                   self._dt_pos, p.get("max_speed_xy_m_s", 5.0), self._max_climb(),
                                   self._max_descent())
        self._q_sp = quat_yaw(self._yaw_sp)
        self._source = "internal"
        self._thrust = vertical_thrust(acc[2], p["hover_thrust"], self.g, math.cos(x[6]) * math.cos(x[7]),
                                       p.get("min_thrust", 0.12))
        self._mark_thrust_limit(p)

    def _climb_rate_thrust(self, x, climb_m_s: float) -> None:
        p = self.params
        acc = self.pos_ctrl.update(x[0:3], x[3:6], (None, None, None), (None, None, -climb_m_s), self._dt_pos,
                                   5.0, self._max_climb(), self._max_descent())
        self._thrust = vertical_thrust(acc[2], p["hover_thrust"], self.g, math.cos(x[6]) * math.cos(x[7]),
                                       p.get("min_thrust", 0.12))
        self._mark_thrust_limit(p)

    def _max_climb(self) -> float:
        p = self.params
        return p.get("max_climb_m_s", p.get("climb_rate_up_m_s", 3.0))

    def _max_descent(self) -> float:
        p = self.params
        return p.get("max_descent_m_s", p.get("climb_rate_dn_m_s", 1.5))

    def _position_step(self, x, target, vel_ff, max_climb: float | None = None) -> None:
        p = self.params
        acc = self.pos_ctrl.update(x[0:3], x[3:6], target, vel_ff, self._dt_pos, p.get("max_speed_xy_m_s", 5.0),
                                   self._max_climb() if max_climb is None else max_climb, self._max_descent())
        self._q_sp, self._thrust = thrust_vector_attitude(acc, self._yaw_sp, p["hover_thrust"], self.g,
                                                          math.radians(p["max_tilt_deg"]), p.get("min_thrust", 0.12))
        self._mark_thrust_limit(p)

    def _mark_thrust_limit(self, p) -> None:
        lo = p.get("min_thrust", 0.12)
        self.pos_ctrl.z_limit = 1 if self._thrust >= 1.0 else (-1 if self._thrust <= lo + 1e-9 else 0)

    def _rtl_step(self, x) -> None:
        home = self.home_ned_m
        if self._rtl_phase == "climb":
            self._position_step(x, self._target, (None, None, None))
            if abs(x[2] - self._target[2]) < 0.3:
                self._rtl_phase = "return"
                self._target = [home[0], home[1], self._target[2]]
                if not self._px4:
                    self._say(Severity.INFO, "RTL: returning home")
        elif self._rtl_phase == "return":
            self._position_step(x, self._target, (None, None, None))
            if math.hypot(x[0] - home[0], x[1] - home[1]) < 1.0 and math.hypot(x[3], x[4]) < 0.5:
                self._rtl_phase = "land"
                self._target = [home[0], home[1], None]
                self.pos_ctrl.reset()
                self._say(Severity.INFO, "RTL: land at destination" if self._px4 else "RTL: landing")
        else:
            if self.landed:
                self._idle = True
                return
            self._position_step(x, self._target, (None, None, self._land_speed(-x[2])))


def _normalised(q) -> tuple | None:
    try:
        vals = tuple(float(v) for v in q)
    except (TypeError, ValueError):
        return None
    if len(vals) != 4:
        return None
    n = math.sqrt(sum(v * v for v in vals))
    if not (math.isfinite(n) and n > 1e-6):
        return None
    return tuple(v / n for v in vals)
