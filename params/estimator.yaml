# Kalman filters (MODEL.md §8 and §13), on filterpy. Q from a white-noise acceleration/jerk model.
translational:                     # one 3-state filter per NED axis: [position m, velocity m/s, unmodelled accel w m/s^2]
  accel_noise_m_s2: 0.005          # sigma of the velocity random walk driving noise [m/s^2]
  w_rate_noise_m_s3: [0.05, 0.05, 0.003]  # sigma of the w random walk driving noise, N, E, D [m/s^3]
  accel_meas_std_m_s2: 0.8         # R of the accelerometer-as-measurement-of-w [m/s^2]; above the sensor's 0.2: see docs/model.md
  position_meas_std_m: 0.02        # R of the horizontal position fix [m]
  baro_meas_std_m: 0.065           # R of the barometric altitude [m]; the sensor's 0.05 inflated by tuning
  initial_std: [0.001, 0.001, 1.0]  # P0 sqrt-diagonal [m, m/s, m/s^2]: the pad start is known, w is not
attitude:                          # one 2-state filter per Euler angle: [angle rad, Euler rate rad/s]
  angular_accel_noise_rad_s2: 5.0  # sigma_u of the model angular acceleration [rad/s^2]
  angle_meas_std_rad: 0.01         # R of the AHRS angle [rad]
  rate_meas_std_rad_s: 0.02        # R of the Euler rate from the gyro [rad/s]
  initial_std: [0.01, 0.01]        # P0 sqrt-diagonal [rad, rad/s]
gate_sigma: 5.0                    # innovation gate: reject a measurement whose NIS exceeds gate_sigma^2 (per dof) [-]
