# Accepted differences: the bundled imitation (python -m sitl --autopilot ardupilot) against real
# ArduCopter SITL. One entry per fact key of tests/conformance/probe.py, sorted by key: the
# imitation's value, the firmware's value, and why the difference is accepted. Remove an entry
# when the imitation is fixed (tests/conformance/test_conformance.py fails on a stale entry).
# See docs/real-drone.md, Conformance.
autopilot_version.capabilities.compass_calibration:
  imitation: false
  firmware: true
  reason: Real ArduCopter has this capability (missions, fence, rally, FTP, terrain, termination, compass calibration,
    global position targets); the imitation does not implement it (docs/sitl.md, differences), so it must not claim
    it.
autopilot_version.capabilities.flight_termination:
  imitation: false
  firmware: true
  reason: Real ArduCopter has this capability (missions, fence, rally, FTP, terrain, termination, compass calibration,
    global position targets); the imitation does not implement it (docs/sitl.md, differences), so it must not claim
    it.
autopilot_version.capabilities.ftp:
  imitation: false
  firmware: true
  reason: Real ArduCopter has this capability (missions, fence, rally, FTP, terrain, termination, compass calibration,
    global position targets); the imitation does not implement it (docs/sitl.md, differences), so it must not claim
    it.
autopilot_version.capabilities.mission_fence:
  imitation: false
  firmware: true
  reason: Real ArduCopter has this capability (missions, fence, rally, FTP, terrain, termination, compass calibration,
    global position targets); the imitation does not implement it (docs/sitl.md, differences), so it must not claim
    it.
autopilot_version.capabilities.mission_float:
  imitation: false
  firmware: true
  reason: Real ArduCopter has this capability (missions, fence, rally, FTP, terrain, termination, compass calibration,
    global position targets); the imitation does not implement it (docs/sitl.md, differences), so it must not claim
    it.
autopilot_version.capabilities.mission_int:
  imitation: false
  firmware: true
  reason: Real ArduCopter has this capability (missions, fence, rally, FTP, terrain, termination, compass calibration,
    global position targets); the imitation does not implement it (docs/sitl.md, differences), so it must not claim
    it.
autopilot_version.capabilities.mission_rally:
  imitation: false
  firmware: true
  reason: Real ArduCopter has this capability (missions, fence, rally, FTP, terrain, termination, compass calibration,
    global position targets); the imitation does not implement it (docs/sitl.md, differences), so it must not claim
    it.
autopilot_version.capabilities.param_encode_c_cast:
  imitation: true
  firmware: false
  reason: The imitation claims PARAM_ENCODE_C_CAST, real ArduCopter 4.7 does not set the bit (it does cast integers
    to float); to match the firmware's capability word.
autopilot_version.capabilities.set_attitude_target:
  imitation: false
  firmware: true
  reason: Real ArduCopter sets SET_ATTITUDE_TARGET; the imitation accepts the message but leaves the bit out. Not
    yet fixed; a client that checks the bit is misled.
autopilot_version.capabilities.set_position_target_global_int:
  imitation: false
  firmware: true
  reason: Real ArduCopter has this capability (missions, fence, rally, FTP, terrain, termination, compass calibration,
    global position targets); the imitation does not implement it (docs/sitl.md, differences), so it must not claim
    it.
autopilot_version.capabilities.terrain:
  imitation: false
  firmware: true
  reason: Real ArduCopter has this capability (missions, fence, rally, FTP, terrain, termination, compass calibration,
    global position targets); the imitation does not implement it (docs/sitl.md, differences), so it must not claim
    it.
autopilot_version.flight_sw_version:
  imitation: 4.5.0 official
  firmware: 4.7.0 dev
  reason: The imitation reports ArduCopter 4.5.0 (the version whose behaviour it first copied); the firmware here
    is a 4.7.0-dev build. To follow the firmware once the imitation matches it.
command.MAV_CMD_REQUEST_MESSAGE.ALTITUDE.ack:
  imitation: ACCEPTED
  firmware: FAILED
  reason: ArduPilot has no ALTITUDE message (REQUEST_MESSAGE FAILED, 'No ap_message for mavlink id (141)'); the
    imitation sends it. flightctl falls back to LOCAL_POSITION_NED; to remove from the imitation's ArduPilot personality.
command.MAV_CMD_REQUEST_MESSAGE.ALTITUDE.answered:
  imitation: true
  firmware: false
  reason: ArduPilot has no ALTITUDE message (REQUEST_MESSAGE FAILED, 'No ap_message for mavlink id (141)'); the
    imitation sends it. flightctl falls back to LOCAL_POSITION_NED; to remove from the imitation's ArduPilot personality.
command.MAV_CMD_REQUEST_MESSAGE.AVAILABLE_MODES.ack:
  imitation: DENIED
  firmware: ACCEPTED
  reason: Real ArduCopter answers this REQUEST_MESSAGE; the imitation denies it (not implemented). No flightctl
    code path asks for it; to add in the imitation.
command.MAV_CMD_REQUEST_MESSAGE.AVAILABLE_MODES.answered:
  imitation: false
  firmware: true
  reason: Real ArduCopter answers this REQUEST_MESSAGE; the imitation denies it (not implemented). No flightctl
    code path asks for it; to add in the imitation.
command.MAV_CMD_REQUEST_MESSAGE.GPS_GLOBAL_ORIGIN.ack:
  imitation: DENIED
  firmware: ACCEPTED
  reason: Real ArduCopter answers this REQUEST_MESSAGE; the imitation denies it (not implemented). No flightctl
    code path asks for it; to add in the imitation.
command.MAV_CMD_REQUEST_MESSAGE.GPS_GLOBAL_ORIGIN.answered:
  imitation: false
  firmware: true
  reason: Real ArduCopter answers this REQUEST_MESSAGE; the imitation denies it (not implemented). No flightctl
    code path asks for it; to add in the imitation.
command.MAV_CMD_REQUEST_MESSAGE.PROTOCOL_VERSION.ack:
  imitation: DENIED
  firmware: FAILED
  reason: Both refuse PROTOCOL_VERSION, with a different result (real FAILED, imitation DENIED). To use FAILED in
    the imitation.
default_stream.ALTITUDE:
  imitation: 0.7-1.5Hz
  firmware: absent
  reason: On serial0 before any request real ArduCopter sends only HEARTBEAT (its SRn_ rates are 0); the imitation
    streams this message unasked. A companion must request every stream it needs; to fix in the imitation's ArduPilot
    default streams.
default_stream.ATTITUDE:
  imitation: 15-25Hz
  firmware: absent
  reason: On serial0 before any request real ArduCopter sends only HEARTBEAT (its SRn_ rates are 0); the imitation
    streams this message unasked. A companion must request every stream it needs; to fix in the imitation's ArduPilot
    default streams.
default_stream.ATTITUDE_QUATERNION:
  imitation: 7-15Hz
  firmware: absent
  reason: On serial0 before any request real ArduCopter sends only HEARTBEAT (its SRn_ rates are 0); the imitation
    streams this message unasked. A companion must request every stream it needs; to fix in the imitation's ArduPilot
    default streams.
default_stream.BATTERY_STATUS:
  imitation: slow
  firmware: absent
  reason: On serial0 before any request real ArduCopter sends only HEARTBEAT (its SRn_ rates are 0); the imitation
    streams this message unasked. A companion must request every stream it needs; to fix in the imitation's ArduPilot
    default streams.
default_stream.DISTANCE_SENSOR:
  imitation: 1.5-3Hz
  firmware: absent
  reason: On serial0 before any request real ArduCopter sends only HEARTBEAT (its SRn_ rates are 0); the imitation
    streams this message unasked. A companion must request every stream it needs; to fix in the imitation's ArduPilot
    default streams.
default_stream.EXTENDED_SYS_STATE:
  imitation: 0.7-1.5Hz
  firmware: absent
  reason: On serial0 before any request real ArduCopter sends only HEARTBEAT (its SRn_ rates are 0); the imitation
    streams this message unasked. A companion must request every stream it needs; to fix in the imitation's ArduPilot
    default streams.
default_stream.GLOBAL_POSITION_INT:
  imitation: 3-7Hz
  firmware: absent
  reason: On serial0 before any request real ArduCopter sends only HEARTBEAT (its SRn_ rates are 0); the imitation
    streams this message unasked. A companion must request every stream it needs; to fix in the imitation's ArduPilot
    default streams.
default_stream.HIGHRES_IMU:
  imitation: 1.5-3Hz
  firmware: absent
  reason: On serial0 before any request real ArduCopter sends only HEARTBEAT (its SRn_ rates are 0); the imitation
    streams this message unasked. A companion must request every stream it needs; to fix in the imitation's ArduPilot
    default streams.
default_stream.HOME_POSITION:
  imitation: slow
  firmware: absent
  reason: On serial0 before any request real ArduCopter sends only HEARTBEAT (its SRn_ rates are 0); the imitation
    streams this message unasked. A companion must request every stream it needs; to fix in the imitation's ArduPilot
    default streams.
default_stream.LOCAL_POSITION_NED:
  imitation: 3-7Hz
  firmware: absent
  reason: On serial0 before any request real ArduCopter sends only HEARTBEAT (its SRn_ rates are 0); the imitation
    streams this message unasked. A companion must request every stream it needs; to fix in the imitation's ArduPilot
    default streams.
default_stream.SCALED_PRESSURE:
  imitation: 0.7-1.5Hz
  firmware: absent
  reason: On serial0 before any request real ArduCopter sends only HEARTBEAT (its SRn_ rates are 0); the imitation
    streams this message unasked. A companion must request every stream it needs; to fix in the imitation's ArduPilot
    default streams.
default_stream.SYS_STATUS:
  imitation: 0.7-1.5Hz
  firmware: absent
  reason: On serial0 before any request real ArduCopter sends only HEARTBEAT (its SRn_ rates are 0); the imitation
    streams this message unasked. A companion must request every stream it needs; to fix in the imitation's ArduPilot
    default streams.
default_stream.TIMESYNC:
  imitation: 0.7-1.5Hz
  firmware: absent
  reason: On serial0 before any request real ArduCopter sends only HEARTBEAT (its SRn_ rates are 0); the imitation
    streams this message unasked. A companion must request every stream it needs; to fix in the imitation's ArduPilot
    default streams.
extended_sys_state.vtol_state:
  imitation: 0
  firmware: 3
  reason: Real ArduCopter reports vtol_state 3 (MC) in EXTENDED_SYS_STATE; the imitation reports 0 (undefined).
    To fix in the imitation.
highres_imu.mag_magnitude:
  imitation: 0.1-2
  firmware: '>10000'
  reason: Real ArduCopter's HIGHRES_IMU magnetometer field reads about 5.8e5 (not gauss, as the message defines);
    the imitation sends gauss (about 0.5). Matters for --estimator raw; to copy in the imitation.
message.SET_MODE.ack:
  imitation: command 11 ACCEPTED
  firmware: none
  reason: Real ArduCopter sends no COMMAND_ACK for the SET_MODE message (its result is discarded); the imitation
    acknowledges it as command 11. A companion must confirm a mode from the heartbeat; to fix in the imitation.
mode.ACRO.disarmed:
  imitation: DENIED
  firmware: ACCEPTED
  reason: Real ArduCopter accepts this mode while disarmed; the imitation denies it (it does not emulate it). A
    companion never asks for it; to accept in the imitation.
mode.ACRO.disarmed.base_mode:
  imitation: absent
  firmware: 81
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.ACRO.disarmed.heartbeat_mode:
  imitation: absent
  firmware: ACRO
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.ACRO.disarmed.system_status:
  imitation: absent
  firmware: STANDBY
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.AUTO.disarmed:
  imitation: DENIED
  firmware: ACCEPTED
  reason: Real ArduCopter accepts this mode while disarmed; the imitation denies it (it does not emulate it). A
    companion never asks for it; to accept in the imitation.
mode.AUTO.disarmed.base_mode:
  imitation: absent
  firmware: 89
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.AUTO.disarmed.heartbeat_mode:
  imitation: absent
  firmware: AUTO
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.AUTO.disarmed.system_status:
  imitation: absent
  firmware: STANDBY
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.BRAKE.disarmed:
  imitation: DENIED
  firmware: ACCEPTED
  reason: Real ArduCopter accepts this mode while disarmed; the imitation denies it (it does not emulate it). A
    companion never asks for it; to accept in the imitation.
mode.BRAKE.disarmed.base_mode:
  imitation: absent
  firmware: 89
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.BRAKE.disarmed.heartbeat_mode:
  imitation: absent
  firmware: BRAKE
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.BRAKE.disarmed.system_status:
  imitation: absent
  firmware: STANDBY
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.CIRCLE.disarmed:
  imitation: DENIED
  firmware: ACCEPTED
  reason: Real ArduCopter accepts this mode while disarmed; the imitation denies it (it does not emulate it). A
    companion never asks for it; to accept in the imitation.
mode.CIRCLE.disarmed.base_mode:
  imitation: absent
  firmware: 89
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.CIRCLE.disarmed.heartbeat_mode:
  imitation: absent
  firmware: CIRCLE
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.CIRCLE.disarmed.system_status:
  imitation: absent
  firmware: STANDBY
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.GUIDED_NOGPS.disarmed.base_mode:
  imitation: 81
  firmware: 89
  reason: 'The GUIDED flag (8) in base_mode differs: real ArduCopter sets it in GUIDED_NOGPS and LAND but not in
    RTL; the imitation the other way round. To fix in the imitation''s mode table.'
mode.LAND.disarmed.base_mode:
  imitation: 81
  firmware: 89
  reason: 'The GUIDED flag (8) in base_mode differs: real ArduCopter sets it in GUIDED_NOGPS and LAND but not in
    RTL; the imitation the other way round. To fix in the imitation''s mode table.'
mode.POSHOLD.disarmed:
  imitation: DENIED
  firmware: ACCEPTED
  reason: Real ArduCopter accepts this mode while disarmed; the imitation denies it (it does not emulate it). A
    companion never asks for it; to accept in the imitation.
mode.POSHOLD.disarmed.base_mode:
  imitation: absent
  firmware: 89
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.POSHOLD.disarmed.heartbeat_mode:
  imitation: absent
  firmware: POSHOLD
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.POSHOLD.disarmed.system_status:
  imitation: absent
  firmware: STANDBY
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.RTL.disarmed.base_mode:
  imitation: 89
  firmware: 81
  reason: 'The GUIDED flag (8) in base_mode differs: real ArduCopter sets it in GUIDED_NOGPS and LAND but not in
    RTL; the imitation the other way round. To fix in the imitation''s mode table.'
mode.SMART_RTL.disarmed:
  imitation: DENIED
  firmware: ACCEPTED
  reason: Real ArduCopter accepts this mode while disarmed; the imitation denies it (it does not emulate it). A
    companion never asks for it; to accept in the imitation.
mode.SMART_RTL.disarmed.base_mode:
  imitation: absent
  firmware: 89
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.SMART_RTL.disarmed.heartbeat_mode:
  imitation: absent
  firmware: SMART_RTL
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
mode.SMART_RTL.disarmed.system_status:
  imitation: absent
  firmware: STANDBY
  reason: Follows from the mode being accepted on real ArduCopter and denied by the imitation (the mode's own entry).
param.ANGLE_MAX.type:
  imitation: INT32
  firmware: INT16
  reason: Real ArduCopter stores this parameter as a narrower integer (INT8/INT16); the imitation says INT32. ArduPilot
    converts PARAM_SET to the parameter's own type, so writes work either way; to fix in the imitation's table.
param.ANGLE_MAX.value:
  imitation: 3500
  firmware: 3000
  reason: Real ArduCopter's default is 3000 cdeg (30 deg); the imitation's is 3500. To align with the firmware.
param.ATC_ANGLE_BOOST.type:
  imitation: INT32
  firmware: INT8
  reason: Real ArduCopter stores this parameter as a narrower integer (INT8/INT16); the imitation says INT32. ArduPilot
    converts PARAM_SET to the parameter's own type, so writes work either way; to fix in the imitation's table.
param.ATC_RATE_P_MAX.value:
  imitation: 220.0
  firmware: 0
  reason: Real ArduCopter's default is 0 (no rate limit); the imitation limits rates to 220/220/200 deg/s. To align
    with the firmware.
param.ATC_RATE_R_MAX.value:
  imitation: 220.0
  firmware: 0
  reason: Real ArduCopter's default is 0 (no rate limit); the imitation limits rates to 220/220/200 deg/s. To align
    with the firmware.
param.ATC_RATE_Y_MAX.value:
  imitation: 200.0
  firmware: 0
  reason: Real ArduCopter's default is 0 (no rate limit); the imitation limits rates to 220/220/200 deg/s. To align
    with the firmware.
param.DISARM_DELAY.type:
  imitation: INT32
  firmware: INT8
  reason: Real ArduCopter stores this parameter as a narrower integer (INT8/INT16); the imitation says INT32. ArduPilot
    converts PARAM_SET to the parameter's own type, so writes work either way; to fix in the imitation's table.
param.LAND_SPEED.type:
  imitation: INT32
  firmware: INT16
  reason: Real ArduCopter stores this parameter as a narrower integer (INT8/INT16); the imitation says INT32. ArduPilot
    converts PARAM_SET to the parameter's own type, so writes work either way; to fix in the imitation's table.
param.MAV_SYSID.type:
  imitation: absent
  firmware: INT16
  reason: The system-id parameter is MAV_SYSID in ArduPilot 4.7 (SYSID_THISMAV before); the imitation has the old
    name. To rename in the imitation (and keep flightctl reading either).
param.MAV_SYSID.value:
  imitation: absent
  firmware: heartbeat's system id
  reason: The system-id parameter is MAV_SYSID in ArduPilot 4.7 (SYSID_THISMAV before); the imitation has the old
    name. To rename in the imitation (and keep flightctl reading either).
param.MOT_HOVER_LEARN.type:
  imitation: absent
  firmware: INT8
  reason: The parameter exists on real ArduCopter (thrust curve, hover learning, spool-up) but not in the imitation,
    whose thrust is linear with no spool-up. To add with the thrust-curve work in the imitation.
param.MOT_HOVER_LEARN.value:
  imitation: absent
  firmware: 2
  reason: The parameter exists on real ArduCopter (thrust curve, hover learning, spool-up) but not in the imitation,
    whose thrust is linear with no spool-up. To add with the thrust-curve work in the imitation.
param.MOT_SPIN_ARM.type:
  imitation: absent
  firmware: REAL32
  reason: The parameter exists on real ArduCopter (thrust curve, hover learning, spool-up) but not in the imitation,
    whose thrust is linear with no spool-up. To add with the thrust-curve work in the imitation.
param.MOT_SPIN_ARM.value:
  imitation: absent
  firmware: 0.1
  reason: The parameter exists on real ArduCopter (thrust curve, hover learning, spool-up) but not in the imitation,
    whose thrust is linear with no spool-up. To add with the thrust-curve work in the imitation.
param.MOT_SPOOL_TIME.type:
  imitation: absent
  firmware: REAL32
  reason: The parameter exists on real ArduCopter (thrust curve, hover learning, spool-up) but not in the imitation,
    whose thrust is linear with no spool-up. To add with the thrust-curve work in the imitation.
param.MOT_SPOOL_TIME.value:
  imitation: absent
  firmware: 0.5
  reason: The parameter exists on real ArduCopter (thrust curve, hover learning, spool-up) but not in the imitation,
    whose thrust is linear with no spool-up. To add with the thrust-curve work in the imitation.
param.MOT_THST_EXPO.type:
  imitation: absent
  firmware: REAL32
  reason: The parameter exists on real ArduCopter (thrust curve, hover learning, spool-up) but not in the imitation,
    whose thrust is linear with no spool-up. To add with the thrust-curve work in the imitation.
param.MOT_THST_EXPO.value:
  imitation: absent
  firmware: 0.65
  reason: The parameter exists on real ArduCopter (thrust curve, hover learning, spool-up) but not in the imitation,
    whose thrust is linear with no spool-up. To add with the thrust-curve work in the imitation.
param.MOT_THST_HOVER.value:
  imitation: 0.5
  firmware: 0.39
  reason: 'Real ArduCopter''s SITL vehicle hovers at 0.39 (and learns it in flight); the imitation''s paper vehicle
    hovers at 0.5. Different vehicles: accepted.'
param.PILOT_TKOFF_ALT.value:
  imitation: 250
  firmware: 0
  reason: Real ArduCopter's default is 0; the imitation's is 250 cm. To align with the firmware.
param.SIM_RATE_TAU.type:
  imitation: REAL32
  firmware: absent
  reason: SIM_RATE_TAU is the imitation's own parameter (its rate-loop time constant); ArduCopter has no such parameter.
    Kept on purpose.
param.SIM_RATE_TAU.value:
  imitation: 0.05
  firmware: absent
  reason: SIM_RATE_TAU is the imitation's own parameter (its rate-loop time constant); ArduCopter has no such parameter.
    Kept on purpose.
param.SYSID_THISMAV.type:
  imitation: INT32
  firmware: absent
  reason: The system-id parameter is MAV_SYSID in ArduPilot 4.7 (SYSID_THISMAV before); the imitation has the old
    name. To rename in the imitation (and keep flightctl reading either).
param.SYSID_THISMAV.value:
  imitation: heartbeat's system id
  firmware: absent
  reason: The system-id parameter is MAV_SYSID in ArduPilot 4.7 (SYSID_THISMAV before); the imitation has the old
    name. To rename in the imitation (and keep flightctl reading either).
param.count:
  imitation: <50
  firmware: 500-5000
  reason: 'Real ArduCopter has about 1350 parameters; the imitation has the few a companion and its tests use. Accepted:
    the imitation does not emulate the full parameter set.'
setpoint.SET_ATTITUDE_TARGET.type_mask_3:
  imitation: accepted
  firmware: ignored
  reason: 'Real ArduCopter drops a SET_ATTITUDE_TARGET that uses some body-rate fields but not all (''body rates
    are ill-defined''): type_mask 3 is ignored. The imitation accepts it. To fix in the imitation.'
stream.ALTITUDE.at_50hz.ack:
  imitation: ACCEPTED
  firmware: DENIED
  reason: 'ArduPilot has no ALTITUDE message: SET_MESSAGE_INTERVAL for it is DENIED and nothing comes; the imitation
    streams it. To remove from the imitation''s ArduPilot personality.'
stream.ALTITUDE.at_50hz.rate:
  imitation: 40-70Hz
  firmware: absent
  reason: 'ArduPilot has no ALTITUDE message: SET_MESSAGE_INTERVAL for it is DENIED and nothing comes; the imitation
    streams it. To remove from the imitation''s ArduPilot personality.'
takeoff.liftoff_after_arm:
  imitation: <1.5s
  firmware: 1.5-8s
  reason: Real ArduCopter holds its motors for 2 s after arming (ARMING_DELAY_SEC) and spools up over MOT_SPOOL_TIME
    before it can climb (lift-off about 4 s after arming here); the imitation lifts off within 0.5 s. To fix in
    the imitation.
