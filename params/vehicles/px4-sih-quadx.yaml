# PX4 SITL with its SIH simulator, quadrotor x (airframe 10040_sihsim_quadx), PX4 main 02e73e3 (1.17.0 alpha),
# as flightctl flies it (OFFBOARD, SET_ATTITUDE_TARGET). Fly with:
#   --params-file vehicle=params/vehicles/px4-sih-quadx.yaml --params-file controller=params/vehicles/px4-sih-quadx-controller.yaml
#   --params-file estimator=params/vehicles/px4-sih-quadx-estimator.yaml
# Rigid body: SIH's own parameters, read from the firmware (SIH_MASS 1.0 kg, SIH_IXX/IYY/IZZ, SIH_L_ROLL 0.2 m,
# SIH_T_MAX 5 N per rotor, so thrust-to-weight 20 N / 9.81 N; SIH_Q_MAX 0.1 N m; SIH_KDV 1.0 N s/m linear drag on
# every axis; SIH_T_TAU 0.05 s). SIH has no rotor inertia. K_T and K_d are chosen so that T_max = 5 N and
# Q_max = 0.1 N m at 1000 rad/s (only their ratios matter to the controller).
# The identification block is what `flightctl identify --connect udpin:127.0.0.1:14540` measured on this firmware
# (hover thrust 0.493 where MPC_THR_HOVER says 0.5; roll/pitch rate loop: 56-58 ms first order plus 32-33 ms dead
# time, gain 1.10-1.12). A second, independent measurement (PX4's own take-off, hover and doublets) gave the same
# (hover 0.485-0.495; 55-65 ms plus 36-40 ms, gain 1.11-1.13; docs/real-drone.md §11).
mass_kg: 1.0
arm_length_m: 0.2
inertia_kg_m2: [0.025, 0.025, 0.030]
rotor_inertia_kg_m2: 0.0
thrust_coeff_n_s2_per_rad2: 5.0e-6
drag_torque_coeff_nm_s2_per_rad2: 1.0e-7
linear_drag_n_s_per_m: [1.0, 1.0, 1.0]
rotational_drag_nm_s2_per_rad2: [0.0, 0.0, 0.0]
gravity_m_s2: 9.81
thrust_to_weight: 2.039
idle_fraction: 0.15
motor_time_constant_s: 0.05
front_rear_spin_cw: true
identification:
  autopilot: PX4
  firmware: 1.17.0 alpha
  date_utc: '2026-12-24T12:53:18Z'
  hover_thrust: 0.493
  hover_thrust_fit: 0.4922
  thrust_slope_m_s2: 19.441
  thrust_tau_s: 0.044
  thrust_delay_s: 0.0001
  thrust_fit_r2: 0.175
  rate_tau_s: [0.0558, 0.0584, 0.3254]
  rate_delay_s: [0.0334, 0.0315, 0.1192]
  rate_gain: [1.1, 1.121, 0.99]
  rate_fit_r2: [0.857, 0.951, 0.963]
  attitude_hz: 175.0
  imu_hz: 124.9
  local_position_hz: 50.0
  clock_lag_ms_p50: -0.4
