# Simulation timing, randomness and environment.
physics_rate_hz: 1000.0            # RK4 truth integration rate [Hz]; a whole multiple of control_rate_hz
control_rate_hz: 200.0             # estimator + controller tick [Hz]
seed: 1                            # numpy Generator seed for all noise [-]
wind:
  kind: none                       # none | constant | gust | turbulence
  mean_ned_m_s: [0.0, 0.0, 0.0]    # constant wind velocity (NED, the air's velocity) [m/s]
  gust_peak_ned_m_s: [2.828427, 2.828427, 0.0]  # 1-cos discrete gust peak velocity (4 m/s towards north-east) [m/s]
  gust_start_s: 6.0                # gust onset [s]
  gust_duration_s: 2.0             # gust length [s]
  turbulence_intensity_m_s: 1.0    # Dryden sigma_u = sigma_v, sigma_w = 0.5 * this [m/s]
  turbulence_length_m: 50.0        # Dryden scale length L_u = L_v, L_w = L/2... see docs/model.md [m]
  airspeed_m_s: 2.0                # reference airspeed for Taylor's frozen-turbulence hypothesis [m/s]
