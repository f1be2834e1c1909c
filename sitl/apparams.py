"""Autopilot parameters of the emulated vehicle, served by the MAVLink parameter protocol.

Each parameter has a wire name (the autopilot's own: ``COM_OF_LOSS_T``, ``GUID_OPTIONS`` ...), a wire type
(MAV_PARAM_TYPE_INT32 or REAL32), and an internal key with an SI value that the autopilot logic reads
(``store["of_loss_timeout_s"]``). ``wire = internal * scale`` converts units (ArduPilot's cm/s, degrees for
rate limits ...). Defaults come from ``params/sitl.yaml`` and ``params/vehicle.yaml``.

Wire encoding of integer parameters in PARAM_VALUE.param_value (a float field):

* PX4 packs the int32 bytewise into the float (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE);
* ArduPilot casts it to float (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from sitl import px4_rules
from sitl.modes import Personality

__all__ = ["MAV_PARAM_TYPE_INT32", "MAV_PARAM_TYPE_REAL32", "ParamError", "ParamSpec", "ParamStore",
           "build_param_store"]

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
_INT_TYPES = (1, 2, 3, 4, 5, 6, 7, 8)  # MAV_PARAM_TYPE_UINT8 .. INT64


class ParamError(ValueError):
    """A parameter write was refused (unknown name, read-only, non-finite, out of range, not an integer)."""


@dataclass(frozen=True)
class ParamSpec:
    """Declaration of one autopilot parameter.

    Attributes
    ----------
    name : str
        Wire name (at most 16 characters).
    key : str
        Internal key read by the autopilot.
    is_int : bool
        MAV_PARAM_TYPE_INT32 on the wire (else REAL32).
    default : float
        Default internal value [SI unit of the key].
    lo, hi : float
        Accepted internal range, inclusive.
    scale : float
        wire value = internal value * scale.
    unit : str
        Unit of the wire value.
    doc : str
        One-line description.
    read_only : bool
        PARAM_SET is refused.
    wire_type : int
        MAV_PARAM_TYPE on the wire when it is not INT32 / REAL32 (ArduPilot's INT8, INT16), else 0.
    """

    name: str
    key: str
    is_int: bool
    default: float
    lo: float
    hi: float
    scale: float = 1.0
    unit: str = ""
    doc: str = ""
    read_only: bool = False
    wire_type: int = 0

    @property
    def param_type(self) -> int:
        """MAV_PARAM_TYPE of the wire value."""
        if self.wire_type:
            return self.wire_type
        return MAV_PARAM_TYPE_INT32 if self.is_int else MAV_PARAM_TYPE_REAL32


def _f32_bits_to_i32(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


def _i32_to_f32_bits(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


class ParamStore:
    """The parameter table of one vehicle: lookup by wire name or index, typed and validated writes.

    Parameters
    ----------
    specs : sequence of ParamSpec
        Parameters in index order (PARAM_VALUE.param_index).
    personality : Personality
        Selects the integer wire encoding (PX4 bytewise, ArduPilot C cast).
    """

    def __init__(self, specs, personality: Personality) -> None:
        self.specs: tuple[ParamSpec, ...] = tuple(specs)
        self.personality = personality
        names = [s.name for s in self.specs]
        if len(set(names)) != len(names) or any(len(n) > 16 for n in names):
            raise ValueError("parameter names must be unique and at most 16 characters")
        self._index = {s.name: i for i, s in enumerate(self.specs)}
        self._by_key = {s.key: s for s in self.specs}
        self.values: dict[str, float] = {s.key: float(s.default) for s in self.specs}
        #: incremented on every change, so that users can cache derived values
        self.version = 0

    def __len__(self) -> int:
        return len(self.specs)

    def __getitem__(self, key: str) -> float:
        """Internal SI value of ``key`` (KeyError if this personality has no such parameter)."""
        return self.values[key]

    def __contains__(self, key: str) -> bool:
        return key in self.values

    def get(self, key: str, default: float) -> float:
        """Internal SI value of ``key``, or ``default`` if this personality has no such parameter."""
        return self.values.get(key, default)

    def lookup(self, name: str) -> tuple[int, ParamSpec] | None:
        """(index, spec) of a wire name, or None."""
        i = self._index.get(name)
        return None if i is None else (i, self.specs[i])

    def set(self, key: str, value: float) -> None:
        """Set an internal value [SI], validated against the spec's range (ParamError otherwise)."""
        spec = self._by_key[key]
        self._validate(spec, float(value))
        self.values[key] = float(value)
        self.version += 1

    def wire_value(self, spec: ParamSpec) -> float:
        """PARAM_VALUE.param_value of ``spec``: float, or an int32 encoded as this personality encodes it."""
        v = self.values[spec.key] * spec.scale
        if not spec.is_int:
            return v
        iv = int(round(v))
        return _i32_to_f32_bits(iv) if self.personality is Personality.PX4 else float(iv)

    def set_from_wire(self, name: str, param_value: float, param_type: int) -> ParamSpec:
        """Apply a PARAM_SET.

        Parameters
        ----------
        name : str
            Wire name.
        param_value : float
            PARAM_SET.param_value (bytewise int32 for PX4 integer types).
        param_type : int
            PARAM_SET.param_type (MAV_PARAM_TYPE).

        Returns
        -------
        ParamSpec
            The parameter that changed.

        Raises
        ------
        ParamError
            Unknown or read-only parameter, or an invalid value (the stored value is unchanged).
        """
        hit = self.lookup(name)
        if hit is None:
            raise ParamError(f"unknown parameter {name!r}")
        spec = hit[1]
        if spec.read_only:
            raise ParamError(f"parameter {name} is read-only")
        px4 = self.personality is Personality.PX4
        if px4 and param_type != spec.param_type:
            # PX4 writes nothing unless the declared type matches (INT32 for integers, REAL32 for floats);
            # ArduPilot ignores param_type and converts the value to the parameter's own type.
            raise ParamError(f"param types mismatch param: {name} (type {param_type}, expected {spec.param_type})")
        if param_type in _INT_TYPES and px4:
            wire = float(_f32_bits_to_i32(param_value))
        else:
            wire = float(param_value)
        if not math.isfinite(wire):
            raise ParamError(f"parameter {name}: non-finite value {wire}")
        if spec.is_int and wire != round(wire):
            raise ParamError(f"parameter {name} is an integer, got {wire}")
        internal = wire / spec.scale
        self._validate(spec, internal)
        self.values[spec.key] = internal
        self.version += 1
        return spec

    @staticmethod
    def _validate(spec: ParamSpec, internal: float) -> None:
        if not (math.isfinite(internal) and spec.lo <= internal <= spec.hi):
            raise ParamError(f"parameter {spec.name}: {internal * spec.scale:g} {spec.unit} outside "
                             f"[{spec.lo * spec.scale:g}, {spec.hi * spec.scale:g}]")


def build_param_store(personality: Personality, sitl_cfg, vehicle_cfg) -> ParamStore:
    """The parameter table of a personality, with defaults from the sitl and vehicle config sections.

    Parameters
    ----------
    personality : Personality
    sitl_cfg : SitlConfig (flightctl.config)
    vehicle_cfg : VehicleConfig (flightctl.config)

    Returns
    -------
    ParamStore
    """
    il, pl = sitl_cfg.inner_loops, sitl_cfg.position_loop
    hover = vehicle_cfg.mass_kg * vehicle_cfg.gravity_m_s2 / vehicle_cfg.u1_max_n
    deg = 180.0 / math.pi
    common_rate = [
        ("rate_tau_s", il.rate_time_constant_s, 0.002, 2.0, 1.0, "s", "SITL: tau_rate of the first-order rate loop"),
    ]
    if personality is Personality.PX4:
        px = sitl_cfg.px4
        rate_max = [math.radians(v) for v in px.mc_rate_max_deg_s]  # PX4's own whole degrees on the wire
        specs = [
            ParamSpec("COM_OF_LOSS_T", "of_loss_timeout_s", False, px.com_of_loss_t_s, 0.001, 60.0, 1.0, "s",
                      "offboard stream loss timeout"),
            ParamSpec("COM_OBL_RC_ACT", "of_loss_action", True, px.com_obl_rc_act, 0, 7, 1.0, "",
                      "offboard loss action: 0 Position 1 Altitude 2 Stabilized 3 Return 4 Land 5 Hold 6 Terminate "
                      "7 Disarm"),
            ParamSpec("COM_DISARM_LAND", "disarm_land_s", False, px.com_disarm_land_s, 0.0, 600.0, 1.0, "s",
                      "auto-disarm delay after landing (0 = off)"),
            ParamSpec("COM_DISARM_PRFLT", "disarm_preflight_s", False, px.com_disarm_prflt_s, 0.0, 600.0, 1.0, "s",
                      "auto-disarm if no takeoff after arming (0 = off)"),
            ParamSpec("MIS_TAKEOFF_ALT", "takeoff_alt_m", False, px.mis_takeoff_alt_m, 0.1, 1000.0, 1.0, "m",
                      "default takeoff altitude"),
            ParamSpec("MPC_LAND_SPEED", "land_speed_m_s", False, px.mpc_land_speed_m_s, 0.05, 10.0, 1.0, "m/s",
                      "landing descent rate"),
            ParamSpec("MPC_TKO_SPEED", "takeoff_speed_m_s", False, px.mpc_tko_speed_m_s, 0.05, 10.0, 1.0, "m/s",
                      "takeoff climb rate"),
            ParamSpec("MPC_THR_HOVER", "hover_thrust", False, hover, 0.05, 0.95, 1.0, "",
                      "normalised hover thrust of the position controller"),
            ParamSpec("MPC_THR_MIN", "min_thrust", False, pl.min_thrust, 0.0, 0.5, 1.0, "",
                      "minimum normalised thrust in flight"),
            ParamSpec("MPC_TILTMAX_AIR", "max_tilt_deg", False, px.mpc_tiltmax_air_deg, 1.0, 80.0, 1.0, "deg",
                      "tilt limit of the position controller"),
            ParamSpec("MPC_XY_VEL_MAX", "max_speed_xy_m_s", False, pl.max_speed_xy_m_s, 0.1, 50.0, 1.0, "m/s",
                      "horizontal speed limit"),
            ParamSpec("MPC_Z_VEL_MAX_UP", "max_climb_m_s", False, pl.max_climb_m_s, 0.1, 20.0, 1.0, "m/s",
                      "climb-rate limit"),
            ParamSpec("MPC_Z_VEL_MAX_DN", "max_descent_m_s", False, pl.max_descent_m_s, 0.1, 20.0, 1.0, "m/s",
                      "descent-rate limit"),
            ParamSpec("RTL_RETURN_ALT", "rtl_alt_m", False, px.rtl_return_alt_m, 0.0, 1000.0, 1.0, "m",
                      "return altitude above home"),
            ParamSpec("MC_ROLLRATE_MAX", "max_rate_p_rad_s", False, rate_max[0], 0.1, 30.0, deg, "deg/s",
                      "roll-rate limit"),
            ParamSpec("MC_PITCHRATE_MAX", "max_rate_q_rad_s", False, rate_max[1], 0.1, 30.0, deg, "deg/s",
                      "pitch-rate limit"),
            ParamSpec("MC_YAWRATE_MAX", "max_rate_r_rad_s", False, rate_max[2], 0.1, 30.0, deg, "deg/s",
                      "yaw-rate limit"),
            ParamSpec("MC_ROLL_P", "att_gain_roll_per_s", False, px.mc_att_p_per_s[0], 0.0, 50.0, 1.0, "1/s",
                      "roll attitude gain"),
            ParamSpec("MC_PITCH_P", "att_gain_pitch_per_s", False, px.mc_att_p_per_s[1], 0.0, 50.0, 1.0, "1/s",
                      "pitch attitude gain"),
            ParamSpec("MC_YAW_P", "att_gain_yaw_per_s", False, px.mc_att_p_per_s[2], 0.0, 50.0, 1.0, "1/s",
                      "yaw attitude gain"),
            ParamSpec("MAV_SYS_ID", "sysid", True, sitl_cfg.system_id, 1, 255, 1.0, "", "MAVLink system id",
                      read_only=True),
        ]
        specs += [ParamSpec("SIM_RATE_TAU", k, False, v, lo, hi, sc, u, d) for k, v, lo, hi, sc, u, d in common_rate]
        specs += [ParamSpec(*row) for row in px4_rules.EXTRA_PARAMS]
    else:
        specs = ardupilot_param_specs(sitl_cfg, hover, il.max_rate_rad_s)
        specs += [ParamSpec("SIM_RATE_TAU", k, False, v, lo, hi, sc, u, d) for k, v, lo, hi, sc, u, d in common_rate]
    return ParamStore(specs, personality)


_I8, _I16 = 2, 4  # MAV_PARAM_TYPE_INT8, MAV_PARAM_TYPE_INT16


def ardupilot_param_specs(sitl_cfg, hover: float, max_rate_rad_s) -> list:
    """ArduCopter 4.7's parameters that the ArduPilot personality serves: its names, wire types (AP_Int8 ->
    INT8, AP_Int16 -> INT16, AP_Int32 -> INT32, AP_Float -> REAL32) and defaults.

    ATC_RATE_R/P/Y_MAX default to 0, ArduPilot's "no limit" (internally infinite); MOT_THST_HOVER starts at
    the vehicle's own hover thrust and is learnt in flight (MOT_HOVER_LEARN 2).
    """
    ap = sitl_cfg.ardupilot
    deg = 180.0 / math.pi
    del max_rate_rad_s  # ArduCopter's default is no limit (0)
    return [
        ParamSpec("GUID_OPTIONS", "guid_options", True, ap.guid_options, 0, 65535, 1.0, "",
                  "guided options; bit 3 (8): SET_ATTITUDE_TARGET thrust is thrust"),
        ParamSpec("GUID_TIMEOUT", "guid_timeout_s", False, ap.guid_timeout_s, 0.1, 5.0, 1.0, "s",
                  "attitude-target timeout in GUIDED / GUIDED_NOGPS"),
        ParamSpec("ATC_ANGLE_BOOST", "angle_boost", True, 1, 0, 1, 1.0, "",
                  "angle boost: GUIDED thrust (GUID_OPTIONS bit 3) divided by cos(tilt), as ArduCopter does",
                  wire_type=_I8),
        ParamSpec("WPNAV_SPEED_UP", "climb_rate_up_m_s", False, ap.wpnav_speed_up_m_s, 0.1, 10.0, 100.0, "cm/s",
                  "climb rate for thrust 1 (climb-rate mode), and takeoff"),
        ParamSpec("WPNAV_SPEED_DN", "climb_rate_dn_m_s", False, ap.wpnav_speed_dn_m_s, 0.1, 5.0, 100.0, "cm/s",
                  "descent rate for thrust 0 (climb-rate mode)"),
        ParamSpec("LAND_SPEED", "land_speed_m_s", True, ap.land_speed_m_s, 0.3, 2.0, 100.0, "cm/s",
                  "final descent rate in LAND", wire_type=_I16),
        ParamSpec("DISARM_DELAY", "disarm_land_s", True, ap.disarm_delay_s, 0, 127, 1.0, "s",
                  "auto-disarm delay when landed (0 = off)", wire_type=_I8),
        ParamSpec("PILOT_TKOFF_ALT", "pilot_takeoff_alt_m", False, 0.0, 0.0, 10.0, 100.0, "cm",
                  "pilot takeoff altitude (a pilot's throttle takeoff; not used by NAV_TAKEOFF)"),
        ParamSpec("RTL_ALT", "rtl_alt_m", True, ap.rtl_alt_m, 0.0, 3000.0, 100.0, "cm",
                  "return altitude above home"),
        ParamSpec("MOT_THST_HOVER", "hover_thrust", False, hover, 0.125, 0.6875, 1.0, "",
                  "normalised hover thrust (learnt in flight with MOT_HOVER_LEARN 2)"),
        ParamSpec("MOT_HOVER_LEARN", "hover_learn", True, 2, 0, 2, 1.0, "",
                  "hover-thrust learning: 0 off, 1 learn, 2 learn and save", wire_type=_I8),
        ParamSpec("MOT_THST_EXPO", "thrust_expo", False, 0.65, -1.0, 1.0, 1.0, "",
                  "motor thrust curve ArduPilot inverts (the SITL's motors have 0.65)"),
        ParamSpec("MOT_SPOOL_TIME", "spool_time_s", False, 0.5, 0.05, 2.0, 1.0, "s",
                  "spool-up time from ground idle to full throttle range"),
        ParamSpec("ANGLE_MAX", "max_tilt_deg", True, 30.0, 10.0, 80.0, 100.0, "cdeg",
                  "tilt limit", wire_type=_I16),
        ParamSpec("ATC_RATE_R_MAX", "max_rate_p_rad_s", False, 0.0, 0.0, 30.0, deg, "deg/s",
                  "roll-rate limit (0 = none)"),
        ParamSpec("ATC_RATE_P_MAX", "max_rate_q_rad_s", False, 0.0, 0.0, 30.0, deg, "deg/s",
                  "pitch-rate limit (0 = none)"),
        ParamSpec("ATC_RATE_Y_MAX", "max_rate_r_rad_s", False, 0.0, 0.0, 30.0, deg, "deg/s",
                  "yaw-rate limit (0 = none)"),
        ParamSpec("MAV_SYSID", "sysid", True, sitl_cfg.system_id, 1, 255, 1.0, "", "MAVLink system id",
                  read_only=True, wire_type=_I16),
    ]
