# Vehicle identified by flightctl identify: the current vehicle section, plus what the flight measured (identification).
# Fly with: --params-file vehicle=params/vehicles/arducopter-sitl.yaml
mass_kg: 1.5
arm_length_m: 0.56
inertia_kg_m2: [0.04989, 0.04989, 0.24057]
rotor_inertia_kg_m2: 0.013
thrust_coeff_n_s2_per_rad2: 2.39e-05
drag_torque_coeff_nm_s2_per_rad2: 1.39e-06
# linear drag: fitted on flights (python -m tests.firmware.arducopter_drag REC...), 0.24-0.27 /s per axis times
# 1.5 kg; identify does not measure it (the paper's [0.319, 0.164] under-compensated east by half)
linear_drag_n_s_per_m: [0.39, 0.39, 0.0]
rotational_drag_nm_s2_per_rad2: [0.0, 0.0, 0.0]
gravity_m_s2: 9.81
thrust_to_weight: 2.0
idle_fraction: 0.15
motor_time_constant_s: 0.0
front_rear_spin_cw: true
identification:
  autopilot: ArduPilot
  firmware: 4.7.0 dev
  date_utc: '2026-12-24T12:52:01Z'
  hover_thrust: 0.3694
  hover_thrust_fit: 0.3685
  thrust_slope_m_s2: 26.755
  thrust_tau_s: 0.007
  thrust_delay_s: 0.0191
  thrust_fit_r2: 0.995
  rate_tau_s: [0.0266, 0.0262, 0.2662]
  rate_delay_s: [0.0334, 0.0351, 0.2341]
  rate_gain: [0.959, 0.957, 1.238]
  rate_fit_r2: [0.99, 0.989, 0.943]
  attitude_hz: 200.0
  imu_hz: 200.0
  local_position_hz: 50.0
  clock_lag_ms_p50: -6.9
