"""Typed, validated configuration loaded from the YAML files in ``params/``.

Format: one YAML file per section -- ``vehicle``, ``controller``, ``estimator``, ``sensors``, ``sim``,
``mission``, ``sitl`` -- each a mapping whose keys are exactly the attribute names of the matching frozen
dataclass below (``cfg.vehicle.mass_kg``, ``cfg.controller.axes.roll.lambda_per_s``, ...). Nested
mappings become nested dataclasses, lists of numbers become tuples of floats, ``mission.profiles``
is a ``dict`` name -> :class:`MissionProfile` and ``segments`` a tuple of :class:`MissionSegment`.
Units are SI and are also in the key names. Every field declares in ``dataclasses.field(metadata=...)``
its ``unit``, ``min``/``max`` (``min_open``/``max_open`` for strict bounds), ``choices`` (strings),
``length`` (vectors) and a one-line ``doc``; the loader validates against that metadata.

Numbers accept YAML ints and floats (also ``1e-5``, which plain YAML 1.1 would read as a string),
never booleans or strings. Unknown keys, missing keys and duplicated keys are errors. Every error is
a :class:`ConfigError` whose message names the file (or the command-line override), the dotted key
and what was expected, e.g.::

    params/vehicle.yaml: key 'vehicle.mass_kg': expected a number in kg within [0.05, 100], got 'heavy' (str)

Overrides are ``"dotted.key=value"`` strings (value parsed as YAML), e.g. ``"sim.wind.kind=gust"``,
``"sensors.gyro.bias=[0.01,0,0]"``, ``"mission.profiles.paper.segments[0].end_s=9"``.
"""

from __future__ import annotations

import copy
import functools
import math
import os
import re
import typing
from collections.abc import Mapping, Sequence
from dataclasses import MISSING, dataclass, field, fields, is_dataclass
from pathlib import Path
from types import UnionType
from typing import Any

import yaml

SECTIONS = ("vehicle", "controller", "estimator", "sensors", "sim", "mission", "sitl")


class ConfigError(ValueError):
    """Invalid configuration: the message names the file or override, the dotted key and the expectation."""


def _f(unit: str | None, doc: str, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
       hi_open: bool = False, length: int | None = None, choices: tuple[str, ...] | None = None,
       kinds: tuple[str, ...] | None = None, default: Any = MISSING, optional: bool = False) -> Any:
    """Declare a config field with its validation metadata (``kinds``: segment kinds it applies to;
    ``optional``: the key may be left out of the file, and then takes ``default``)."""
    md = {"unit": unit, "min": lo, "max": hi, "min_open": lo_open, "max_open": hi_open, "length": length,
          "choices": choices, "kinds": kinds, "doc": doc, "optional": optional}
    return field(metadata=md) if default is MISSING else field(default=default, metadata=md)


# ----------------------------------------------------------------------------------------------- vehicle
@dataclass(frozen=True)
class IdentifiedVehicle:
    """What ``flightctl identify`` measured (the ``identification`` block of a vehicle file it wrote)."""
    autopilot: str = _f(None, "autopilot flown, as its HEARTBEAT names it (PX4, ArduPilot)")
    firmware: str = _f(None, "autopilot firmware version (AUTOPILOT_VERSION), or 'unknown'")
    date_utc: str = _f(None, "when the identification flight was flown, ISO 8601 UTC")
    hover_thrust: float = _f("-", "normalised thrust that holds hover (measured in the hold)", 0.02, 0.98)
    hover_thrust_fit: float = _f("-", "hover thrust where the fitted thrust curve gives zero acceleration", 0.0, 1.0)
    thrust_slope_m_s2: float = _f("m/s^2", "vertical acceleration per unit of normalised thrust near hover", 0,
                                  500, lo_open=True)
    thrust_tau_s: float = _f("s", "time constant of the thrust -> vertical-acceleration response", 0, 2)
    thrust_delay_s: float = _f("s", "dead time of the thrust -> vertical-acceleration response", 0, 1)
    thrust_fit_r2: float = _f("-", "R^2 of the thrust-curve fit (1 = perfect)", None, 1)
    rate_tau_s: tuple[float, ...] = _f("s", "closed-loop body-rate time constant, roll / pitch / yaw", 0, 2, length=3)
    rate_delay_s: tuple[float, ...] = _f("s", "closed-loop body-rate dead time, roll / pitch / yaw", 0, 1, length=3)
    rate_gain: tuple[float, ...] = _f("-", "closed-loop body-rate steady-state gain, roll / pitch / yaw", 0, 5,
                                      length=3)
    rate_fit_r2: tuple[float, ...] = _f("-", "R^2 of the body-rate fits, roll / pitch / yaw", None, 1, length=3)
    attitude_hz: float = _f("Hz", "attitude telemetry delivered (ATTITUDE and ATTITUDE_QUATERNION)", 0)
    imu_hz: float = _f("Hz", "HIGHRES_IMU delivered", 0)
    local_position_hz: float = _f("Hz", "LOCAL_POSITION_NED delivered", 0)
    clock_lag_ms_p50: float = _f("ms", "telemetry clock behind the TIMESYNC clock, median (0 in lockstep)")
    attitude_tau_s: tuple[float, ...] | None = _f("s", "closed-loop attitude time constant (attitude setpoints), "
                                                  "roll / pitch (absent: not measured)", 0, 2, length=2,
                                                  default=None, optional=True)
    attitude_delay_s: tuple[float, ...] | None = _f("s", "closed-loop attitude dead time, roll / pitch", 0, 1,
                                                    length=2, default=None, optional=True)
    attitude_gain: tuple[float, ...] | None = _f("-", "closed-loop attitude steady-state gain, roll / pitch", 0, 5,
                                                 length=2, default=None, optional=True)
    attitude_fit_r2: tuple[float, ...] | None = _f("-", "R^2 of the attitude fits, roll / pitch", None, 1, length=2,
                                                   default=None, optional=True)


@dataclass(frozen=True)
class VehicleConfig:
    """Quadcopter rigid-body and rotor parameters (params/vehicle.yaml); world NED, body FRD, '+' layout."""
    mass_kg: float = _f("kg", "total mass m", 0.05, 100)
    arm_length_m: float = _f("m", "arm length l, centre to rotor axis", 0.01, 5)
    inertia_kg_m2: tuple[float, ...] = _f("kg m^2", "principal moments J_x, J_y, J_z (FRD)", 0, lo_open=True, length=3)
    rotor_inertia_kg_m2: float = _f("kg m^2", "rotor inertia J_r (0 = no gyroscopic term)", 0)
    thrust_coeff_n_s2_per_rad2: float = _f("N s^2/rad^2", "K_T: T_i = K_T w_i^2", 0, lo_open=True)
    drag_torque_coeff_nm_s2_per_rad2: float = _f("N m s^2/rad^2", "K_d: Q_i = K_d w_i^2", 0, lo_open=True)
    linear_drag_n_s_per_m: tuple[float, ...] = _f("N s/m", "d_N, d_E, d_D world-axis linear drag", 0, length=3)
    rotational_drag_nm_s2_per_rad2: tuple[float, ...] = _f("N m s^2/rad^2", "K_4, K_5, K_6 rotational drag", 0,
                                                           length=3)
    gravity_m_s2: float = _f("m/s^2", "gravitational acceleration g", 1, 20)
    thrust_to_weight: float = _f("-", "U1_max / (m g); sets w_max = sqrt(T/W) w_hover", 1.05, 10)
    idle_fraction: float = _f("-", "w_min / w_max", 0, 0.9)
    motor_time_constant_s: float = _f("s", "first-order rotor lag tau_m; 0 = ideal", 0)
    front_rear_spin_cw: bool = _f(None, "rotors 1 and 3 turn clockwise seen from above")
    identification: IdentifiedVehicle | None = _f(None, "what flightctl identify measured on this vehicle (absent: "
                                                    "not identified)", default=None, optional=True)

    @property
    def hover_speed_rad_s(self) -> float:
        """Rotor speed at hover, w_h = sqrt(m g / (4 K_T)) [rad/s]."""
        return math.sqrt(self.mass_kg * self.gravity_m_s2 / (4.0 * self.thrust_coeff_n_s2_per_rad2))

    @property
    def max_speed_rad_s(self) -> float:
        """Maximum rotor speed, w_max = sqrt(thrust_to_weight) w_h [rad/s]."""
        return math.sqrt(self.thrust_to_weight) * self.hover_speed_rad_s

    @property
    def min_speed_rad_s(self) -> float:
        """Idle (minimum) rotor speed, w_min = idle_fraction w_max [rad/s]."""
        return self.idle_fraction * self.max_speed_rad_s

    @property
    def u1_max_n(self) -> float:
        """Maximum total thrust, U1_max = 4 K_T w_max^2 [N]."""
        return 4.0 * self.thrust_coeff_n_s2_per_rad2 * self.max_speed_rad_s ** 2

    @property
    def u1_min_n(self) -> float:
        """Minimum (idle) total thrust, U1_min = 4 K_T w_min^2 [N]."""
        return 4.0 * self.thrust_coeff_n_s2_per_rad2 * self.min_speed_rad_s ** 2

    @property
    def u2_max_nm(self) -> float:
        """Roll torque available about hover, U2_max = 2 l K_T (w_max^2 - w_h^2) [N m]."""
        return (2.0 * self.arm_length_m * self.thrust_coeff_n_s2_per_rad2
                * (self.max_speed_rad_s ** 2 - self.hover_speed_rad_s ** 2))

    @property
    def u3_max_nm(self) -> float:
        """Pitch torque available about hover, U3_max = U2_max ('+' layout is symmetric) [N m]."""
        return self.u2_max_nm

    @property
    def u4_max_nm(self) -> float:
        """Yaw torque available about hover, U4_max = 4 K_d (w_h^2 - w_min^2) [N m]."""
        return 4.0 * self.drag_torque_coeff_nm_s2_per_rad2 * (self.hover_speed_rad_s ** 2 - self.min_speed_rad_s ** 2)


# -------------------------------------------------------------------------------------------- controller
@dataclass(frozen=True)
class AxisGains:
    """Sliding-mode gains of one axis: s = e_dot + lambda e (translational units m, angular rad)."""
    lambda_per_s: float = _f("1/s", "sliding-surface slope lambda", 0, lo_open=True)
    k: float = _f("m/s^2 or rad/s^2", "switching gain k", 0)
    boundary_layer: float = _f("m/s or rad/s", "boundary-layer width Phi of sat(s / Phi)", 0, lo_open=True)
    sta_k1: float = _f("(m/s^2)/(m/s)^0.5 or (rad/s^2)/(rad/s)^0.5", "super-twisting gain k1", 0)
    sta_k2: float = _f("m/s^3 or rad/s^3", "super-twisting gain k2", 0)


@dataclass(frozen=True)
class AxesConfig:
    """Gains of the six controlled axes."""
    north: AxisGains = _f(None, "north position axis")
    east: AxisGains = _f(None, "east position axis")
    altitude: AxisGains = _f(None, "altitude axis")
    roll: AxisGains = _f(None, "roll angle axis")
    pitch: AxisGains = _f(None, "pitch angle axis")
    yaw: AxisGains = _f(None, "yaw angle axis")


@dataclass(frozen=True)
class ControllerConfig:
    """Sliding-mode controller settings (params/controller.yaml)."""
    switching: str = _f(None, "switching function", choices=("sign", "sat", "super_twisting"))
    max_tilt_deg: float = _f("deg", "clamp on |phi_d|, |theta_d| and the cos(phi)cos(theta) guard", 0, 80,
                             lo_open=True)
    min_vertical_accel_g: float = _f("g", "a_z' >= this * g in the thrust-vector inversion", 0, 1, lo_open=True)
    attitude_feedforward: bool = _f(None, "feed the reference's implied tilt (and rates) into roll/pitch")
    disturbance_feedforward: bool = _f(None, "subtract the estimated unmodelled acceleration w")
    axes: AxesConfig = _f(None, "per-axis sliding-mode gains")


# --------------------------------------------------------------------------------------------- estimator
@dataclass(frozen=True)
class TranslationalFilterConfig:
    """3-state [position, velocity, unmodelled accel w] Kalman filter per NED axis."""
    accel_noise_m_s2: float = _f("m/s^2", "sigma of the velocity random-walk driving noise", 0)
    w_rate_noise_m_s3: tuple[float, ...] = _f("m/s^3", "sigma of the w random-walk driving noise, per NED axis", 0, length=3)
    accel_meas_std_m_s2: float = _f("m/s^2", "R of the accelerometer as a measurement of w", 0, lo_open=True)
    position_meas_std_m: float = _f("m", "R of the horizontal position fix", 0, lo_open=True)
    baro_meas_std_m: float = _f("m", "R of the barometric altitude", 0, lo_open=True)
    initial_std: tuple[float, ...] = _f("m, m/s, m/s^2", "P0 sqrt-diagonal", 0, lo_open=True, length=3)
    thrust_scale: bool = _f(None, "estimate the thrust scale k (true thrust per mass over the model's) from the "
                            "body-z accelerometer, and fly with it", default=False, optional=True)
    thrust_scale_initial_std: float = _f("-", "P0 sigma of the thrust scale k", 0, 1, lo_open=True, default=0.3,
                                         optional=True)
    thrust_scale_accel_std_m_s2: float = _f("m/s^2", "R of the body-z specific force in the thrust-scale filter",
                                            0, lo_open=True, default=0.3, optional=True)
    thrust_scale_transfer: bool = _f(None, "keep the model's acceleration at the current thrust when k moves "
                                     "(w takes the difference)", default=True, optional=True)
    thrust_scale_rate_noise: float = _f("1/sqrt(s)", "density of the thrust scale's random walk (0: constant)", 0,
                                        1, default=0.0, optional=True)


@dataclass(frozen=True)
class AttitudeFilterConfig:
    """2-state [angle, Euler rate] Kalman filter per Euler angle."""
    angular_accel_noise_rad_s2: float = _f("rad/s^2", "sigma_u of the model angular acceleration", 0)
    angle_meas_std_rad: float = _f("rad", "R of the AHRS angle", 0, lo_open=True)
    rate_meas_std_rad_s: float = _f("rad/s", "R of the Euler rate from the gyro", 0, lo_open=True)
    initial_std: tuple[float, ...] = _f("rad, rad/s", "P0 sqrt-diagonal", 0, lo_open=True, length=2)


@dataclass(frozen=True)
class SensorEkfConfig:
    """Raw-sensor estimator (flightctl.estimation.sensor_ekf): attitude error-state EKF on gyro, accelerometer
    and magnetometer, altitude KF on barometer plus accelerometer, horizontal KF on position fixes."""
    gravity_m_s2: float = _f("m/s^2", "gravitational acceleration g", 1, 20)
    gyro_noise_rad_s: float = _f("rad/s/sqrt(Hz)", "gyro white-noise density (angle random walk)", 0, lo_open=True)
    gyro_bias_rw_rad_s2: float = _f("rad/s^2/sqrt(Hz)", "gyro bias random-walk density", 0)
    gyro_bias_limit_rad_s: float = _f("rad/s", "clamp on each estimated gyro bias component", 0, 1, lo_open=True)
    accel_dir_std: float = _f("-", "R of the unit gravity direction per update (~rad of tilt)", 0, 1, lo_open=True)
    accel_inflation_m_s2: float = _f("m/s^2", "| |f| - g | at which the gravity-direction sigma doubles", 0,
                                     lo_open=True)
    accel_skip_m_s2: float = _f("m/s^2", "skip the gravity update when | |f| - g | exceeds this", 0, lo_open=True)
    accel_update_every: int = _f("-", "gravity update every N IMU samples (mean specific force of the N)", 1, 1000)
    mag_std_rad: float = _f("rad", "R of the magnetometer heading", 0, lo_open=True)
    mag_min_interval_s: float = _f("s", "minimum time between two magnetometer heading updates", 0, 10)
    declination_rad: float = _f("rad", "magnetic declination, east positive (true = magnetic + declination)",
                                -3.1416, 3.1416)
    vert_accel_noise_m_s2: float = _f("m/s^2/sqrt(Hz)", "vertical accelerometer white-noise density", 0,
                                      lo_open=True)
    vert_accel_bias_rw_m_s3: float = _f("m/s^3/sqrt(Hz)", "vertical accelerometer bias random-walk density", 0)
    baro_std_m: float = _f("m", "R of the barometric altitude", 0, lo_open=True)
    horiz_accel_noise_m_s2: float = _f("m/s^2/sqrt(Hz)", "horizontal white-acceleration density of the N/E "
                                                         "constant-velocity filter", 0, lo_open=True)
    position_std_m: float = _f("m", "R of the horizontal position fix", 0, lo_open=True)
    initial_tilt_std_rad: float = _f("rad", "P0 sigma of roll and pitch (after the accelerometer initialisation)",
                                     0, lo_open=True)
    initial_yaw_std_rad: float = _f("rad", "P0 sigma of yaw (yaw0, before any magnetometer)", 0, lo_open=True)
    initial_gyro_bias_std_rad_s: float = _f("rad/s", "P0 sigma of each gyro bias", 0, lo_open=True)
    initial_pos_std_m: float = _f("m", "P0 sigma of the start position, each NED axis", 0, lo_open=True)
    initial_vel_std_m_s: float = _f("m/s", "P0 sigma of the start velocity, each NED axis", 0, lo_open=True)
    initial_accel_bias_std_m_s2: float = _f("m/s^2", "P0 sigma of the vertical accelerometer bias", 0,
                                            lo_open=True)
    gate_sigma: float = _f("-", "innovation gate: reject when NIS > gate_sigma^2 per dof", 0, lo_open=True)
    gate_reset_count: int = _f("-", "consecutive rejections of a sensor after which its next sample is fused "
                                    "ungated, with the covariance opened by the innovation", 1, 100000)
    max_imu_gap_s: float = _f("s", "IMU intervals longer than this are not integrated (counted as gaps)", 0, 10,
                              lo_open=True)


@dataclass(frozen=True)
class EstimatorConfig:
    """Kalman filter settings (params/estimator.yaml)."""
    translational: TranslationalFilterConfig = _f(None, "translational filters")
    attitude: AttitudeFilterConfig = _f(None, "attitude filters")
    gate_sigma: float = _f("-", "innovation gate: reject when NIS > gate_sigma^2 per dof", 0, lo_open=True)
    sensor_ekf: SensorEkfConfig = _f(None, "raw-sensor estimator (estimator 'sensor_ekf')")


# ----------------------------------------------------------------------------------------------- sensors
@dataclass(frozen=True)
class SensorConfig:
    """A sensor: white Gaussian noise plus constant bias, sampled at rate_hz (units per subclass)."""
    noise_std: float = _f("sensor unit", "white-noise standard deviation", 0)
    bias: tuple[float, ...] = _f("sensor unit", "constant bias", length=3)
    rate_hz: float = _f("Hz", "sample rate (<= sim.physics_rate_hz)", 1, 100000)


@dataclass(frozen=True)
class GyroConfig(SensorConfig):
    """Body-rate gyro, FRD [rad/s]."""
    noise_std: float = _f("rad/s", "white-noise standard deviation", 0)
    bias: tuple[float, ...] = _f("rad/s", "constant bias p, q, r", length=3)


@dataclass(frozen=True)
class AccelerometerConfig(SensorConfig):
    """Specific-force accelerometer, FRD [m/s^2]."""
    noise_std: float = _f("m/s^2", "white-noise standard deviation", 0)
    bias: tuple[float, ...] = _f("m/s^2", "constant bias x, y, z", length=3)


@dataclass(frozen=True)
class AttitudeSensorConfig(SensorConfig):
    """AHRS attitude, ZYX Euler [rad]."""
    noise_std: float = _f("rad", "white-noise standard deviation", 0)
    bias: tuple[float, ...] = _f("rad", "constant bias roll, pitch, yaw", length=3)


@dataclass(frozen=True)
class BarometerConfig(SensorConfig):
    """Barometric altitude, up-positive [m]."""
    noise_std: float = _f("m", "white-noise standard deviation", 0)
    bias: tuple[float, ...] = _f("m", "constant altitude bias", length=1)


@dataclass(frozen=True)
class PositionSensorConfig(SensorConfig):
    """Horizontal position fix, north and east [m]."""
    noise_std: float = _f("m", "white-noise standard deviation", 0)
    bias: tuple[float, ...] = _f("m", "constant bias north, east", length=2)


@dataclass(frozen=True)
class SensorsConfig:
    """Simulated sensor models (params/sensors.yaml)."""
    gyro: GyroConfig = _f(None, "gyro")
    accelerometer: AccelerometerConfig = _f(None, "accelerometer")
    attitude: AttitudeSensorConfig = _f(None, "AHRS attitude")
    barometer: BarometerConfig = _f(None, "barometer")
    position: PositionSensorConfig = _f(None, "horizontal position fix")


# --------------------------------------------------------------------------------------------------- sim
@dataclass(frozen=True)
class WindConfig:
    """Wind model; the air's velocity, NED."""
    kind: str = _f(None, "wind model", choices=("none", "constant", "gust", "turbulence"))
    mean_ned_m_s: tuple[float, ...] = _f("m/s", "constant wind velocity, NED", length=3)
    gust_peak_ned_m_s: tuple[float, ...] = _f("m/s", "1-cos discrete gust peak velocity, NED", length=3)
    gust_start_s: float = _f("s", "gust onset", 0)
    gust_duration_s: float = _f("s", "gust length", 0, lo_open=True)
    turbulence_intensity_m_s: float = _f("m/s", "Dryden sigma_u = sigma_v (sigma_w = half)", 0)
    turbulence_length_m: float = _f("m", "Dryden scale length", 0, lo_open=True)
    airspeed_m_s: float = _f("m/s", "reference airspeed for frozen turbulence", 0, lo_open=True)


@dataclass(frozen=True)
class SimConfig:
    """Simulation timing, randomness and environment (params/sim.yaml)."""
    physics_rate_hz: float = _f("Hz", "RK4 truth integration rate; a whole multiple of control_rate_hz", 1, 100000)
    control_rate_hz: float = _f("Hz", "estimator + controller tick rate", 1, 100000)
    seed: int = _f("-", "numpy Generator seed for all noise", 0)
    wind: WindConfig = _f(None, "wind model")

    @property
    def physics_substeps(self) -> int:
        """Physics steps per control tick, physics_rate_hz / control_rate_hz [-]."""
        return round(self.physics_rate_hz / self.control_rate_hz)


# ----------------------------------------------------------------------------------------------- mission
@dataclass(frozen=True)
class MissionSegment:
    """A timed mission segment; fields not used by its kind are None."""
    kind: str = _f(None, "segment type", choices=("goto", "land"))
    end_s: float = _f("s", "segment end time since mission start", 0, lo_open=True)
    target_ned_m: tuple[float, ...] | None = _f("m", "goto target position, NED", length=3, kinds=("goto",),
                                                default=None)
    smooth_s: float | None = _f("s", "goto reference smoothing time (0 = step)", 0, kinds=("goto",), default=None)
    descent_rate_m_s: float | None = _f("m/s", "land descent rate", 0, lo_open=True, kinds=("land",), default=None)
    idle_below_m: float | None = _f("m", "land: motors to idle below this altitude", 0, kinds=("land",),
                                    default=None)


@dataclass(frozen=True)
class MissionProfile:
    """A start, a heading and timed segments."""
    heading_deg: float = _f("deg", "commanded heading psi_d, 0 = North, 90 = East", -360, 360)
    start_ned_m: tuple[float, ...] = _f("m", "start position, NED", length=3)
    duration_s: float = _f("s", "mission length", 0, lo_open=True)
    metrics_window_s: tuple[float, ...] = _f("s", "[start, end] of the metrics window", 0, length=2)
    segments: tuple[MissionSegment, ...] = _f(None, "segments, end_s strictly increasing")


@dataclass(frozen=True)
class MissionConfig:
    """Mission profiles (params/mission.yaml)."""
    default: str = _f(None, "name of the profile flown by default (a key of profiles)")
    profiles: dict[str, MissionProfile] = _f(None, "profile name -> profile")

    @property
    def default_profile(self) -> MissionProfile:
        """The profile named by ``default``."""
        return self.profiles[self.default]


# -------------------------------------------------------------------------------------------------- sitl
@dataclass(frozen=True)
class HomeConfig:
    """Geodetic origin of the local NED frame, where the simulated vehicle starts."""
    lat_deg: float = _f("deg", "home latitude (WGS84)", -90, 90)
    lon_deg: float = _f("deg", "home longitude (WGS84)", -180, 180)
    alt_amsl_m: float = _f("m", "home altitude above mean sea level", -500, 9000)
    heading_deg: float = _f("deg", "initial heading psi_0, 0 = North, 90 = East", -360, 360)


@dataclass(frozen=True)
class InnerLoopConfig:
    """The emulated autopilot's attitude loop and first-order body-rate loop (docs/model.md §10)."""
    rate_time_constant_s: float = _f("s", "tau_rate: body rates follow w_dot = (w_sp - w) / tau_rate", 0.002, 2)
    rate_loop_hz: float = _f("Hz", "rate-loop rate; a whole divisor of sim.physics_rate_hz", 1, 100000)
    max_rate_rad_s: tuple[float, ...] = _f("rad/s", "body-rate setpoint limits p, q, r (MC_*RATE_MAX)", 0,
                                           lo_open=True, length=3)
    attitude_gain_per_s: tuple[float, ...] = _f("1/s", "attitude P gains roll, pitch, yaw (MC_ROLL_P ..)", 0,
                                                lo_open=True, length=3)
    attitude_loop_hz: float = _f("Hz", "attitude-loop rate; a whole divisor of sim.physics_rate_hz", 1, 100000)


@dataclass(frozen=True)
class PositionLoopConfig:
    """The emulated autopilot's cascaded position/velocity controller (Hold, Land, Takeoff, RTL, POSCTL)."""
    loop_hz: float = _f("Hz", "position-loop rate; a whole divisor of sim.physics_rate_hz", 1, 10000)
    pos_gain_xy_per_s: float = _f("1/s", "horizontal position P gain (MPC_XY_P)", 0, lo_open=True)
    pos_gain_z_per_s: float = _f("1/s", "vertical position P gain (MPC_Z_P)", 0, lo_open=True)
    vel_gain_xy_per_s: float = _f("1/s", "horizontal velocity P gain (MPC_XY_VEL_P_ACC)", 0, lo_open=True)
    vel_gain_z_per_s: float = _f("1/s", "vertical velocity P gain (MPC_Z_VEL_P_ACC)", 0, lo_open=True)
    vel_int_xy_per_s2: float = _f("1/s^2", "horizontal velocity I gain (MPC_XY_VEL_I_ACC)", 0)
    vel_int_z_per_s2: float = _f("1/s^2", "vertical velocity I gain (MPC_Z_VEL_I_ACC)", 0)
    max_speed_xy_m_s: float = _f("m/s", "horizontal speed limit", 0, lo_open=True)
    max_climb_m_s: float = _f("m/s", "climb-rate limit (MPC_Z_VEL_MAX_UP)", 0, lo_open=True)
    max_descent_m_s: float = _f("m/s", "descent-rate limit (MPC_Z_VEL_MAX_DN)", 0, lo_open=True)
    max_tilt_deg: float = _f("deg", "tilt limit of the position controller (MPC_TILTMAX_AIR)", 0, 80, lo_open=True)
    min_thrust: float = _f("-", "minimum normalised collective thrust in flight (MPC_THR_MIN)", 0, 0.5)


@dataclass(frozen=True)
class Px4Config:
    """PX4 personality: commander parameters (the PX4 parameter names are in the docs)."""
    com_of_loss_t_s: float = _f("s", "COM_OF_LOSS_T: offboard setpoint-stream loss timeout", 0, 60, lo_open=True)
    com_obl_rc_act: int = _f("-", "COM_OBL_RC_ACT: 0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land, 5 Hold, "
                                  "6 Terminate, 7 Disarm", 0, 7)
    offboard_min_rate_hz: float = _f("Hz", "setpoint rate below which the offboard stream counts as broken", 0,
                                     100, lo_open=True)
    offboard_min_stream_s: float = _f("s", "the stream must have run longer than this before OFFBOARD", 0, 60)
    com_disarm_land_s: float = _f("s", "COM_DISARM_LAND: auto-disarm delay after landing (0 = off)", 0, 600)
    com_disarm_prflt_s: float = _f("s", "COM_DISARM_PRFLT: auto-disarm if no takeoff after arming (0 = off)", 0, 600)
    mis_takeoff_alt_m: float = _f("m", "MIS_TAKEOFF_ALT: default takeoff altitude above home", 0, 1000, lo_open=True)
    mpc_land_speed_m_s: float = _f("m/s", "MPC_LAND_SPEED: descent rate in Land", 0, 10, lo_open=True)
    mpc_tko_speed_m_s: float = _f("m/s", "MPC_TKO_SPEED: climb rate in Takeoff", 0, 10, lo_open=True)
    rtl_return_alt_m: float = _f("m", "RTL_RETURN_ALT: return altitude above home", 0, 1000)
    # PX4's own defaults where the shared inner/position loop values differ (served as MC_* / MPC_TILTMAX_AIR)
    mc_att_p_per_s: tuple[float, ...] = _f("1/s", "MC_ROLL_P, MC_PITCH_P, MC_YAW_P", 0, 50, length=3,
                                           default=(6.5, 6.5, 2.8), optional=True)
    mc_rate_max_deg_s: tuple[float, ...] = _f("deg/s", "MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX", 0, 1800,
                                              lo_open=True, length=3, default=(220.0, 220.0, 200.0), optional=True)
    mpc_tiltmax_air_deg: float = _f("deg", "MPC_TILTMAX_AIR: tilt limit of the position controller", 0, 80,
                                    lo_open=True, default=45.0, optional=True)
    stream_min_interval_us: int = _f("us", "shortest interval of a stream (PX4 SITL's MAVLink loop: 8000, 200 Hz asked "
                                           "gives 125 Hz; 0 = none)", 0, 1000000, default=8000, optional=True)
    # the closed-loop body-rate response (sitl/px4_rate.py): 'px4' = dead time + second order, as real PX4 SIH
    # answers; 'first_order' = the first-order loop of inner_loops.rate_time_constant_s
    rate_model: str = _f(None, "body-rate response: px4 or first_order", choices=("px4", "first_order"),
                         default="first_order", optional=True)
    rate_delay_s: tuple[float, ...] = _f("s", "rate model 'px4': dead time roll / pitch / yaw", 0, 0.5, length=3,
                                         default=(0.0, 0.0, 0.09), optional=True)
    rate_natural_freq_rad_s: tuple[float, ...] = _f("rad/s", "rate model 'px4': natural frequency roll / pitch / yaw",
                                                    0, 500, lo_open=True, length=3, default=(17.0, 17.0, 12.0),
                                                    optional=True)
    rate_damping: tuple[float, ...] = _f("-", "rate model 'px4': damping ratio roll / pitch / yaw", 0, 10,
                                         lo_open=True, length=3, default=(0.65, 0.65, 2.0), optional=True)


@dataclass(frozen=True)
class ArduPilotConfig:
    """ArduPilot Copter personality: guided-mode and landing parameters (SI here; native units on the wire)."""
    guid_options: int = _f("-", "GUID_OPTIONS bitmask; bit 3 (8) = SET_ATTITUDE_TARGET thrust is thrust", 0, 65535)
    guid_timeout_s: float = _f("s", "GUID_TIMEOUT: attitude-target timeout in GUIDED / GUIDED_NOGPS", 0.1, 5)
    wpnav_speed_up_m_s: float = _f("m/s", "WPNAV_SPEED_UP: climb rate for thrust = 1 (climb-rate mode)", 0,
                                   20, lo_open=True)
    wpnav_speed_dn_m_s: float = _f("m/s", "WPNAV_SPEED_DN: descent rate for thrust = 0 (climb-rate mode)", 0,
                                   20, lo_open=True)
    land_speed_m_s: float = _f("m/s", "LAND_SPEED: final descent rate in LAND", 0, 10, lo_open=True)
    disarm_delay_s: int = _f("s", "DISARM_DELAY: auto-disarm delay when landed (0 = off)", 0, 127)
    pilot_takeoff_alt_m: float = _f("m", "PILOT_TKOFF_ALT: takeoff altitude when none is given", 0, 1000,
                                    lo_open=True)
    rtl_alt_m: float = _f("m", "RTL_ALT: return altitude above home", 0, 1000)
    ekf_time_constant_s: float = _f("s", "the reported position is the truth plus the sensors' error low-passed with "
                                         "this time constant, as an EKF's output (sitl/estimate.py; 0 = the raw "
                                         "sensors)", 0, 1000, default=0.0, optional=True)


@dataclass(frozen=True)
class BatteryConfig:
    """A simple battery: linear open-circuit voltage in state of charge, series resistance, current from thrust."""
    cells: int = _f("-", "series cells", 1, 14)
    capacity_mah: float = _f("mAh", "capacity", 0, 1e6, lo_open=True)
    full_cell_v: float = _f("V", "cell open-circuit voltage when full", 2, 5)
    empty_cell_v: float = _f("V", "cell open-circuit voltage when empty", 2, 5)
    internal_resistance_ohm: float = _f("ohm", "pack series resistance", 0, 10)
    hover_current_a: float = _f("A", "current at hover thrust (scales as thrust^1.5)", 0, 1000)
    avionics_current_a: float = _f("A", "current drawn when disarmed", 0, 100)
    low_pct: float = _f("%", "remaining charge that raises the low-battery warning", 0, 100)
    critical_pct: float = _f("%", "remaining charge below which arming is refused", 0, 100)


@dataclass(frozen=True)
class StreamRatesConfig:
    """Default telemetry rates of one link profile; 0 = not streamed (SET_MESSAGE_INTERVAL changes them)."""
    heartbeat_hz: float = _f("Hz", "HEARTBEAT", 0, 1000)
    sys_status_hz: float = _f("Hz", "SYS_STATUS", 0, 1000)
    highres_imu_hz: float = _f("Hz", "HIGHRES_IMU", 0, 1000)
    attitude_hz: float = _f("Hz", "ATTITUDE", 0, 1000)
    attitude_quaternion_hz: float = _f("Hz", "ATTITUDE_QUATERNION", 0, 1000)
    local_position_ned_hz: float = _f("Hz", "LOCAL_POSITION_NED", 0, 1000)
    global_position_int_hz: float = _f("Hz", "GLOBAL_POSITION_INT", 0, 1000)
    altitude_hz: float = _f("Hz", "ALTITUDE", 0, 1000)
    distance_sensor_hz: float = _f("Hz", "DISTANCE_SENSOR", 0, 1000)
    scaled_pressure_hz: float = _f("Hz", "SCALED_PRESSURE", 0, 1000)
    home_position_hz: float = _f("Hz", "HOME_POSITION", 0, 1000)
    extended_sys_state_hz: float = _f("Hz", "EXTENDED_SYS_STATE", 0, 1000)
    battery_status_hz: float = _f("Hz", "BATTERY_STATUS", 0, 1000)
    timesync_hz: float = _f("Hz", "TIMESYNC (requests from the vehicle)", 0, 1000)
    gps_raw_int_hz: float = _f("Hz", "GPS_RAW_INT (PX4; ArduPilot sends it only when asked)", 0, 1000)
    vfr_hud_hz: float = _f("Hz", "VFR_HUD (PX4; ArduPilot sends it only when asked)", 0, 1000)
    # PX4 only (the onboard profile streams them, as real PX4's onboard mode does; sitl.telemetry.PX4_EXTRA_STREAMS)
    odometry_hz: float = _f("Hz", "ODOMETRY (PX4 only)", 0, 1000, default=0.0, optional=True)
    attitude_target_hz: float = _f("Hz", "ATTITUDE_TARGET (PX4 only here; ArduPilot: on request)", 0, 1000,
                                   default=0.0, optional=True)
    position_target_local_ned_hz: float = _f("Hz", "POSITION_TARGET_LOCAL_NED (PX4 only)", 0, 1000, default=0.0,
                                             optional=True)
    servo_output_raw_hz: float = _f("Hz", "SERVO_OUTPUT_RAW (PX4 only)", 0, 1000, default=0.0, optional=True)
    estimator_status_hz: float = _f("Hz", "ESTIMATOR_STATUS (PX4 only)", 0, 1000, default=0.0, optional=True)
    system_time_hz: float = _f("Hz", "SYSTEM_TIME (PX4 only)", 0, 1000, default=0.0, optional=True)
    mission_current_hz: float = _f("Hz", "MISSION_CURRENT (PX4 only)", 0, 1000, default=0.0, optional=True)
    vibration_hz: float = _f("Hz", "VIBRATION (PX4 only)", 0, 1000, default=0.0, optional=True)


@dataclass(frozen=True)
class StreamsConfig:
    """Link profiles, as PX4 names its MAVLink instance modes."""
    onboard: StreamRatesConfig = _f(None, "rates for offboard-API links (PX4 'onboard' mode, UDP 14540)")
    normal: StreamRatesConfig = _f(None, "rates for ground-station links (PX4 'normal' mode, UDP 14550)")


@dataclass(frozen=True)
class UdpLinkConfig:
    """One UDP MAVLink link; the remote is replaced by the source of valid incoming datagrams, as PX4 does."""
    enabled: bool = _f(None, "serve this link")
    remote_host: str = _f(None, "initial destination host (IPv4)")
    remote_port: int = _f("-", "initial destination UDP port", 1, 65535)
    local_port: int = _f("-", "local UDP port to bind (0 = any free port)", 0, 65535)
    streams: str = _f(None, "telemetry profile of this link", choices=("onboard", "normal"))


@dataclass(frozen=True)
class TcpConfig:
    """Optional TCP server; every accepted connection is a MAVLink link."""
    port: int = _f("-", "TCP port to listen on (0 = no TCP server)", 0, 65535)
    host: str = _f(None, "address to listen on (IPv4)")
    streams: str = _f(None, "telemetry profile of TCP links", choices=("onboard", "normal"))


@dataclass(frozen=True)
class SitlTelemetryConfig:
    """What the simulated vehicle reports beyond params/sensors.yaml."""
    velocity_noise_std_m_s: float = _f("m/s", "white noise on the reported NED velocity (emulated EKF)", 0)
    rangefinder_min_m: float = _f("m", "DISTANCE_SENSOR min_distance", 0)
    rangefinder_max_m: float = _f("m", "DISTANCE_SENSOR max_distance", 0, lo_open=True)
    sensor_timeout_s: float = _f("s", "a sensor with no sample for this long is reported unhealthy", 0, 60,
                                 lo_open=True)
    mag_field_ned_gauss: tuple[float, ...] = _f("gauss", "Earth magnetic field at home, NED", -1, 1, length=3)


@dataclass(frozen=True)
class SitlFaultsConfig:
    """Fault injection (MAVLink link, sensors, motors)."""
    uplink_loss: float = _f("-", "probability that a datagram to the vehicle is lost", 0, 1)
    downlink_loss: float = _f("-", "probability that a datagram from the vehicle is lost", 0, 1)
    latency_s: float = _f("s", "added one-way latency, each direction", 0, 10)
    jitter_s: float = _f("s", "uniform extra latency in [0, jitter_s], each direction", 0, 10)
    blackout_start_s: float = _f("s", "simulation time at which a link blackout starts", 0)
    blackout_duration_s: float = _f("s", "blackout length, both directions (0 = none)", 0)
    sensor_noise_scale: float = _f("-", "factor on every sensor noise standard deviation", 0, 1000)
    sensor_dropout_prob: float = _f("-", "probability that a sensor sample is lost", 0, 1)
    sensor_spike_prob: float = _f("-", "probability that a sensor sample is an outlier", 0, 1)
    sensor_spike_sigma: float = _f("-", "outlier size in multiples of the sensor's noise_std", 0, 1e6)
    motor_thrust_loss: tuple[float, ...] = _f("-", "thrust lost per rotor 1..4 (0 = healthy, 1 = no thrust)", 0, 1,
                                              length=4)


@dataclass(frozen=True)
class SitlConfig:
    """The bundled SITL: emulated autopilot, links, telemetry, battery and faults (params/sitl.yaml)."""
    autopilot: str = _f(None, "autopilot personality", choices=("px4", "ardupilot"))
    system_id: int = _f("-", "MAVLink system id of the vehicle", 1, 255)
    component_id: int = _f("-", "MAVLink component id of the autopilot", 1, 255)
    speed: float = _f("-", "real-time factor of the pacing (0 = as fast as possible)", 0, 10000)
    lockstep: bool = _f(None, "advance one control period per received setpoint (deterministic)")
    home: HomeConfig = _f(None, "home position and initial heading")
    inner_loops: InnerLoopConfig = _f(None, "attitude and rate loops")
    position_loop: PositionLoopConfig = _f(None, "position controller")
    px4: Px4Config = _f(None, "PX4 personality parameters")
    ardupilot: ArduPilotConfig = _f(None, "ArduPilot personality parameters")
    battery: BatteryConfig = _f(None, "battery model")
    telemetry: SitlTelemetryConfig = _f(None, "telemetry models")
    streams: StreamsConfig = _f(None, "per-profile telemetry rates")
    links: dict[str, UdpLinkConfig] = _f(None, "UDP link name -> link")
    tcp: TcpConfig = _f(None, "TCP server")
    faults: SitlFaultsConfig = _f(None, "fault injection")


@dataclass(frozen=True)
class Config:
    """The whole configuration; ``sources`` maps each section to the file it was read from."""
    vehicle: VehicleConfig = _f(None, "vehicle section")
    controller: ControllerConfig = _f(None, "controller section")
    estimator: EstimatorConfig = _f(None, "estimator section")
    sensors: SensorsConfig = _f(None, "sensors section")
    sim: SimConfig = _f(None, "sim section")
    mission: MissionConfig = _f(None, "mission section")
    sitl: SitlConfig = _f(None, "sitl section")
    sources: dict[str, Path] = field(default_factory=dict, metadata={"doc": "section -> source file"})


_SECTION_TYPES = {s: t for s, t in typing.get_type_hints(Config).items() if s in SECTIONS}


# ------------------------------------------------------------------------------------------ YAML reading
class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``1e-5`` as a float and rejects duplicated mapping keys."""


#: the same loader over libyaml's parser when PyYAML has it (about 7x faster on the params files; the
#: resolver and the constructors are the same Python ones). It reads valid files only: on any error the
#: file is parsed again by :class:`_Loader`, whose messages and marks the errors report (:func:`_read_yaml`).
_CLoader = type("_CLoader", (yaml.CSafeLoader,), {}) if getattr(yaml, "__with_libyaml__", False) else None
_LOADERS = (_Loader,) if _CLoader is None else (_Loader, _CLoader)

for _cls in _LOADERS:
    _cls.add_implicit_resolver("tag:yaml.org,2002:float",
                               re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"), list("-+0123456789"))


def _construct_mapping(loader, node: yaml.MappingNode) -> dict:
    """Construct a mapping, raising a marked error on a repeated key (plain PyYAML keeps the last)."""
    loader.flatten_mapping(node)
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        if not isinstance(key, typing.Hashable):
            continue
        if key in seen:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r} (first on line {seen[key]})",
                                                    key_node.start_mark)
        seen[key] = key_node.start_mark.line + 1
    return loader.construct_mapping(node, deep=True)


for _cls in _LOADERS:
    _cls.add_constructor("tag:yaml.org,2002:map", _construct_mapping)


def _read_yaml(path: Path, section: str) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: key '{section}': config file not found "
                          f"(expected a YAML mapping of {section} keys)") from None
    except OSError as exc:
        raise ConfigError(f"{path}: key '{section}': cannot read config file: {exc.strerror}") from None
    if _CLoader is not None:
        try:
            return yaml.load(text, Loader=_CLoader)
        except yaml.YAMLError:
            pass                # reported below, by the pure-Python parser
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f":{mark.line + 1}:{mark.column + 1}" if mark else ""
        line = f" on line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(f"{path}{where}: key '{section}': YAML syntax error{line}: {exc.problem or exc}; "
                          f"expected a valid YAML mapping") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: key '{section}': YAML error: {exc}") from None


# ------------------------------------------------------------------------------------------- validation
def _related(key: str, other: str) -> bool:
    return key == other or any(a.startswith(b + sep) for a, b in ((key, other), (other, key)) for sep in ".[")


class _Ctx:
    """Where each value came from, for error messages."""

    def __init__(self, paths: Mapping[str, Path]):
        self.paths = dict(paths)
        self.overrides: dict[str, str] = {}  # normalised dotted key -> override text

    def source(self, *keys: str) -> str:
        for k in keys:
            for ok, text in reversed(self.overrides.items()):
                if _related(k, ok):
                    return f"command-line override '{text}'"
        section = re.split(r"[.\[]", keys[0])[0]
        return str(self.paths.get(section, "<config>"))

    def fail(self, keys: str | tuple[str, ...], msg: str) -> typing.NoReturn:
        keys = (keys,) if isinstance(keys, str) else keys
        what = f"key '{keys[0]}'" if len(keys) == 1 else "keys " + " and ".join(f"'{k}'" for k in keys)
        raise ConfigError(f"{self.source(*keys)}: {what}: {msg}")


def _got(v: Any) -> str:
    return f"got {v!r} ({type(v).__name__})"


def _range_text(md: Mapping) -> str:
    lo, hi = md.get("min"), md.get("max")
    if lo is not None and hi is not None:
        return f" within {'(' if md['min_open'] else '['}{lo}, {hi}{')' if md['max_open'] else ']'}"
    if lo is not None:
        return f" {'>' if md['min_open'] else '>='} {lo}"
    if hi is not None:
        return f" {'<' if md['max_open'] else '<='} {hi}"
    return ""


def _in_range(x: float, md: Mapping) -> bool:
    lo, hi = md.get("min"), md.get("max")
    return ((lo is None or (x > lo if md["min_open"] else x >= lo))
            and (hi is None or (x < hi if md["max_open"] else x <= hi)))


def _unit(md: Mapping) -> str:
    u = md.get("unit")
    return f" in {u}" if u and u != "-" else ""


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _strip_optional(tp: Any) -> Any:
    if typing.get_origin(tp) in (typing.Union, UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0]
    return tp


def _value(tp: Any, md: Mapping, v: Any, key: str, ctx: _Ctx) -> Any:
    tp = _strip_optional(tp)
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if is_dataclass(tp):
        return _build(tp, v, key, ctx)
    if origin is dict:
        if not isinstance(v, dict) or not v:
            ctx.fail(key, f"expected a non-empty mapping of name -> {args[1].__name__}, {_got(v)}")
        for name in v:
            if not isinstance(name, str):
                ctx.fail(f"{key}.{name}", f"expected a string name, {_got(name)}")
        return {name: _build(args[1], item, f"{key}.{name}", ctx) for name, item in v.items()}
    if origin is tuple and is_dataclass(args[0]):
        if not isinstance(v, (list, tuple)) or not v:
            ctx.fail(key, f"expected a non-empty list of {args[0].__name__} mappings, {_got(v)}")
        return tuple(_build(args[0], item, f"{key}[{i}]", ctx) for i, item in enumerate(v))
    if origin is tuple:
        expected = _describe(tp, md)
        if not isinstance(v, (list, tuple)) or len(v) != md["length"]:
            ctx.fail(key, f"expected {expected}, {_got(v)}")
        for i, x in enumerate(v):
            if not _is_number(x) or not _in_range(x, md):
                ctx.fail(f"{key}[{i}]", f"expected {expected}; element {i} must be a number{_range_text(md)}, "
                                        f"{_got(x)}")
        return tuple(float(x) for x in v)
    ok = {bool: lambda: isinstance(v, bool),
          str: lambda: isinstance(v, str) and (not md.get("choices") or v in md["choices"]),
          int: lambda: isinstance(v, int) and not isinstance(v, bool) and _in_range(v, md),
          float: lambda: _is_number(v) and _in_range(v, md)}.get(tp)
    if ok is not None:
        if not ok():
            ctx.fail(key, f"expected {_describe(tp, md)}, {_got(v)}")
        return float(v) if tp is float else v
    raise TypeError(f"unsupported config field type {tp!r} at {key}")  # programming error


@functools.cache
def _type_hints(cls: type) -> dict:
    """``typing.get_type_hints(cls)`` of a config dataclass, evaluated once (the annotations are strings;
    evaluating them was a third of a load). Read only."""
    return typing.get_type_hints(cls)


def _build(cls: type, raw: Any, key: str, ctx: _Ctx) -> Any:
    flds = {f.name: f for f in fields(cls)}
    hints = _type_hints(cls)
    if not isinstance(raw, dict):
        ctx.fail(key, f"expected a mapping with keys {', '.join(flds)}, {_got(raw)}")
    values: dict[str, Any] = {}
    kind_note = ""
    if "kind" in flds:  # segment-like: the kind selects which keys apply
        if "kind" not in raw:
            ctx.fail(f"{key}.kind", f"missing; expected {_describe(str, flds['kind'].metadata)}")
        kind = values["kind"] = _value(str, flds["kind"].metadata, raw["kind"], f"{key}.kind", ctx)
        flds = {n: f for n, f in flds.items() if not f.metadata.get("kinds") or kind in f.metadata["kinds"]}
        kind_note = f" for a {values['kind']!r} segment"
    for k in raw:
        if k not in flds:
            ctx.fail(f"{key}.{k}", f"unknown key{kind_note}; allowed keys: {', '.join(flds)}")
    for name, f in flds.items():
        if name in values:
            continue
        sub = f"{key}.{name}"
        if name not in raw and f.metadata.get("optional"):
            values[name] = f.default
            continue
        if name not in raw:
            tp = _strip_optional(hints[name])
            exp = f"a mapping with keys {', '.join(g.name for g in fields(tp))}" if is_dataclass(tp) else \
                _describe(tp, f.metadata)
            ctx.fail(sub, f"missing{kind_note}; expected {exp} ({f.metadata.get('doc')})")
        values[name] = _value(hints[name], f.metadata, raw[name], sub, ctx)
    return cls(**values)


def _describe(tp: Any, md: Mapping) -> str:
    if tp is float:
        return f"a number{_unit(md)}{_range_text(md)}"
    if tp is int:
        return f"an integer{_unit(md)}{_range_text(md)}"
    if tp is bool:
        return "true or false"
    if tp is str:
        return f"one of {', '.join(map(repr, md['choices']))}" if md.get("choices") else "a string"
    if typing.get_origin(tp) is tuple and md.get("length"):
        n = md["length"]
        return (f"a list of {n} number{'s' if n != 1 else ''}{_unit(md)}"
                + (f", each{_range_text(md)}" if _range_text(md) else ""))
    return "a list" if typing.get_origin(tp) is tuple else "a mapping"


def _check(cfg: dict[str, Any], ctx: _Ctx) -> None:
    """Cross-field checks, after each section passed its own field checks."""
    sim, sensors, mission = cfg["sim"], cfg["sensors"], cfg["mission"]
    ratio = sim.physics_rate_hz / sim.control_rate_hz
    if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
        ctx.fail(("sim.physics_rate_hz", "sim.control_rate_hz"),
                 f"expected sim.physics_rate_hz to be a whole multiple of sim.control_rate_hz, got "
                 f"{sim.physics_rate_hz:g} Hz / {sim.control_rate_hz:g} Hz = {ratio:.4g}")
    for f in fields(sensors):
        rate = getattr(sensors, f.name).rate_hz
        if rate > sim.physics_rate_hz:
            ctx.fail((f"sensors.{f.name}.rate_hz", "sim.physics_rate_hz"),
                     f"expected sensors.{f.name}.rate_hz <= sim.physics_rate_hz ({sim.physics_rate_hz:g} Hz), "
                     f"got {rate:g} Hz")
    if mission.default not in mission.profiles:
        ctx.fail("mission.default", f"expected the name of a profile, one of "
                                    f"{', '.join(map(repr, mission.profiles))}, {_got(mission.default)}")
    for name, p in mission.profiles.items():
        key = f"mission.profiles.{name}"
        w0, w1 = p.metrics_window_s
        if not w0 < w1 <= p.duration_s:
            ctx.fail(f"{key}.metrics_window_s", f"expected 2 increasing numbers in s within [0, duration_s = "
                                                f"{p.duration_s:g}], got {list(p.metrics_window_s)}")
        prev = 0.0
        for i, seg in enumerate(p.segments):
            if not prev < seg.end_s <= p.duration_s:
                ctx.fail(f"{key}.segments[{i}].end_s",
                         f"expected a number in s within ({prev:g}, {p.duration_s:g}] (strictly after the previous "
                         f"segment's end_s, at most {key}.duration_s), got {seg.end_s:g}")
            prev = seg.end_s
    _check_sitl(cfg["sitl"], sim, ctx)


def _check_sitl(sitl: SitlConfig, sim: SimConfig, ctx: _Ctx) -> None:
    """Cross-field checks of the sitl section: loop rates divide the physics rate, consistent ranges."""
    for key, rate in (("sitl.inner_loops.rate_loop_hz", sitl.inner_loops.rate_loop_hz),
                      ("sitl.inner_loops.attitude_loop_hz", sitl.inner_loops.attitude_loop_hz),
                      ("sitl.position_loop.loop_hz", sitl.position_loop.loop_hz)):
        ratio = sim.physics_rate_hz / rate
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            ctx.fail((key, "sim.physics_rate_hz"),
                     f"expected {key} to divide sim.physics_rate_hz ({sim.physics_rate_hz:g} Hz) a whole number of "
                     f"times, got {rate:g} Hz (ratio {ratio:.4g})")
    bat = sitl.battery
    if not bat.empty_cell_v < bat.full_cell_v:
        ctx.fail(("sitl.battery.empty_cell_v", "sitl.battery.full_cell_v"),
                 f"expected empty_cell_v < full_cell_v, got {bat.empty_cell_v:g} V and {bat.full_cell_v:g} V")
    if not bat.critical_pct <= bat.low_pct:
        ctx.fail(("sitl.battery.critical_pct", "sitl.battery.low_pct"),
                 f"expected critical_pct <= low_pct, got {bat.critical_pct:g} % and {bat.low_pct:g} %")
    tel = sitl.telemetry
    if not tel.rangefinder_min_m < tel.rangefinder_max_m:
        ctx.fail(("sitl.telemetry.rangefinder_min_m", "sitl.telemetry.rangefinder_max_m"),
                 f"expected rangefinder_min_m < rangefinder_max_m, got {tel.rangefinder_min_m:g} m and "
                 f"{tel.rangefinder_max_m:g} m")
    ports: dict[int, str] = {}
    for name, link in sitl.links.items():
        if link.enabled and link.local_port:
            if link.local_port in ports:
                ctx.fail((f"sitl.links.{name}.local_port", f"sitl.links.{ports[link.local_port]}.local_port"),
                         f"expected distinct local UDP ports, got {link.local_port} twice")
            ports[link.local_port] = name


def _parse_key(dotted: str) -> list[str | int]:
    parts: list[str | int] = []
    for part in dotted.strip().split("."):
        m = re.fullmatch(r"([^\[\]]*)((?:\[\d+\])*)", part.strip())
        if not m or (not m.group(1) and not m.group(2)):
            raise ValueError(part)
        if m.group(1):
            parts.append(int(m.group(1)) if m.group(1).isdigit() and parts else m.group(1))
        parts.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return parts


def _apply_override(raw: dict[str, Any], text: str, ctx: _Ctx) -> None:
    src = f"command-line override '{text}'"
    key_text, eq, value_text = str(text).partition("=")
    try:
        parts = _parse_key(key_text) if eq else []
    except ValueError:
        parts = []
    if not parts or not isinstance(parts[0], str):
        raise ConfigError(f"{src}: expected 'section.key=value' with a dotted key, e.g. 'vehicle.mass_kg=1.8'")
    if parts[0] not in SECTIONS:
        raise ConfigError(f"{src}: key '{key_text.strip()}': unknown section {parts[0]!r}; "
                          f"expected one of {', '.join(SECTIONS)}")
    try:
        value = yaml.load(value_text, Loader=_Loader)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{src}: key '{key_text.strip()}': the value is not valid YAML: {exc}") from None
    node: Any = raw
    norm = ""
    for i, part in enumerate(parts):
        norm += f"[{part}]" if isinstance(part, int) and isinstance(node, list) else (f".{part}" if norm else part)
        last = i == len(parts) - 1
        if isinstance(node, list) and isinstance(part, int):
            if part >= len(node):
                raise ConfigError(f"{src}: key '{norm}': index out of range; the list has {len(node)} items")
        elif isinstance(node, dict):
            part = str(part)
            if not last and part not in node:
                node[part] = {}
        else:
            raise ConfigError(f"{src}: key '{norm}': cannot set, its parent is not a mapping or list ({_got(node)})")
        if last:
            node[part] = value
        else:
            node = node[part]
    ctx.overrides.pop(norm, None)
    ctx.overrides[norm] = str(text).strip()


def _validate(raw: dict[str, Any], paths: Mapping[str, Path], overrides: Sequence[str]) -> Config:
    ctx = _Ctx(paths)
    if isinstance(overrides, str):
        overrides = [overrides]
    for text in overrides:
        _apply_override(raw, text, ctx)
    sections = {s: _build(_SECTION_TYPES[s], raw[s], s, ctx) for s in SECTIONS}
    _check(sections, ctx)
    return Config(**sections, sources=dict(paths))


# ------------------------------------------------------------------------------------------- public API
PARAMS_ENV = "FLIGHTCTL_PARAMS"


def bundled_params_dir() -> Path:
    """The default params installed with flightctl: the package data of ``flightctl.params``, found
    through :mod:`importlib.resources` (the repository's ``params/``, which setup.py installs as that
    package; an editable install maps the package to the directory itself).

    Raises :class:`ConfigError` when the package is missing (a broken install) or not a directory on disk
    (a zipped install), saying how to give the params instead."""
    import importlib.resources

    hint = f"give --params DIR or set {PARAMS_ENV}=DIR (a directory holding {', '.join(SECTIONS)} .yaml)"
    try:
        root = importlib.resources.files("flightctl.params")
    except ModuleNotFoundError:
        raise ConfigError(f"the default params (package flightctl.params) are not installed: reinstall flightctl, "
                          f"or {hint}") from None
    if not isinstance(root, Path):
        raise ConfigError(f"the default params are not a directory on disk ({root}): {hint}")
    return root


def default_params_dir() -> Path:
    """The params directory: ``$FLIGHTCTL_PARAMS`` if set; else, when flightctl runs from a source checkout
    without being installed from it (``PYTHONPATH=checkout``), that checkout's ``params/``; else the params
    installed with the package (:func:`bundled_params_dir`)."""
    env = os.environ.get(PARAMS_ENV)
    if env:
        return Path(env)
    tree = Path(__file__).resolve().parent.parent
    if (tree / "pyproject.toml").is_file() and (tree / "params" / "vehicle.yaml").is_file():
        return tree / "params"
    return bundled_params_dir()


def load_config(params_dir: str | Path | None = None, files: Mapping[str, str | Path] | None = None,
                overrides: Sequence[str] = ()) -> Config:
    """Load and validate the six section files of ``params_dir`` (default :func:`default_params_dir`).

    ``files`` replaces single sections' files (``{"vehicle": "/tmp/heavy.yaml"}``); ``overrides`` are
    ``"dotted.key=value"`` strings applied in order, value parsed as YAML and validated like file values.
    Raises :class:`ConfigError` naming the file or override, the dotted key and the expectation.
    """
    base = default_params_dir() if params_dir is None else Path(params_dir)
    paths = {s: base / f"{s}.yaml" for s in SECTIONS}
    for section, path in (files or {}).items():
        if section not in SECTIONS:
            raise ConfigError(f"{path}: key '{section}': unknown config section; expected one of {', '.join(SECTIONS)}")
        paths[section] = Path(path)
    paths = {s: p.expanduser().absolute() for s, p in paths.items()}
    raw = {s: _read_yaml(p, s) for s, p in paths.items()}
    return _validate(raw, paths, overrides)


def with_overrides(cfg: Config, overrides: Sequence[str]) -> Config:
    """Return a new, re-validated :class:`Config` with ``"dotted.key=value"`` overrides applied to ``cfg``."""
    raw = to_dict(cfg)
    return _validate(raw, cfg.sources, overrides)


def parse_file_override(text: str) -> tuple[str, Path]:
    """Parse a CLI section-file override ``"vehicle=path.yaml"`` into ``("vehicle", Path("path.yaml"))``."""
    section, eq, path = str(text).partition("=")
    section, path = section.strip(), path.strip()
    if not eq or not path:
        raise ConfigError(f"command-line file override '{text}': expected 'section=path.yaml', "
                          f"section one of {', '.join(SECTIONS)}")
    if section not in SECTIONS:
        raise ConfigError(f"command-line file override '{text}': key '{section}': unknown section; "
                          f"expected one of {', '.join(SECTIONS)}")
    return section, Path(path)


def to_dict(obj: Any) -> Any:
    """Plain YAML/JSON-able data (dicts, lists, numbers, strings) of a Config or any section dataclass.

    For a :class:`Config` the result is ``{section: mapping}`` (sources excluded; see ``cfg.sources``);
    None-valued segment fields are omitted, so each mapping can be written back and re-loaded.
    """
    if isinstance(obj, Config):
        return {s: to_dict(getattr(obj, s)) for s in SECTIONS}
    if is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in fields(obj) if getattr(obj, f.name) is not None}
    if isinstance(obj, Mapping):
        return {str(k): to_dict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return copy.deepcopy(obj)


def add_params_arguments(parser, example_file: str = "vehicle=heavy.yaml",
                         example_key: str = "controller.axes.roll.k=12") -> None:
    """Add the common ``--params DIR``, ``--params-file SECTION=PATH`` and ``--set KEY=VALUE``
    options to an argparse parser (flightctl's commands and ``python -m sitl`` share them)."""
    g = parser.add_argument_group("parameters")
    g.add_argument("--params", metavar="DIR",
                   help=f"params directory (default: ${PARAMS_ENV} if set, else the params installed with flightctl; "
                        "see 'flightctl params')")
    g.add_argument("--params-file", metavar="SECTION=PATH", action="append", default=[],
                   help=f"replace one params file, e.g. {example_file} (repeatable)")
    g.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                   help=f"override one key, e.g. {example_key} (repeatable)")


@dataclass(frozen=True)
class ParamRow:
    """One leaf of a :class:`Config` with its declared metadata (``flightctl params`` prints these)."""
    key: str            # dotted key, as --set takes it: 'controller.axes.roll.k', 'mission.profiles.paper.segments[0].end_s'
    value: Any          # the effective value (numbers, strings, booleans, tuples)
    unit: str | None    # None for strings and booleans; '-' for dimensionless
    range: str          # 'within [0.05, 100]', '>= 0', "one of 'sign', 'sat'", '' when unconstrained
    doc: str
    source: str         # the file the section was read from


def describe_params(cfg: Config, prefix: str = "") -> list[ParamRow]:
    """Every leaf value of ``cfg`` whose dotted key starts with ``prefix`` (all when empty), in file order,
    with the unit, range and one-line doc that its field declares, and the file its section came from.

    Parameters
    ----------
    cfg : Config
    prefix : str
        A section (``'vehicle'``) or a dotted key or its beginning (``'controller.axes.roll'``).
    """
    rows: list[ParamRow] = []

    def walk(obj: Any, key: str, source: str) -> None:
        hints = _type_hints(type(obj))
        for f in fields(obj):
            v = getattr(obj, f.name)
            if v is None:
                continue
            sub = f"{key}.{f.name}"
            if is_dataclass(v):
                walk(v, sub, source)
            elif isinstance(v, dict):
                for name, item in v.items():
                    walk(item, f"{sub}.{name}", source)
            elif isinstance(v, tuple) and v and is_dataclass(v[0]):
                for i, item in enumerate(v):
                    walk(item, f"{sub}[{i}]", source)
            elif sub.startswith(prefix):
                tp, md = _strip_optional(hints[f.name]), f.metadata
                rng = (f"one of {', '.join(map(repr, md['choices']))}" if md.get("choices")
                       else _range_text(md).strip())
                unit = md.get("unit") if tp not in (str, bool) else None
                rows.append(ParamRow(sub, v, unit, rng, md.get("doc") or "", source))

    for s in SECTIONS:
        walk(getattr(cfg, s), s, str(cfg.sources.get(s, "")))
    return rows
