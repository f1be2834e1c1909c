# The bundled SITL (python -m sitl, flightctl sitl): the emulated autopilot, its MAVLink links,
# telemetry rates, battery and faults. SI units, in the key names; PX4/ArduPilot parameter names in the
# comments (they are served under those names by the MAVLink parameter protocol). See docs/sitl.md.
autopilot: px4                     # px4 | ardupilot: the personality the vehicle speaks
system_id: 1                       # MAVLink system id of the vehicle [-]
component_id: 1                    # MAVLink component id (1 = MAV_COMP_ID_AUTOPILOT1) [-]
speed: 1.0                         # pacing: simulated seconds per wall second (0 = as fast as possible) [-]
lockstep: false                    # advance one control period per received setpoint (docs/sitl.md) [-]
home:                              # origin of the local NED frame; PX4 SITL's default home (Zurich)
  lat_deg: 47.397742               # [deg]
  lon_deg: 8.545594                # [deg]
  alt_amsl_m: 488.0                # [m]
  heading_deg: 0.0                 # initial heading psi_0, 0 = North [deg]
inner_loops:                       # docs/model.md §10: body rates follow w_dot = (w_sp - w) / tau_rate
  rate_time_constant_s: 0.05       # tau_rate [s]
  rate_loop_hz: 500.0              # rate loop; divides sim.physics_rate_hz [Hz]
  max_rate_rad_s: [3.84, 3.84, 3.49]   # MC_ROLLRATE_MAX, MC_PITCHRATE_MAX 220 deg/s, MC_YAWRATE_MAX 200 deg/s [rad/s]
  attitude_gain_per_s: [6.5, 6.5, 2.8] # MC_ROLL_P, MC_PITCH_P, MC_YAW_P [1/s]
  attitude_loop_hz: 250.0          # attitude loop; divides sim.physics_rate_hz [Hz]
position_loop:                     # Hold, Land, Takeoff, RTL, POSCTL/ALTCTL (ArduPilot LOITER, GUIDED hold)
  loop_hz: 50.0                    # divides sim.physics_rate_hz [Hz]
  pos_gain_xy_per_s: 0.95          # MPC_XY_P [1/s]
  pos_gain_z_per_s: 1.0            # MPC_Z_P [1/s]
  vel_gain_xy_per_s: 1.8           # MPC_XY_VEL_P_ACC [1/s]
  vel_gain_z_per_s: 4.0            # MPC_Z_VEL_P_ACC [1/s]
  vel_int_xy_per_s2: 0.4           # MPC_XY_VEL_I_ACC [1/s^2]
  vel_int_z_per_s2: 2.0            # MPC_Z_VEL_I_ACC [1/s^2]
  max_speed_xy_m_s: 5.0            # MPC_XY_VEL_MAX [m/s]
  max_climb_m_s: 3.0               # MPC_Z_VEL_MAX_UP [m/s]
  max_descent_m_s: 1.5             # MPC_Z_VEL_MAX_DN [m/s]
  max_tilt_deg: 35.0               # MPC_TILTMAX_AIR [deg]
  min_thrust: 0.12                 # MPC_THR_MIN, normalised [-]
px4:
  com_of_loss_t_s: 1.0             # COM_OF_LOSS_T: offboard stream loss timeout [s]
  com_obl_rc_act: 0                # COM_OBL_RC_ACT (PX4 default 0; without RC 0, 1, 2 end in Return): 0 Position 1 Altitude 2 Stabilized 3 Return 4 Land 5 Hold 6 Terminate 7 Disarm
  offboard_min_rate_hz: 2.0        # a gap longer than 1/rate breaks the offboard stream [Hz]
  offboard_min_stream_s: 0.0       # extra: OFFBOARD only once the stream has run this long (PX4: 0, one recent setpoint) [s]
  com_disarm_land_s: 2.0           # COM_DISARM_LAND: auto-disarm after landing [s]
  com_disarm_prflt_s: 10.0         # COM_DISARM_PRFLT: auto-disarm when no takeoff follows arming [s]
  mis_takeoff_alt_m: 2.5           # MIS_TAKEOFF_ALT [m]
  mpc_land_speed_m_s: 0.7          # MPC_LAND_SPEED [m/s]
  mpc_tko_speed_m_s: 1.5           # MPC_TKO_SPEED [m/s]
  rtl_return_alt_m: 10.0           # RTL_RETURN_ALT (PX4's default is 60 m) [m]
  mc_att_p_per_s: [6.5, 6.5, 2.8]  # MC_ROLL_P, MC_PITCH_P, MC_YAW_P [1/s]; PX4 main: 4.0, 4.0, 2.8 (with 4.0 the default attitude-output flight overshoots 15-18 %: the companion is tuned to 6.5)
  mc_rate_max_deg_s: [220.0, 220.0, 200.0]  # MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX [deg/s]
  mpc_tiltmax_air_deg: 45.0        # MPC_TILTMAX_AIR (PX4 default) [deg]
  stream_min_interval_us: 8000     # PX4 SITL's MAVLink loop: 200 Hz asked is delivered at 125 Hz (0 = no cap) [us]
  rate_model: px4                  # PX4 body-rate response: px4 (dead time + 2nd order, as PX4 SIH) | first_order (inner_loops tau, as ArduPilot's; docs/sitl.md)
  rate_delay_s: [0.0, 0.0, 0.09]              # 'px4': dead time roll / pitch / yaw [s]
  rate_natural_freq_rad_s: [17.0, 17.0, 12.0] # 'px4': natural frequency [rad/s]
  rate_damping: [0.65, 0.65, 2.0]             # 'px4': damping ratio [-]
ardupilot:
  guid_options: 0                  # GUID_OPTIONS; bit 3 (8): SET_ATTITUDE_TARGET thrust is thrust, not climb rate
  guid_timeout_s: 3.0              # GUID_TIMEOUT [s]
  wpnav_speed_up_m_s: 2.5          # WPNAV_SPEED_UP (250 cm/s on the wire) [m/s]
  wpnav_speed_dn_m_s: 1.5          # WPNAV_SPEED_DN (150 cm/s) [m/s]
  land_speed_m_s: 0.5              # LAND_SPEED (50 cm/s) [m/s]
  disarm_delay_s: 10               # DISARM_DELAY [s]
  pilot_takeoff_alt_m: 2.5         # PILOT_TKOFF_ALT (250 cm) [m]
  rtl_alt_m: 15.0                  # RTL_ALT (1500 cm) [m]
  ekf_time_constant_s: 5.0         # LOCAL_POSITION_NED / GLOBAL_POSITION_INT / VFR_HUD: 0 = the raw sensors; > 0 = truth + the sensors' error low-passed with this tau, as ArduCopter's EKF output (docs/sitl.md) [s]
battery:                           # 4S 5000 mAh LiPo
  cells: 4
  capacity_mah: 5000.0             # [mAh]
  full_cell_v: 4.2                 # [V]
  empty_cell_v: 3.5                # [V]
  internal_resistance_ohm: 0.02    # [ohm]
  hover_current_a: 12.0            # at hover thrust; current ~ (thrust / hover thrust)^1.5 [A]
  avionics_current_a: 0.5          # disarmed [A]
  low_pct: 20.0                    # low-battery warning [%]
  critical_pct: 10.0               # arming refused below [%]
telemetry:
  velocity_noise_std_m_s: 0.05     # noise on LOCAL_POSITION_NED / GLOBAL_POSITION_INT velocity [m/s]
  rangefinder_min_m: 0.01          # DISTANCE_SENSOR min_distance [m]
  rangefinder_max_m: 40.0          # DISTANCE_SENSOR max_distance [m]
  sensor_timeout_s: 0.5            # no sample for this long -> unhealthy in SYS_STATUS [s]
  mag_field_ned_gauss: [0.21, 0.015, 0.43]   # Earth field near Zurich, NED [gauss]
streams:                           # default rates [Hz], as PX4's mavlink 'onboard' / 'normal' modes (approx.)
  onboard:
    heartbeat_hz: 1.0
    sys_status_hz: 5.0
    highres_imu_hz: 50.0
    attitude_hz: 100.0
    attitude_quaternion_hz: 50.0
    local_position_ned_hz: 30.0
    global_position_int_hz: 50.0
    altitude_hz: 10.0
    distance_sensor_hz: 10.0
    scaled_pressure_hz: 1.0          # real PX4 'onboard': 1 Hz
    home_position_hz: 0.5
    extended_sys_state_hz: 5.0
    battery_status_hz: 0.5           # real PX4 'onboard': 0.5 Hz
    timesync_hz: 1.0
    gps_raw_int_hz: 10.0             # PX4 'onboard': every fix of the receiver (10 Hz here); ArduPilot: on request
    vfr_hud_hz: 10.0
    odometry_hz: 30.0                # PX4 'onboard' also streams these (real PX4 main: 25-40, 7-15, 7-15, 7-15, 1, 1, 1 Hz, slow)
    attitude_target_hz: 10.0
    position_target_local_ned_hz: 10.0
    servo_output_raw_hz: 10.0
    estimator_status_hz: 1.0
    system_time_hz: 1.0
    mission_current_hz: 1.0
    vibration_hz: 0.5
  normal:
    heartbeat_hz: 1.0
    sys_status_hz: 1.0
    highres_imu_hz: 2.0
    attitude_hz: 20.0
    attitude_quaternion_hz: 10.0
    local_position_ned_hz: 5.0
    global_position_int_hz: 5.0
    altitude_hz: 1.0
    distance_sensor_hz: 2.0
    scaled_pressure_hz: 1.0
    home_position_hz: 0.5
    extended_sys_state_hz: 1.0
    battery_status_hz: 0.5
    timesync_hz: 1.0
    gps_raw_int_hz: 1.0              # PX4 'normal' rates; ArduPilot: on request
    vfr_hud_hz: 4.0
links:                             # PX4 SITL's two UDP links; the remote follows the peer that talks to us
  offboard: {enabled: true, remote_host: 127.0.0.1, remote_port: 14540, local_port: 14580, streams: onboard}
  gcs:      {enabled: true, remote_host: 127.0.0.1, remote_port: 14550, local_port: 18570, streams: normal}
tcp:
  port: 0                          # e.g. 5760 to serve MAVLink over TCP as ArduPilot SITL does (0 = off)
  host: 127.0.0.1
  streams: normal
faults:                            # all off by default; see docs/sitl.md and `python -m sitl --help`
  uplink_loss: 0.0                 # datagram loss probability, client -> vehicle [-]
  downlink_loss: 0.0               # datagram loss probability, vehicle -> client [-]
  latency_s: 0.0                   # added one-way latency [s]
  jitter_s: 0.0                    # uniform extra latency in [0, jitter_s] [s]
  blackout_start_s: 0.0            # link blackout start, simulation time [s]
  blackout_duration_s: 0.0         # link blackout length (0 = none) [s]
  sensor_noise_scale: 1.0          # factor on every sensor noise sigma [-]
  sensor_dropout_prob: 0.0         # probability a sensor sample is lost [-]
  sensor_spike_prob: 0.0           # probability a sensor sample is an outlier [-]
  sensor_spike_sigma: 20.0         # outlier size, in multiples of that sensor's noise_std [-]
  motor_thrust_loss: [0.0, 0.0, 0.0, 0.0]   # thrust lost per rotor 1 front, 2 right, 3 rear, 4 left [-]
