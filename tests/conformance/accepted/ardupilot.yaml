# Accepted differences: the bundled imitation (python -m sitl --autopilot ardupilot) against real
# ArduCopter SITL. One entry per fact key of tests/conformance/probe.py, sorted by key: the
# imitation's value, the firmware's value, and why the difference is accepted. Remove an entry
# when the imitation is fixed (tests/conformance/test_conformance.py fails on a stale entry).
# See docs/real-drone.md, Conformance.
autopilot_version.capabilities.ftp:
  imitation: false
  firmware: true
  reason: Real ArduCopter offers MAVLink FTP (ground stations fetch parameters with it); the imitation does not
    implement FTP, so it must not claim it (clients fall back to PARAM_REQUEST_LIST).
command.MAV_CMD_REQUEST_MESSAGE.ALTITUDE.ack:
  imitation: ACCEPTED
  firmware: FAILED
  reason: 'ArduPilot has no ALTITUDE message (REQUEST_MESSAGE and SET_MESSAGE_INTERVAL refused, ''No ap_message
    for mavlink id (141)''); the imitation still sends it on purpose for now: without it the companion''s default-vehicle
    flights on the imitation took their altitude from LOCAL_POSITION_NED and tilted 29-47 deg. The companion already
    falls back on real ArduCopter; to remove once the default vehicle flies without it.'
command.MAV_CMD_REQUEST_MESSAGE.ALTITUDE.answered:
  imitation: true
  firmware: false
  reason: 'ArduPilot has no ALTITUDE message (REQUEST_MESSAGE and SET_MESSAGE_INTERVAL refused, ''No ap_message
    for mavlink id (141)''); the imitation still sends it on purpose for now: without it the companion''s default-vehicle
    flights on the imitation took their altitude from LOCAL_POSITION_NED and tilted 29-47 deg. The companion already
    falls back on real ArduCopter; to remove once the default vehicle flies without it.'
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
command.MAV_CMD_REQUEST_MESSAGE.PROTOCOL_VERSION.ack:
  imitation: DENIED
  firmware: FAILED
  reason: Both refuse PROTOCOL_VERSION, with a different result (real FAILED, imitation DENIED). To use FAILED in
    the imitation.
default_stream.GPS_GLOBAL_ORIGIN:
  imitation: slow
  firmware: absent
  reason: The imitation sends this 0.2 Hz message within the probe's first 5.5 s on a fresh link; the real ArduCopter
    sent none in that window (its 0.2 Hz messages on serial0 start later or not at all before a request). A companion
    requests what it needs; to align in the imitation's ArduPilot default streams.
default_stream.HOME_POSITION:
  imitation: slow
  firmware: absent
  reason: On serial0 before any request real ArduCopter sends only HEARTBEAT (its SRn_ rates are 0); the imitation
    streams this message unasked. A companion must request every stream it needs; to fix in the imitation's ArduPilot
    default streams.
default_stream.SYS_STATUS:
  imitation: slow
  firmware: absent
  reason: The imitation sends this 0.2 Hz message within the probe's first 5.5 s on a fresh link; the real ArduCopter
    sent none in that window (its 0.2 Hz messages on serial0 start later or not at all before a request). A companion
    requests what it needs; to align in the imitation's ArduPilot default streams.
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
param.MOT_SPIN_ARM.type:
  imitation: absent
  firmware: REAL32
  reason: MOT_SPIN_ARM (the armed idle spin, 0.1) is not in the imitation's parameter table; to add with the firmware's
    default.
param.MOT_SPIN_ARM.value:
  imitation: absent
  firmware: 0.1
  reason: MOT_SPIN_ARM (the armed idle spin, 0.1) is not in the imitation's parameter table; to add with the firmware's
    default.
param.MOT_THST_HOVER.value:
  imitation: 0.5
  firmware: 0.39
  reason: 'Real ArduCopter''s SITL vehicle hovers at 0.39 (and learns it in flight); the imitation''s paper vehicle
    hovers at 0.5. Different vehicles: accepted.'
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
param.count:
  imitation: <50
  firmware: 500-5000
  reason: 'Real ArduCopter has about 1350 parameters; the imitation has the few a companion and its tests use. Accepted:
    the imitation does not emulate the full parameter set.'
stream.ALTITUDE.at_50hz.ack:
  imitation: ACCEPTED
  firmware: DENIED
  reason: 'ArduPilot has no ALTITUDE message (REQUEST_MESSAGE and SET_MESSAGE_INTERVAL refused, ''No ap_message
    for mavlink id (141)''); the imitation still sends it on purpose for now: without it the companion''s default-vehicle
    flights on the imitation took their altitude from LOCAL_POSITION_NED and tilted 29-47 deg. The companion already
    falls back on real ArduCopter; to remove once the default vehicle flies without it.'
stream.ALTITUDE.at_50hz.rate:
  imitation: 40-70Hz
  firmware: absent
  reason: 'ArduPilot has no ALTITUDE message (REQUEST_MESSAGE and SET_MESSAGE_INTERVAL refused, ''No ap_message
    for mavlink id (141)''); the imitation still sends it on purpose for now: without it the companion''s default-vehicle
    flights on the imitation took their altitude from LOCAL_POSITION_NED and tilted 29-47 deg. The companion already
    falls back on real ArduCopter; to remove once the default vehicle flies without it.'
