# Vehicle identified by flightctl identify: the current vehicle section, plus what the flight measured (identification).
# Fly with: --params-file vehicle=params/vehicles/px4-sih-quadx.yaml
mass_kg: 1.5
arm_length_m: 0.56
inertia_kg_m2: [0.04989, 0.04989, 0.24057]
rotor_inertia_kg_m2: 0.013
thrust_coeff_n_s2_per_rad2: 2.39e-05
drag_torque_coeff_nm_s2_per_rad2: 1.39e-06
linear_drag_n_s_per_m: [0.319, 0.164, 0.0]
rotational_drag_nm_s2_per_rad2: [0.0, 0.0, 0.0]
gravity_m_s2: 9.81
thrust_to_weight: 2.0
idle_fraction: 0.15
motor_time_constant_s: 0.0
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
