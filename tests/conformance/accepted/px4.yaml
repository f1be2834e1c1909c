# Accepted differences: the bundled imitation (python -m sitl) against real PX4 SITL (SIH).
# One entry per fact key of tests/conformance/probe.py, sorted by key: the imitation's value, the
# firmware's value, and why the difference is accepted. Remove an entry when the imitation is fixed
# (tests/conformance/test_conformance.py fails on a stale entry). See docs/real-drone.md, Conformance.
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
autopilot_version.capabilities.set_position_target_local_ned:
  imitation: false
  firmware: true
  reason: Real PX4 takes SET_POSITION_TARGET_LOCAL_NED (offboard position/velocity setpoints) and says so; the imitation
    does not implement that message, so it must not claim it. flightctl sends attitude and rate setpoints only.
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
default_stream.CURRENT_MODE:
  imitation: absent
  firmware: slow
  reason: Real PX4's onboard link streams CURRENT_MODE (436) by default; pymavlink's dialect, which the imitation
    encodes with, does not define it, so it cannot send it. Extra traffic a companion must skip.
default_stream.OPEN_DRONE_ID_LOCATION:
  imitation: absent
  firmware: 0.7-1.5Hz
  reason: Real PX4's onboard link streams its Remote ID (OPEN_DRONE_ID_*) messages by default; the imitation has
    no Remote ID. Extra traffic a companion must skip.
default_stream.OPEN_DRONE_ID_SYSTEM:
  imitation: absent
  firmware: 0.7-1.5Hz
  reason: Real PX4's onboard link streams its Remote ID (OPEN_DRONE_ID_*) messages by default; the imitation has
    no Remote ID. Extra traffic a companion must skip.
default_stream.PING:
  imitation: absent
  firmware: 0.7-1.5Hz
  reason: Real PX4 sends PING requests at 1 Hz on the onboard link; the imitation answers a client's PING but sends
    none of its own (in lockstep each request would wait for a period). A companion may answer or ignore them.
default_stream.TIMESYNC:
  imitation: 0.7-1.5Hz
  firmware: 7-15Hz
  reason: 'Real PX4 sends its own TIMESYNC requests at 10 Hz on the onboard link; the imitation keeps 1 Hz on purpose:
    in lockstep a TIMESYNC with tc1 = 0 is the period marker''s form, and ten a second would each look like one to a
    lockstep client. A companion must answer or ignore them at any rate.'
param.MC_PITCH_P.value:
  imitation: 6.5
  firmware: 4
  reason: 'The imitation keeps 6.5, not PX4''s 4.0, because flightctl''s attitude-output gains were tuned against the
    imitation''s 6.5; with 4.0 its default attitude flight on the imitation overshoots 15-18 % (settling in 2.9-3.4 s
    instead of 1.65 s). To align once the companion''s attitude output is tuned for PX4''s 4.0 (docs/sitl.md).'
param.MC_ROLL_P.value:
  imitation: 6.5
  firmware: 4
  reason: 'The imitation keeps 6.5, not PX4''s 4.0, because flightctl''s attitude-output gains were tuned against the
    imitation''s 6.5; with 4.0 its default attitude flight on the imitation overshoots 15-18 % (settling in 2.9-3.4 s
    instead of 1.65 s). To align once the companion''s attitude output is tuned for PX4''s 4.0 (docs/sitl.md).'
param.MPC_XY_VEL_MAX.value:
  imitation: 5
  firmware: 12
  reason: The imitation's default is tuned for the paper's vehicle, not PX4's default airframe value; to align with
    the firmware's default where the imitation's loops allow it.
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
param.count:
  imitation: <50
  firmware: 500-5000
  reason: 'Real PX4 has about 900 parameters; the imitation has the few a companion and its tests use. Accepted:
    the imitation does not emulate the full parameter set.'
takeoff.liftoff_after_arm:
  imitation: <1s
  firmware: 1-8s
  reason: Real PX4 leaves the ground 1.7-5 s after arming and NAV_TAKEOFF (spool-up, then the take-off ramp); the
    imitation within 0.5 s. To fix in the imitation's arming / take-off.
