# Kalman filters (docs/model.md §8 and §13), on filterpy. Q from a white-noise acceleration/jerk model.
translational:                     # one 3-state filter per NED axis: [position m, velocity m/s, unmodelled accel w m/s^2]
  accel_noise_m_s2: 0.005          # sigma of the velocity random walk driving noise [m/s^2]
  w_rate_noise_m_s3: [0.025, 0.025, 0.003]  # sigma of the w random walk driving noise, N, E, D [m/s^3]; N/E slower since the tilt coupling models the tilt-error part
  accel_meas_std_m_s2: 0.8         # R of the accelerometer-as-measurement-of-w [m/s^2]; above the sensor's 0.2: see docs/model.md
  position_meas_std_m: 0.02        # R of the horizontal position fix [m]
  baro_meas_std_m: 0.08            # R of the barometric altitude [m]; the sensor's 0.05 inflated by tuning (seeds 1-8)
  initial_std: [0.001, 0.001, 1.0]  # P0 sqrt-diagonal [m, m/s, m/s^2]: the pad start is known, w is not
  # Thrust scale k = (true thrust per mass) / (the model's): a vehicle 20 % lighter has k = 1.25. Off, w alone
  # stands for a mass error, and w (a slow random walk) lags it whenever the thrust changes, because the error
  # k U1/m - U1/m moves with U1: the estimate then runs 2-7 cm off the truth for seconds, and mass x0.8 / x1.2
  # settle within 5 % in 3.6 / 8 s (docs/results.md §3). On, k is learnt from the body-z accelerometer in flight
  # (the specific force there is k U1/m whatever the attitude) within about 0.1 s, the filter and the controller
  # fly m/k, and w keeps only the slow rest (flightctl/estimation/thrust_scale.py).
  thrust_scale: false              # estimate k and fly with it [-]
  thrust_scale_initial_std: 0.3    # P0 sigma of k [-]: a mass (or thrust coefficient) known to +-30 %
  thrust_scale_accel_std_m_s2: 0.3  # R of the body-z specific force [m/s^2]; the sensor's 0.2 plus rotor vibration margin
  thrust_scale_transfer: true      # when k moves, w takes the difference at the current thrust (w has the barometer's evidence, k only the accelerometer's)
  thrust_scale_rate_noise: 0.0     # density of k's random walk [1/sqrt(s)]; 0: a constant (a mass does not drift in flight)
attitude:                          # one 2-state filter per Euler angle: [angle rad, Euler rate rad/s]
  angular_accel_noise_rad_s2: 5.0  # sigma_u of the model angular acceleration [rad/s^2]
  angle_meas_std_rad: 0.01         # R of the AHRS angle [rad]
  rate_meas_std_rad_s: 0.02        # R of the Euler rate from the gyro [rad/s]
  initial_std: [0.01, 0.01]        # P0 sqrt-diagonal [rad, rad/s]
gate_sigma: 5.0                    # innovation gate: reject a measurement whose NIS exceeds gate_sigma^2 (per dof) [-]
# Raw-sensor estimator (estimator 'sensor_ekf', flightctl/estimation/sensor_ekf.py): attitude EKF + altitude KF + N/E KF.
# Tuned on real logs (a 248 Hz PX4 handheld ULog, a 50 Hz ArduPilot flight); the noises absorb vibration and
# linear acceleration, so they exceed the datasheet values.
sensor_ekf:
  gravity_m_s2: 9.81               # gravitational acceleration g [m/s^2]
  gyro_noise_rad_s: 0.01           # gyro white-noise density, the angle random walk [rad/s/sqrt(Hz)]
  gyro_bias_rw_rad_s2: 0.0001      # gyro bias random-walk density [rad/s^2/sqrt(Hz)]
  gyro_bias_limit_rad_s: 0.1       # clamp on each estimated gyro bias component [rad/s]
  accel_dir_std: 0.15              # R of the unit gravity direction per update, ~ tilt sigma [-] (rad)
  accel_inflation_m_s2: 1.0        # | |f| - g | at which the gravity-direction sigma doubles [m/s^2]
  accel_skip_m_s2: 3.0             # no gravity update when | |f| - g | exceeds this [m/s^2]
  accel_update_every: 8            # gravity update every N IMU samples, on their mean specific force [-]
  mag_std_rad: 0.1                 # R of the magnetometer heading [rad]
  mag_min_interval_s: 0.05         # minimum time between two heading updates [s]
  declination_rad: 0.0             # magnetic declination, east positive [rad]
  vert_accel_noise_m_s2: 0.03      # vertical accelerometer white-noise density [m/s^2/sqrt(Hz)]
  vert_accel_bias_rw_m_s3: 0.001   # vertical accelerometer bias random-walk density [m/s^3/sqrt(Hz)]
  baro_std_m: 0.3                  # R of the barometric altitude [m]
  horiz_accel_noise_m_s2: 1.0      # white-acceleration density of the north/east position filter [m/s^2/sqrt(Hz)]
  position_std_m: 0.05             # R of the horizontal position fix [m]
  initial_tilt_std_rad: 0.1        # P0 sigma of roll and pitch after the accelerometer initialisation [rad]
  initial_yaw_std_rad: 0.1         # P0 sigma of yaw0 before any magnetometer sample [rad]
  initial_gyro_bias_std_rad_s: 0.01  # P0 sigma of each gyro bias [rad/s]
  initial_pos_std_m: 0.01          # P0 sigma of the start position, each NED axis [m]
  initial_vel_std_m_s: 0.01        # P0 sigma of the start velocity, each NED axis [m/s]
  initial_accel_bias_std_m_s2: 0.2  # P0 sigma of the vertical accelerometer bias [m/s^2]
  gate_sigma: 5.0                  # innovation gate: reject when NIS > gate_sigma^2 per dof [-]
  gate_reset_count: 10             # consecutive rejections after which the next sample is fused ungated [-]
  max_imu_gap_s: 0.1               # IMU intervals longer than this are not integrated, counted in gaps [s]
