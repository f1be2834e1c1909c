# Accepted differences: the bundled imitation (python -m sitl) against real PX4 SITL (SIH).
# One entry per fact key of tests/conformance/probe.py, sorted by key: the imitation's value, the
# firmware's value, and why the difference is accepted. Remove an entry when the imitation is fixed
# (tests/conformance/test_conformance.py fails on a stale entry). See docs/real-drone.md, Conformance.
arming.in_POSCTL:
  imitation: ACCEPTED
  firmware: TEMPORARILY_REJECTED
  reason: 'Real PX4 refuses to arm in Position mode without RC (COM_RC_IN_MODE 1: ''Resolve system health failures
    first''); the imitation has no RC model and arms. A companion arms in Hold/OFFBOARD, so it is not affected;
    to fix in the imitation (RC-required modes).'
autopilot_version.capabilities.compass_calibration:
  imitation: true
  firmware: false
  reason: The imitation sets bit 1024 (reserved in this pymavlink, COMPASS_CALIBRATION in newer dialects), real
    PX4 does not; no companion reads it. To fix with the capability word.
autopilot_version.capabilities.flight_termination:
  imitation: false
  firmware: true
  reason: Real PX4 has missions, geofence, rally points, MAVLink FTP and flight termination; the imitation implements
    none of them (docs/sitl.md, differences), so it must not claim them.
autopilot_version.capabilities.ftp:
  imitation: false
  firmware: true
  reason: Real PX4 has missions, geofence, rally points, MAVLink FTP and flight termination; the imitation implements
    none of them (docs/sitl.md, differences), so it must not claim them.
autopilot_version.capabilities.mission_fence:
  imitation: false
  firmware: true
  reason: Real PX4 has missions, geofence, rally points, MAVLink FTP and flight termination; the imitation implements
    none of them (docs/sitl.md, differences), so it must not claim them.
autopilot_version.capabilities.mission_float:
  imitation: false
  firmware: true
  reason: Real PX4 has missions, geofence, rally points, MAVLink FTP and flight termination; the imitation implements
    none of them (docs/sitl.md, differences), so it must not claim them.
autopilot_version.capabilities.mission_int:
  imitation: false
  firmware: true
  reason: Real PX4 has missions, geofence, rally points, MAVLink FTP and flight termination; the imitation implements
    none of them (docs/sitl.md, differences), so it must not claim them.
autopilot_version.capabilities.mission_rally:
  imitation: false
  firmware: true
  reason: Real PX4 has missions, geofence, rally points, MAVLink FTP and flight termination; the imitation implements
    none of them (docs/sitl.md, differences), so it must not claim them.
autopilot_version.capabilities.param_encode_bytewise:
  imitation: false
  firmware: true
  reason: Real PX4 sets this bit; the imitation behaves so (bytewise integers, SET_ATTITUDE_TARGET accepted) but
    leaves the bit out of AUTOPILOT_VERSION. Not yet fixed; a client that checks the bit is misled.
autopilot_version.capabilities.reserved3:
  imitation: true
  firmware: false
  reason: The imitation sets bit 1024 (reserved in this pymavlink, COMPASS_CALIBRATION in newer dialects), real
    PX4 does not; no companion reads it. To fix with the capability word.
autopilot_version.capabilities.set_attitude_target:
  imitation: false
  firmware: true
  reason: Real PX4 sets this bit; the imitation behaves so (bytewise integers, SET_ATTITUDE_TARGET accepted) but
    leaves the bit out of AUTOPILOT_VERSION. Not yet fixed; a client that checks the bit is misled.
autopilot_version.flight_sw_version:
  imitation: 1.13.3 official
  firmware: 1.17.0 alpha
  reason: 'The imitation reports PX4 1.13.3 on purpose: it still takes SET_ACTUATOR_CONTROL_TARGET (--output actuator),
    which PX4 1.14 removed; the firmware here is a main build tagged 1.17.0 alpha.'
command.MAV_CMD_REQUEST_MESSAGE.AVAILABLE_MODES.ack:
  imitation: DENIED
  firmware: ACCEPTED
  reason: Real PX4 answers this REQUEST_MESSAGE; the imitation denies it (it does not implement the message). No
    flightctl code path asks for it; to add in the imitation.
command.MAV_CMD_REQUEST_MESSAGE.AVAILABLE_MODES.answered:
  imitation: false
  firmware: true
  reason: Real PX4 answers this REQUEST_MESSAGE; the imitation denies it (it does not implement the message). No
    flightctl code path asks for it; to add in the imitation.
command.MAV_CMD_REQUEST_MESSAGE.GPS_GLOBAL_ORIGIN.ack:
  imitation: DENIED
  firmware: ACCEPTED
  reason: Real PX4 answers this REQUEST_MESSAGE; the imitation denies it (it does not implement the message). No
    flightctl code path asks for it; to add in the imitation.
command.MAV_CMD_REQUEST_MESSAGE.GPS_GLOBAL_ORIGIN.answered:
  imitation: false
  firmware: true
  reason: Real PX4 answers this REQUEST_MESSAGE; the imitation denies it (it does not implement the message). No
    flightctl code path asks for it; to add in the imitation.
command.MAV_CMD_REQUEST_MESSAGE.PROTOCOL_VERSION.ack:
  imitation: DENIED
  firmware: ACCEPTED
  reason: Real PX4 answers this REQUEST_MESSAGE; the imitation denies it (it does not implement the message). No
    flightctl code path asks for it; to add in the imitation.
command_int.MAV_CMD_REQUEST_MESSAGE.frame_GLOBAL.ack:
  imitation: ACCEPTED
  firmware: COMMAND_UNSUPPORTED_MAV_FRAME
  reason: Real PX4 takes COMMAND_INT only in the GLOBAL_INT frame and answers other frames COMMAND_UNSUPPORTED_MAV_FRAME;
    the imitation accepts any frame. flightctl sends COMMAND_LONG, so it is not affected; to fix in the imitation.
default_stream.ATTITUDE_TARGET:
  imitation: absent
  firmware: 7-15Hz
  reason: Real PX4's onboard link streams this message by default; the imitation's onboard profile does not (its
    list is shorter). Extra traffic a companion must tolerate and skip, not read; to add to the imitation's default
    streams.
default_stream.BATTERY_STATUS:
  imitation: 0.7-1.5Hz
  firmware: slow
  reason: 'The default rate differs: real PX4''s onboard link sends BATTERY_STATUS at 0.5 Hz, SCALED_PRESSURE at
    1 Hz and its own TIMESYNC requests at 10 Hz; the imitation uses other rates. To align in the imitation''s onboard
    profile.'
default_stream.CURRENT_MODE:
  imitation: absent
  firmware: slow
  reason: Real PX4's onboard link streams this message by default; the imitation's onboard profile does not (its
    list is shorter). Extra traffic a companion must tolerate and skip, not read; to add to the imitation's default
    streams.
default_stream.ESTIMATOR_STATUS:
  imitation: absent
  firmware: 0.7-1.5Hz
  reason: Real PX4's onboard link streams this message by default; the imitation's onboard profile does not (its
    list is shorter). Extra traffic a companion must tolerate and skip, not read; to add to the imitation's default
    streams.
default_stream.MISSION_CURRENT:
  imitation: absent
  firmware: 0.7-1.5Hz
  reason: Real PX4's onboard link streams this message by default; the imitation's onboard profile does not (its
    list is shorter). Extra traffic a companion must tolerate and skip, not read; to add to the imitation's default
    streams.
default_stream.ODOMETRY:
  imitation: absent
  firmware: 25-40Hz
  reason: Real PX4's onboard link streams this message by default; the imitation's onboard profile does not (its
    list is shorter). Extra traffic a companion must tolerate and skip, not read; to add to the imitation's default
    streams.
default_stream.OPEN_DRONE_ID_LOCATION:
  imitation: absent
  firmware: 0.7-1.5Hz
  reason: Real PX4's onboard link streams this message by default; the imitation's onboard profile does not (its
    list is shorter). Extra traffic a companion must tolerate and skip, not read; to add to the imitation's default
    streams.
default_stream.OPEN_DRONE_ID_SYSTEM:
  imitation: absent
  firmware: 0.7-1.5Hz
  reason: Real PX4's onboard link streams this message by default; the imitation's onboard profile does not (its
    list is shorter). Extra traffic a companion must tolerate and skip, not read; to add to the imitation's default
    streams.
default_stream.PING:
  imitation: absent
  firmware: 0.7-1.5Hz
  reason: Real PX4's onboard link streams this message by default; the imitation's onboard profile does not (its
    list is shorter). Extra traffic a companion must tolerate and skip, not read; to add to the imitation's default
    streams.
default_stream.POSITION_TARGET_LOCAL_NED:
  imitation: absent
  firmware: 7-15Hz
  reason: Real PX4's onboard link streams this message by default; the imitation's onboard profile does not (its
    list is shorter). Extra traffic a companion must tolerate and skip, not read; to add to the imitation's default
    streams.
default_stream.SCALED_PRESSURE:
  imitation: 7-15Hz
  firmware: 0.7-1.5Hz
  reason: 'The default rate differs: real PX4''s onboard link sends BATTERY_STATUS at 0.5 Hz, SCALED_PRESSURE at
    1 Hz and its own TIMESYNC requests at 10 Hz; the imitation uses other rates. To align in the imitation''s onboard
    profile.'
default_stream.SERVO_OUTPUT_RAW:
  imitation: absent
  firmware: 7-15Hz
  reason: Real PX4's onboard link streams this message by default; the imitation's onboard profile does not (its
    list is shorter). Extra traffic a companion must tolerate and skip, not read; to add to the imitation's default
    streams.
default_stream.SYSTEM_TIME:
  imitation: absent
  firmware: 0.7-1.5Hz
  reason: Real PX4's onboard link streams this message by default; the imitation's onboard profile does not (its
    list is shorter). Extra traffic a companion must tolerate and skip, not read; to add to the imitation's default
    streams.
default_stream.TIMESYNC:
  imitation: 0.7-1.5Hz
  firmware: 7-15Hz
  reason: 'The default rate differs: real PX4''s onboard link sends BATTERY_STATUS at 0.5 Hz, SCALED_PRESSURE at
    1 Hz and its own TIMESYNC requests at 10 Hz; the imitation uses other rates. To align in the imitation''s onboard
    profile.'
default_stream.VIBRATION:
  imitation: absent
  firmware: slow
  reason: Real PX4's onboard link streams this message by default; the imitation's onboard profile does not (its
    list is shorter). Extra traffic a companion must tolerate and skip, not read; to add to the imitation's default
    streams.
land.heartbeat_mode_after_disarm:
  imitation: AUTO.LAND
  firmware: AUTO.LOITER
  reason: After the auto-disarm that follows AUTO.LAND, real PX4 goes back to AUTO.LOITER (Hold); the imitation
    stays in AUTO.LAND, which then refuses to arm. To fix in the imitation.
land.on_ground_after_command:
  imitation: 2-4.6s
  firmware: 4.6-13s
  reason: Real PX4's AUTO.LAND from 2.5 m takes 6.5-9 s to ON_GROUND (a slower final descent and a land detector
    that waits); the imitation takes about 4 s. To fix in the imitation's land detector / descent profile.
mode.ACRO.disarmed:
  imitation: DENIED
  firmware: ACCEPTED
  reason: Real PX4 accepts this mode while disarmed; the imitation denies it (it does not emulate manual/acro flight
    or missions). A companion never asks for it; to accept in the imitation.
mode.ACRO.disarmed.base_mode:
  imitation: absent
  firmware: 65
  reason: Follows from the mode being accepted on real PX4 and denied by the imitation (the mode's own entry).
mode.ACRO.disarmed.heartbeat_mode:
  imitation: absent
  firmware: ACRO
  reason: Follows from the mode being accepted on real PX4 and denied by the imitation (the mode's own entry).
mode.ACRO.disarmed.system_status:
  imitation: absent
  firmware: UNINIT
  reason: Follows from the mode being accepted on real PX4 and denied by the imitation (the mode's own entry).
mode.ALTCTL.disarmed.system_status:
  imitation: STANDBY
  firmware: UNINIT
  reason: 'Disarmed in this mode, real PX4 reports system_status UNINIT (its ''not ready to arm'': the mode needs
    RC or a home/mission); the imitation reports STANDBY. To fix in the imitation''s heartbeat.'
mode.AUTO.LAND.disarmed.system_status:
  imitation: STANDBY
  firmware: UNINIT
  reason: 'Disarmed in this mode, real PX4 reports system_status UNINIT (its ''not ready to arm'': the mode needs
    RC or a home/mission); the imitation reports STANDBY. To fix in the imitation''s heartbeat.'
mode.AUTO.MISSION.disarmed:
  imitation: DENIED
  firmware: ACCEPTED
  reason: Real PX4 accepts this mode while disarmed; the imitation denies it (it does not emulate manual/acro flight
    or missions). A companion never asks for it; to accept in the imitation.
mode.AUTO.MISSION.disarmed.base_mode:
  imitation: absent
  firmware: 29
  reason: Follows from the mode being accepted on real PX4 and denied by the imitation (the mode's own entry).
mode.AUTO.MISSION.disarmed.heartbeat_mode:
  imitation: absent
  firmware: AUTO.MISSION
  reason: Follows from the mode being accepted on real PX4 and denied by the imitation (the mode's own entry).
mode.AUTO.MISSION.disarmed.system_status:
  imitation: absent
  firmware: UNINIT
  reason: Follows from the mode being accepted on real PX4 and denied by the imitation (the mode's own entry).
mode.AUTO.RTL.disarmed.system_status:
  imitation: STANDBY
  firmware: UNINIT
  reason: 'Disarmed in this mode, real PX4 reports system_status UNINIT (its ''not ready to arm'': the mode needs
    RC or a home/mission); the imitation reports STANDBY. To fix in the imitation''s heartbeat.'
mode.MANUAL.disarmed:
  imitation: DENIED
  firmware: ACCEPTED
  reason: Real PX4 accepts this mode while disarmed; the imitation denies it (it does not emulate manual/acro flight
    or missions). A companion never asks for it; to accept in the imitation.
mode.MANUAL.disarmed.base_mode:
  imitation: absent
  firmware: 81
  reason: Follows from the mode being accepted on real PX4 and denied by the imitation (the mode's own entry).
mode.MANUAL.disarmed.heartbeat_mode:
  imitation: absent
  firmware: MANUAL
  reason: Follows from the mode being accepted on real PX4 and denied by the imitation (the mode's own entry).
mode.MANUAL.disarmed.system_status:
  imitation: absent
  firmware: UNINIT
  reason: Follows from the mode being accepted on real PX4 and denied by the imitation (the mode's own entry).
mode.OFFBOARD.armed_in_air.base_mode:
  imitation: 157
  firmware: 129
  reason: 'In OFFBOARD with body-rate setpoints real PX4''s base_mode is 129 (armed + custom: no stabilize/guided/auto
    flags); the imitation reports 157. To fix in the imitation''s mode flags.'
mode.OFFBOARD.disarmed:
  imitation: TEMPORARILY_REJECTED
  firmware: ACCEPTED
  reason: Real PX4 accepts OFFBOARD while disarmed with no setpoint, or after a single one (commander's offboard
    check needs only one recent setpoint); the imitation demands more than 1 s of stream. The imitation is stricter,
    which MAVSDK's examples trip on; to fix in the imitation.
mode.OFFBOARD.disarmed.base_mode:
  imitation: absent
  firmware: 1
  reason: Follows from the mode being accepted on real PX4 and denied by the imitation (the mode's own entry).
mode.OFFBOARD.disarmed.heartbeat_mode:
  imitation: absent
  firmware: OFFBOARD
  reason: Follows from the mode being accepted on real PX4 and denied by the imitation (the mode's own entry).
mode.OFFBOARD.disarmed.system_status:
  imitation: absent
  firmware: UNINIT
  reason: Follows from the mode being accepted on real PX4 and denied by the imitation (the mode's own entry).
mode.OFFBOARD.disarmed_one_setpoint:
  imitation: TEMPORARILY_REJECTED
  firmware: ACCEPTED
  reason: Real PX4 accepts OFFBOARD while disarmed with no setpoint, or after a single one (commander's offboard
    check needs only one recent setpoint); the imitation demands more than 1 s of stream. The imitation is stricter,
    which MAVSDK's examples trip on; to fix in the imitation.
mode.POSCTL.disarmed.base_mode:
  imitation: 89
  firmware: 81
  reason: In POSCTL real PX4's base_mode is 81; the imitation adds the GUIDED flag (89). To fix in the imitation's
    mode table.
mode.POSCTL.disarmed.system_status:
  imitation: STANDBY
  firmware: UNINIT
  reason: 'Disarmed in this mode, real PX4 reports system_status UNINIT (its ''not ready to arm'': the mode needs
    RC or a home/mission); the imitation reports STANDBY. To fix in the imitation''s heartbeat.'
mode.STABILIZED.disarmed.system_status:
  imitation: STANDBY
  firmware: UNINIT
  reason: 'Disarmed in this mode, real PX4 reports system_status UNINIT (its ''not ready to arm'': the mode needs
    RC or a home/mission); the imitation reports STANDBY. To fix in the imitation''s heartbeat.'
param.COM_ARM_WO_GPS.type:
  imitation: absent
  firmware: INT32
  reason: The parameter exists on real PX4 but not in the imitation's table; to add with the firmware's default.
param.COM_ARM_WO_GPS.value:
  imitation: absent
  firmware: 1
  reason: The parameter exists on real PX4 but not in the imitation's table; to add with the firmware's default.
param.COM_FAIL_ACT_T.type:
  imitation: absent
  firmware: REAL32
  reason: The parameter exists on real PX4 but not in the imitation's table; to add with the firmware's default.
param.COM_FAIL_ACT_T.value:
  imitation: absent
  firmware: 5
  reason: The parameter exists on real PX4 but not in the imitation's table; to add with the firmware's default.
param.COM_OBL_RC_ACT.value:
  imitation: 4
  firmware: 0
  reason: Real PX4's default is 0 (Position, which without RC falls back to RTL); the imitation defaults to 4 (Land),
    the safer choice the flightctl docs recommend. To set to the firmware's default in the imitation (tests relying
    on Land then set it).
param.COM_RC_IN_MODE.type:
  imitation: absent
  firmware: INT32
  reason: The parameter exists on real PX4 but not in the imitation's table; to add with the firmware's default.
param.COM_RC_IN_MODE.value:
  imitation: absent
  firmware: 1
  reason: The parameter exists on real PX4 but not in the imitation's table; to add with the firmware's default.
param.MC_PITCH_P.value:
  imitation: 6.5
  firmware: 4
  reason: The imitation's default is tuned for the paper's vehicle, not PX4's default airframe value; to align with
    the firmware's default where the imitation's loops allow it.
param.MC_ROLL_P.value:
  imitation: 6.5
  firmware: 4
  reason: The imitation's default is tuned for the paper's vehicle, not PX4's default airframe value; to align with
    the firmware's default where the imitation's loops allow it.
param.MPC_TILTMAX_AIR.value:
  imitation: 35
  firmware: 45
  reason: The imitation's default is tuned for the paper's vehicle, not PX4's default airframe value; to align with
    the firmware's default where the imitation's loops allow it.
param.MPC_XY_VEL_MAX.value:
  imitation: 5
  firmware: 12
  reason: The imitation's default is tuned for the paper's vehicle, not PX4's default airframe value; to align with
    the firmware's default where the imitation's loops allow it.
param.NAV_DLL_ACT.type:
  imitation: absent
  firmware: INT32
  reason: The parameter exists on real PX4 but not in the imitation's table; to add with the firmware's default.
param.NAV_DLL_ACT.value:
  imitation: absent
  firmware: 0
  reason: The parameter exists on real PX4 but not in the imitation's table; to add with the firmware's default.
param.RTL_RETURN_ALT.value:
  imitation: 10
  firmware: 30
  reason: The imitation's default is tuned for the paper's vehicle, not PX4's default airframe value; to align with
    the firmware's default where the imitation's loops allow it.
param.SIM_RATE_TAU.type:
  imitation: REAL32
  firmware: absent
  reason: SIM_RATE_TAU is the imitation's own parameter (its rate-loop time constant); real PX4 has no such parameter.
    Kept on purpose.
param.SIM_RATE_TAU.value:
  imitation: 0.05
  firmware: absent
  reason: SIM_RATE_TAU is the imitation's own parameter (its rate-loop time constant); real PX4 has no such parameter.
    Kept on purpose.
param.SYS_AUTOSTART.type:
  imitation: absent
  firmware: INT32
  reason: The parameter exists on real PX4 but not in the imitation's table; to add with the firmware's default.
param.SYS_AUTOSTART.value:
  imitation: absent
  firmware: 10040
  reason: The parameter exists on real PX4 but not in the imitation's table; to add with the firmware's default.
param.count:
  imitation: <50
  firmware: 500-5000
  reason: 'Real PX4 has about 900 parameters; the imitation has the few a companion and its tests use. Accepted:
    the imitation does not emulate the full parameter set.'
statustext.onboard_link:
  imitation: seen
  firmware: none
  reason: Real PX4 sends STATUSTEXT only to links that sent a GCS heartbeat, so an onboard controller gets none
    (it gets EVENT messages); the imitation sends texts to every link. To fix in the imitation.
stream.ATTITUDE.at_200hz.rate:
  imitation: 160-260Hz
  firmware: 110-160Hz
  reason: Real PX4 accepts a 200 Hz request but delivers about 125 Hz; the imitation delivers 200 Hz. To cap in
    the imitation.
stream.HEARTBEAT.at_2hz.ack:
  imitation: ACCEPTED
  firmware: FAILED
  reason: 'Real PX4 refuses SET_MESSAGE_INTERVAL for HEARTBEAT (FAILED: a fixed-rate stream) and keeps 1 Hz; the
    imitation accepts it. To refuse in the imitation.'
stream.HEARTBEAT.at_2hz.rate:
  imitation: 1.5-3Hz
  firmware: slow
  reason: 'Real PX4 refuses SET_MESSAGE_INTERVAL for HEARTBEAT (FAILED: a fixed-rate stream) and keeps 1 Hz; the
    imitation accepts it. To refuse in the imitation.'
stream.HIGHRES_IMU.at_200hz.rate:
  imitation: 160-260Hz
  firmware: 110-160Hz
  reason: Real PX4 accepts a 200 Hz request but delivers about 125 Hz; the imitation delivers 200 Hz. To cap in
    the imitation.
takeoff.climb_to_2m:
  imitation: <2.3s
  firmware: 2.3-8s
  reason: Real PX4's take-off ramps its climb rate (about 3-5 s from lift-off to 2 m); the imitation climbs at MPC_TKO_SPEED
    at once (about 1.4 s). To fix in the imitation's take-off.
takeoff.liftoff_after_arm:
  imitation: <1.5s
  firmware: 1.5-8s
  reason: Real PX4 leaves the ground 2-5 s after arming (spool-up, then the take-off ramp); the imitation lifts
    off within 0.5 s. To fix in the imitation's arming/take-off.
