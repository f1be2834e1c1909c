"""Telemetry messages of the simulated vehicle, built from its sensor models (never from the truth).

Each encoder takes the :class:`sitl.vehicle.SimVehicle`, the simulation time ``now_us`` and the link's pymavlink
``MAVLink`` object, and returns a message object (``mav.<name>_encode(...)``); :mod:`sitl.endpoint` sends it.
Time fields are simulation time: ``time_boot_ms = t_us // 1000`` and ``time_usec = t_us`` of the sample they
carry. Units and frames are MAVLink's (docs/model.md §10): NED, FRD, SI except where the message says cm, mm,
cdeg, 1e-7 deg, hPa, mV, cA.

Sources: gyro, accelerometer, AHRS attitude, barometer and position come from :class:`sitl.sensors.SensorSuite`
(with its noise and faults); the NED velocity is the truth plus white noise (the emulated EKF); the
magnetometer is the Earth field at home (``telemetry.mag_field_ned_gauss``) rotated into the body by the AHRS
attitude; pressure and temperature follow the ISA from the barometric altitude; the downward rangefinder
reports the barometric height over the flat ground divided by cos(roll) cos(pitch); GPS_RAW_INT is the position
sensor as a receiver (a 3-D fix while it is healthy, the barometric altitude, ground speed and course from the
reported velocity); VFR_HUD has the ground speed (no airspeed sensor), heading, the rotors' thrust over U1_max
as throttle, altitude and climb rate. On the ArduPilot personality with ``sitl.ardupilot.ekf_time_constant_s``
> 0, LOCAL_POSITION_NED, GLOBAL_POSITION_INT and VFR_HUD report the autopilot's fused estimate instead
(:mod:`sitl.estimate`: the sensors' error, low-passed, on the truth), smooth as ArduCopter's EKF output is.
Geodetic positions use a flat Earth about the configured home (WGS84 equatorial radius). The ArduPilot
personality streams only what is asked for (:mod:`sitl.ardupilot_rules`, :mod:`sitl.endpoint`), has no
ALTITUDE (as ArduCopter: ``MISSING_MSG_IDS`` there), adds ATTITUDE_TARGET and GPS_GLOBAL_ORIGIN, and scales
HIGHRES_IMU's magnetometer as ArduPilot does. The PX4 personality adds the extra streams of PX4's onboard mode
(:data:`PX4_EXTRA_STREAMS`).
"""

from __future__ import annotations

import math

from flightctl.frames import euler_to_quaternion, rotation_body_to_ned
from sitl import ardupilot_rules as apr
from sitl import px4_rules

__all__ = ["STREAMS", "STREAM_IDS", "MSG_AUTOPILOT_VERSION", "MSG_HOME_POSITION", "MSG_GPS_RAW_INT", "MSG_VFR_HUD",
           "EARTH_RADIUS_M",
           "ned_to_geodetic", "isa_pressure_pa", "isa_temperature_c", "encode_stream", "encode_autopilot_version",
           "LinkView", "ARDUPILOT_EXTRA_STREAMS", "PX4_EXTRA_STREAMS"]

EARTH_RADIUS_M = 6378137.0

#: (stream-rate field of StreamRatesConfig, MAVLink message id, name), in emission order.
STREAMS: tuple[tuple[str, int, str], ...] = (
    ("heartbeat_hz", 0, "HEARTBEAT"),
    ("sys_status_hz", 1, "SYS_STATUS"),
    ("highres_imu_hz", 105, "HIGHRES_IMU"),
    ("attitude_hz", 30, "ATTITUDE"),
    ("attitude_quaternion_hz", 31, "ATTITUDE_QUATERNION"),
    ("local_position_ned_hz", 32, "LOCAL_POSITION_NED"),
    ("global_position_int_hz", 33, "GLOBAL_POSITION_INT"),
    ("altitude_hz", 141, "ALTITUDE"),
    ("distance_sensor_hz", 132, "DISTANCE_SENSOR"),
    ("scaled_pressure_hz", 29, "SCALED_PRESSURE"),
    ("home_position_hz", 242, "HOME_POSITION"),
    ("extended_sys_state_hz", 245, "EXTENDED_SYS_STATE"),
    ("battery_status_hz", 147, "BATTERY_STATUS"),
    ("timesync_hz", 111, "TIMESYNC"),
    ("gps_raw_int_hz", 24, "GPS_RAW_INT"),
    ("vfr_hud_hz", 74, "VFR_HUD"),
)
STREAM_IDS = tuple(s[1] for s in STREAMS)
MSG_AUTOPILOT_VERSION = 148
MSG_HOME_POSITION = 242
MSG_GPS_RAW_INT, MSG_VFR_HUD = 24, 74

# MAV_SYS_STATUS_SENSOR bits
_GYRO, _ACCEL, _MAG, _ABS_PRESSURE, _GPS, _LASER = 1, 2, 4, 8, 32, 256
_CONTROL = 1024 | 2048 | 4096 | 8192 | 16384 | 32768  # rate, attitude, yaw, z, xy control, motor outputs
_AHRS, _BATTERY, _PREARM, _GEOFENCE = 0x200000, 0x2000000, 0x10000000, 0x100000
_PRESENT = _GYRO | _ACCEL | _MAG | _ABS_PRESSURE | _GPS | _LASER | _CONTROL | _AHRS | _BATTERY | _PREARM


class LinkView:
    """Per-link memory the encoders need: which samples HIGHRES_IMU already reported, link quality.

    Attributes
    ----------
    imu_sent_t_us : list of 4 int
        Sample times of accelerometer, gyro, AHRS (magnetometer) and barometer last sent [us].
    drop_rate_cpct : int
        Dropped / received frames on this link [c%] (SYS_STATUS.drop_rate_comm).
    errors_comm : int
        Dropped frames on this link (SYS_STATUS.errors_comm).
    """

    __slots__ = ("imu_sent_t_us", "drop_rate_cpct", "errors_comm")

    def __init__(self) -> None:
        self.imu_sent_t_us = [-1, -1, -1, -1]
        self.drop_rate_cpct = 0
        self.errors_comm = 0


def _u16(v: float) -> int:
    return 0 if v != v else min(max(int(v), 0), 65535)


def _i16(v: float) -> int:
    return 0 if v != v else min(max(int(round(v)), -32768), 32767)


def _i32(v: float) -> int:
    return 0 if v != v else min(max(int(round(v)), -2147483648), 2147483647)


def _u32(v: float) -> int:
    return 0 if v != v else min(max(int(v), 0), 4294967295)


def ned_to_geodetic(home, north_m: float, east_m: float, up_m: float) -> tuple:
    """Flat-Earth geodetic position of a local NED point.

    Parameters
    ----------
    home : HomeConfig
        ``lat_deg``, ``lon_deg``, ``alt_amsl_m`` of the local origin.
    north_m, east_m : float
        Local position, NED [m].
    up_m : float
        Height above the origin [m] (= -d).

    Returns
    -------
    tuple
        (latitude [deg], longitude [deg], altitude AMSL [m]).
    """
    lat = home.lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = home.lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))))
    return lat, lon, home.alt_amsl_m + up_m


def isa_pressure_pa(alt_amsl_m: float) -> float:
    """ISA static pressure at an altitude AMSL [Pa] (troposphere)."""
    return 101325.0 * max(1.0 - 2.25577e-5 * alt_amsl_m, 1e-6) ** 5.25588


def isa_temperature_c(alt_amsl_m: float) -> float:
    """ISA temperature at an altitude AMSL [degC] (troposphere)."""
    return 15.0 - 0.0065 * alt_amsl_m


def _heartbeat(vehicle, now_us: int, mav, link: LinkView):
    ap = vehicle.autopilot
    px4 = vehicle.personality.value == "px4"
    base = 1 | ap.mode.base_flags | (128 if ap.armed else 0)
    return mav.heartbeat_encode(2, 12 if px4 else 3, base, ap.mode.custom_mode, ap.system_status, 3)


def _sys_status(vehicle, now_us: int, mav, link: LinkView):
    h = vehicle.sensed.healthy
    ap = vehicle.autopilot
    bat = vehicle.battery
    health = _CONTROL | _GEOFENCE  # no fence: reported healthy (not present), so GCSs see no breach
    if h["gyro"]:
        health |= _GYRO
    if h["accelerometer"]:
        health |= _ACCEL
    if h["attitude"]:
        health |= _MAG | _AHRS
    if h["barometer"]:
        health |= _ABS_PRESSURE | _LASER
    if h["position"]:
        health |= _GPS
    if bat.charge_state < 3:
        health |= _BATTERY
    if ap.armed or not ap.prearm_failure():
        health |= _PREARM
    return mav.sys_status_encode(_PRESENT, _PRESENT, health, 0, _u16(bat.voltage_v * 1000.0),
                                 _i16(bat.current_a * 100.0), max(0, min(100, int(bat.remaining_pct))),
                                 _u16(link.drop_rate_cpct), _u16(link.errors_comm), 0, 0, 0, 0)


def _highres_imu(vehicle, now_us: int, mav, link: LinkView):
    s = vehicle.sensed
    sent = link.imu_sent_t_us
    updated = 0
    if s.accel_t_us != sent[0]:
        updated |= 0x7
    if s.gyro_t_us != sent[1]:
        updated |= 0x38
    if s.att_t_us != sent[2]:
        updated |= 0x1C0
    if s.baro_t_us != sent[3]:
        updated |= 0x1A00  # abs pressure, pressure alt, temperature
    link.imu_sent_t_us = [s.accel_t_us, s.gyro_t_us, s.att_t_us, s.baro_t_us]
    r = rotation_body_to_ned(*s.euler_rad)
    bn, be, bd = vehicle.sitl.telemetry.mag_field_ned_gauss
    mag = (r[0][0] * bn + r[1][0] * be + r[2][0] * bd, r[0][1] * bn + r[1][1] * be + r[2][1] * bd,
           r[0][2] * bn + r[1][2] * be + r[2][2] * bd)
    if vehicle.personality.value != "px4":  # ArduPilot's scale (sitl.ardupilot_rules)
        k = apr.HIGHRES_IMU_MAG_PER_GAUSS
        mag = (mag[0] * k, mag[1] * k, mag[2] * k)
    alt = vehicle.sitl.home.alt_amsl_m + s.baro_alt_m
    t = max(s.accel_t_us, s.gyro_t_us, 0)
    a, g = s.accel_m_s2, s.gyro_rad_s
    return mav.highres_imu_encode(t, a[0], a[1], a[2], g[0], g[1], g[2], mag[0], mag[1], mag[2],
                                  isa_pressure_pa(alt) / 100.0, 0.0, alt, isa_temperature_c(alt), updated, 0)


def _attitude(vehicle, now_us: int, mav, link: LinkView):
    s = vehicle.sensed
    e, g = s.euler_rad, s.gyro_rad_s
    return mav.attitude_encode(_u32(max(s.att_t_us, 0) // 1000), e[0], e[1], e[2], g[0], g[1], g[2])


def _attitude_quaternion(vehicle, now_us: int, mav, link: LinkView):
    s = vehicle.sensed
    q = euler_to_quaternion(*s.euler_rad)
    g = s.gyro_rad_s
    return mav.attitude_quaternion_encode(_u32(max(s.att_t_us, 0) // 1000), q[0], q[1], q[2], q[3], g[0], g[1], g[2],
                                          [0.0, 0.0, 0.0, 0.0])


def _local_position_ned(vehicle, now_us: int, mav, link: LinkView):
    s = vehicle.sensed
    (n, e), h, v = s.reported_position()
    t = max(s.pos_t_us, s.baro_t_us, 0)
    return mav.local_position_ned_encode(_u32(t // 1000), n, e, -h, v[0], v[1], v[2])


def _global_position_int(vehicle, now_us: int, mav, link: LinkView):
    s = vehicle.sensed
    home_d = vehicle.autopilot.home_ned_m[2]
    (n, e), h, v = s.reported_position()
    lat, lon, alt = ned_to_geodetic(vehicle.sitl.home, n, e, h)
    yaw = s.euler_rad[2]
    hdg = int(round(math.degrees(yaw) * 100.0)) % 36000 if math.isfinite(yaw) else 65535
    t = max(s.pos_t_us, s.baro_t_us, 0)
    return mav.global_position_int_encode(_u32(t // 1000), _i32(lat * 1e7), _i32(lon * 1e7), _i32(alt * 1000.0),
                                          _i32((h + home_d) * 1000.0), _i16(v[0] * 100.0),
                                          _i16(v[1] * 100.0), _i16(v[2] * 100.0), hdg)


def _altitude(vehicle, now_us: int, mav, link: LinkView):
    s = vehicle.sensed
    h = s.baro_alt_m
    amsl = vehicle.sitl.home.alt_amsl_m + h
    rel = h + vehicle.autopilot.home_ned_m[2]
    return mav.altitude_encode(max(s.baro_t_us, 0), amsl, amsl, h, rel, h, h)


def _distance_sensor(vehicle, now_us: int, mav, link: LinkView):
    s = vehicle.sensed
    tel = vehicle.sitl.telemetry
    c = math.cos(s.euler_rad[0]) * math.cos(s.euler_rad[1])
    rng = s.baro_alt_m / c if c > 0.1 else tel.rangefinder_max_m
    valid = tel.rangefinder_min_m <= rng <= tel.rangefinder_max_m
    rng = min(max(rng, tel.rangefinder_min_m), tel.rangefinder_max_m)
    return mav.distance_sensor_encode(_u32(max(s.baro_t_us, 0) // 1000), _u16(tel.rangefinder_min_m * 100.0),
                                      _u16(tel.rangefinder_max_m * 100.0), _u16(rng * 100.0), 0, 0, 25, 255,
                                      0.0, 0.0, [0.0, 0.0, 0.0, 0.0], 100 if valid else 1)


def _scaled_pressure(vehicle, now_us: int, mav, link: LinkView):
    s = vehicle.sensed
    alt = vehicle.sitl.home.alt_amsl_m + s.baro_alt_m
    return mav.scaled_pressure_encode(_u32(max(s.baro_t_us, 0) // 1000), isa_pressure_pa(alt) / 100.0, 0.0,
                                      _i16(isa_temperature_c(alt) * 100.0), 0)


def _home_position(vehicle, now_us: int, mav, link: LinkView):
    hn, he, hd = vehicle.autopilot.home_ned_m
    lat, lon, alt = ned_to_geodetic(vehicle.sitl.home, hn, he, -hd)
    return mav.home_position_encode(_i32(lat * 1e7), _i32(lon * 1e7), _i32(alt * 1000.0), hn, he, hd,
                                    [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, now_us)


def _extended_sys_state(vehicle, now_us: int, mav, link: LinkView):
    vtol = 0 if vehicle.personality.value == "px4" else apr.VTOL_STATE_MC
    return mav.extended_sys_state_encode(vtol, int(vehicle.autopilot.landed_state))


def _attitude_target(vehicle, now_us: int, mav, link: LinkView):
    # ArduPilot: the attitude controller's target (the companion's attitude, or the target its body rates
    # are integrated into), the target body rates and the throttle
    ap = vehicle.autopilot
    q = ap.attitude_setpoint
    w = ap.target_rates_rad_s
    return mav.attitude_target_encode(_u32(now_us // 1000), 0, list(q), w[0], w[1], w[2], ap.thrust_setpoint)


def _gps_global_origin(vehicle, now_us: int, mav, link: LinkView):
    h = vehicle.sitl.home
    return mav.gps_global_origin_encode(_i32(h.lat_deg * 1e7), _i32(h.lon_deg * 1e7), _i32(h.alt_amsl_m * 1000.0),
                                        now_us)


def _battery_status(vehicle, now_us: int, mav, link: LinkView):
    bat = vehicle.battery
    cells = bat.cfg.cells
    cell_mv = _u16(bat.voltage_v / cells * 1000.0)
    volts = [cell_mv if i < min(cells, 10) else 65535 for i in range(10)]
    return mav.battery_status_encode(0, 1, 3, 32767, volts, _i16(bat.current_a * 100.0), _i32(bat.consumed_mah),
                                     _i32(bat.energy_j / 100.0), max(0, min(100, int(bat.remaining_pct))),
                                     _i32(bat.time_remaining_s), bat.charge_state, [0, 0, 0, 0], 0, 0)


def _ground_track(vel_ned_m_s) -> tuple:
    """(ground speed [m/s], course over ground [cdeg, 0..35999; 65535 when standing still])."""
    vn, ve = vel_ned_m_s[0], vel_ned_m_s[1]
    gs = math.hypot(vn, ve)
    if not math.isfinite(gs):
        return 0.0, 65535
    cog = int(round(math.degrees(math.atan2(ve, vn)) * 100.0)) % 36000 if gs > 0.1 else 65535
    return gs, cog


def _gps_raw_int(vehicle, now_us: int, mav, link: LinkView):
    # The position sensor stands in for the GNSS receiver: a 3-D fix while it is healthy (none otherwise),
    # its noise as the horizontal accuracy, the barometer's as the vertical; 10 satellites.
    s = vehicle.sensed
    sens = vehicle.cfg.sensors
    ok = s.healthy["position"] and s.pos_t_us >= 0
    lat, lon, alt = ned_to_geodetic(vehicle.sitl.home, s.north_m, s.east_m, s.baro_alt_m)
    gs, cog = _ground_track(s.vel_ned_m_s)
    h_acc_m = max(sens.position.noise_std, 0.01)
    v_acc_m = max(sens.barometer.noise_std, 0.01)
    vel_acc_m_s = max(vehicle.sitl.telemetry.velocity_noise_std_m_s, 0.01)
    return mav.gps_raw_int_encode(max(s.pos_t_us, 0), 3 if ok else 1, _i32(lat * 1e7) if ok else 0,
                                  _i32(lon * 1e7) if ok else 0, _i32(alt * 1000.0) if ok else 0,
                                  _u16(h_acc_m * 100.0), _u16(v_acc_m * 100.0), _u16(gs * 100.0) if ok else 0,
                                  cog if ok else 65535, 10 if ok else 0, _i32(alt * 1000.0) if ok else 0,
                                  _u32(h_acc_m * 1000.0), _u32(v_acc_m * 1000.0), _u32(vel_acc_m_s * 1000.0), 0, 0)


def _vfr_hud(vehicle, now_us: int, mav, link: LinkView):
    # No airspeed sensor: the ground speed stands in (a multicopter autopilot without one reports its estimate,
    # which with no wind estimate is the ground speed). Throttle: the rotors' total thrust over U1_max [%].
    s = vehicle.sensed
    _, h, vel = s.reported_position()          # (the autopilot's estimate, like its position messages)
    gs, _ = _ground_track(vel)
    yaw = s.euler_rad[2]
    hdg = int(round(math.degrees(yaw))) % 360 if math.isfinite(yaw) else 0
    v = vehicle.cfg.vehicle
    thrust_n = v.thrust_coeff_n_s2_per_rad2 * sum(w * w for w in vehicle.rotor_rad_s)
    throttle = max(0, min(100, int(round(100.0 * thrust_n / v.u1_max_n)))) if v.u1_max_n > 0 else 0
    alt = vehicle.sitl.home.alt_amsl_m + h
    climb = -vel[2]
    return mav.vfr_hud_encode(gs, gs, hdg, throttle, alt, climb if math.isfinite(climb) else 0.0)


def _timesync(vehicle, now_us: int, mav, link: LinkView):
    return mav.timesync_encode(0, now_us * 1000)


_NAN21 = [math.nan] + [0.0] * 20
#: MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_FRD, MAV_ESTIMATOR_TYPE_AUTOPILOT
_FRAME_LOCAL_NED, _FRAME_BODY_FRD, _ESTIMATOR_AUTOPILOT = 1, 12, 8
#: ESTIMATOR_STATUS flags of a healthy estimate: attitude, horizontal and vertical velocity, relative and absolute
#: horizontal position, absolute vertical position, constant position mode off, predicted position good
_ESTIMATOR_OK = 1 | 2 | 4 | 8 | 16 | 32 | 256 | 512


def _odometry(vehicle, now_us: int, mav, link: LinkView):
    # PX4: the estimate in the local NED frame, its velocity in the body (FRD) frame
    s = vehicle.sensed
    (n, e), h, v = s.reported_position()
    r = rotation_body_to_ned(*s.euler_rad)
    v_body = tuple(r[0][i] * v[0] + r[1][i] * v[1] + r[2][i] * v[2] for i in range(3))
    q = euler_to_quaternion(*s.euler_rad)
    g = s.gyro_rad_s
    t = max(s.pos_t_us, s.baro_t_us, s.att_t_us, 0)
    return mav.odometry_encode(t, _FRAME_LOCAL_NED, _FRAME_BODY_FRD, n, e, -h, list(q), *v_body, g[0], g[1], g[2],
                               _NAN21, _NAN21, 0, _ESTIMATOR_AUTOPILOT, 100)


def _position_target_local_ned(vehicle, now_us: int, mav, link: LinkView):
    # PX4's trajectory setpoint: in offboard attitude or rate control there is none (every field ignored, NaN)
    nan = math.nan
    return mav.position_target_local_ned_encode(_u32(now_us // 1000), _FRAME_LOCAL_NED, 0xFFF, nan, nan, nan, nan, nan,
                                                nan, nan, nan, nan, nan, nan)


def _servo_output_raw(vehicle, now_us: int, mav, link: LinkView):
    # the four motors as PWM: 1000 us at rest (disarmed), 1000-2000 us over the rotors' speed range
    w_max = vehicle.cfg.vehicle.max_speed_rad_s
    armed = vehicle.autopilot.armed
    pwm = [int(round(1000 + 1000 * min(1.0, max(0.0, w / w_max)))) if armed and w_max > 0 else 1000
           for w in vehicle.rotor_rad_s]
    return mav.servo_output_raw_encode(_u32(now_us), 0, *pwm, 0, 0, 0, 0)


def _estimator_status(vehicle, now_us: int, mav, link: LinkView):
    return mav.estimator_status_encode(now_us, _ESTIMATOR_OK, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _system_time(vehicle, now_us: int, mav, link: LinkView):
    # no wall clock in a simulation that must be reproducible: unix time unknown (0), as PX4 without a GPS time
    return mav.system_time_encode(0, _u32(now_us // 1000))


def _mission_current(vehicle, now_us: int, mav, link: LinkView):
    return mav.mission_current_encode(0, 0, 1, 0)       # no mission (MISSION_STATE_NO_MISSION)


def _vibration(vehicle, now_us: int, mav, link: LinkView):
    return mav.vibration_encode(now_us, 0.0, 0.0, 0.0, 0, 0, 0)


_ENCODERS = {0: _heartbeat, 1: _sys_status, 105: _highres_imu, 30: _attitude, 31: _attitude_quaternion,
             32: _local_position_ned, 33: _global_position_int, 141: _altitude, 132: _distance_sensor,
             29: _scaled_pressure, 242: _home_position, 245: _extended_sys_state, 147: _battery_status,
             111: _timesync, 24: _gps_raw_int, 74: _vfr_hud, 83: _attitude_target, 49: _gps_global_origin,
             331: _odometry, 85: _position_target_local_ned, 36: _servo_output_raw, 230: _estimator_status,
             2: _system_time, 42: _mission_current, 241: _vibration}
#: ArduPilot only: (message id, name) streamed in addition to :data:`STREAMS` (never by default)
ARDUPILOT_EXTRA_STREAMS: tuple[tuple[int, str], ...] = ((83, "ATTITUDE_TARGET"), (49, "GPS_GLOBAL_ORIGIN"))
#: PX4 only: (stream-rate field, message id, name) streamed in addition to :data:`STREAMS`, by default on the
#: onboard profile, as real PX4's onboard mode does (the extra traffic a companion must skip)
PX4_EXTRA_STREAMS: tuple[tuple[str, int, str], ...] = (
    ("odometry_hz", 331, "ODOMETRY"), ("attitude_target_hz", 83, "ATTITUDE_TARGET"),
    ("position_target_local_ned_hz", 85, "POSITION_TARGET_LOCAL_NED"), ("servo_output_raw_hz", 36, "SERVO_OUTPUT_RAW"),
    ("estimator_status_hz", 230, "ESTIMATOR_STATUS"), ("system_time_hz", 2, "SYSTEM_TIME"),
    ("mission_current_hz", 42, "MISSION_CURRENT"), ("vibration_hz", 241, "VIBRATION"),
)


def encode_stream(msg_id: int, vehicle, now_us: int, mav, link: LinkView):
    """Encode one streamed message from the vehicle's sensor models.

    Parameters
    ----------
    msg_id : int
        MAVLink message id, one of :data:`STREAM_IDS`.
    vehicle : SimVehicle (sitl.vehicle)
        Its ``sensed`` samples, autopilot, battery and config are read.
    now_us : int
        Simulation time [us] (TIMESYNC, HOME_POSITION time fields).
    mav : pymavlink MAVLink
        The link's encoder (``mav.<name>_encode``).
    link : LinkView
        Per-link state (HIGHRES_IMU ``fields_updated``, link quality).

    Returns
    -------
    MAVLink_message

    Raises
    ------
    KeyError
        For a message id that is not streamed.
    """
    return _ENCODERS[msg_id](vehicle, now_us, mav, link)


def encode_autopilot_version(vehicle, mav):
    """AUTOPILOT_VERSION: capabilities and version of the personality (PX4 v1.13.3 / ArduCopter 4.7.0 dev)."""
    px4 = vehicle.personality.value == "px4"
    if px4:
        caps = px4_rules.CAPABILITIES
        version = (1 << 24) | (13 << 16) | (3 << 8) | 255
    else:  # ArduCopter 4.7.0-dev's (sitl.ardupilot_rules)
        caps = apr.CAPABILITIES
        version = apr.FLIGHT_SW_VERSION
    custom = list(b"sitlpy\0\0")
    uid = 0x5349544C00000000 | vehicle.sitl.system_id
    return mav.autopilot_version_encode(caps, version, 0, 0, 0, custom, [0] * 8, [0] * 8, 0, 0, uid, [0] * 18)
