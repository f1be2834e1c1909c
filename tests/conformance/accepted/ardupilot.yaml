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
  reason: Real ArduCopter offers MAVLink FTP (ground stations fetch parameters with it); the imitation does not
    implement FTP, so it must not claim it (clients fall back to PARAM_REQUEST_LIST).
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
autopilot_version.capabilities.set_position_target_global_int:
  imitation: false
  firmware: true
  reason: Real ArduCopter has this capability (missions, fence, rally, FTP, terrain, termination, compass calibration,
    global position targets); the imitation does not implement it (docs/sitl.md, differences), so it must not claim
    it.
autopilot_version.capabilities.set_position_target_local_ned:
  imitation: false
  firmware: true
  reason: Real ArduCopter takes SET_POSITION_TARGET_LOCAL_NED in GUIDED; the imitation has no handler for it (it
    used to claim the bit by a wrong constant), so it must not claim it.
autopilot_version.capabilities.terrain:
  imitation: false
  firmware: true
  reason: Real ArduCopter has this capability (missions, fence, rally, FTP, terrain, termination, compass calibration,
    global position targets); the imitation does not implement it (docs/sitl.md, differences), so it must not claim
    it.
command.MAV_CMD_REQUEST_MESSAGE.AVAILABLE_MODES.ack:
  imitation: FAILED
  firmware: ACCEPTED
  reason: Real ArduCopter answers REQUEST_MESSAGE for AVAILABLE_MODES (one message per mode; it sends no stream
    for about 3.5 s meanwhile); the imitation does not implement the message and refuses it (FAILED). No flightctl
    code path asks for it; to add in the imitation.
command.MAV_CMD_REQUEST_MESSAGE.AVAILABLE_MODES.answered:
  imitation: false
  firmware: true
  reason: Real ArduCopter answers REQUEST_MESSAGE for AVAILABLE_MODES (one message per mode; it sends no stream
    for about 3.5 s meanwhile); the imitation does not implement the message and refuses it (FAILED). No flightctl
    code path asks for it; to add in the imitation.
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
  reason: The parameter exists on real ArduCopter (the throttle of ground idle) but not in the imitation, whose
    ground idle gives no thrust (its arming delay and spool-up are timed, sitl/ardupilot_rules.py). To add with
    an idle-thrust model.
param.MOT_SPIN_ARM.value:
  imitation: absent
  firmware: 0.1
  reason: The parameter exists on real ArduCopter (the throttle of ground idle) but not in the imitation, whose
    ground idle gives no thrust (its arming delay and spool-up are timed, sitl/ardupilot_rules.py). To add with
    an idle-thrust model.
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
