# Controller for the ArduCopter SITL vehicle (params/vehicles/arducopter-sitl.yaml), both output modes.
# ArduPilot's own attitude loop flies the SMC's roll/pitch (measured: first order 0.15 s + 0.05 s dead time),
# so the north/east loop is slower than the default's (time-scale separation: k 1.0, Phi 0.4 m/s, lambda 3.0),
# and the tilt is capped at 13 deg per axis (18 deg combined) so that the vehicle's peak tilt stays under 20 deg.
# Everything else is params/controller.yaml's.
# Sliding-mode controller (docs/model.md §6), one (lambda, k, Phi) per axis; e = x_d - x, s = e_dot + lambda e.
# Units per axis: translational k in m/s^2 and Phi in m/s; angular k in rad/s^2 and Phi in rad/s.
# Defaults: tuned by a coordinate search over seeds 1-8 (docs/results.md); docs/model.md §6's table is the paper's.
# Super-twisting (switching: super_twisting): nu += sta_k1 |s|^0.5 sgn(s) + v,  v_dot = sta_k2 sgn(s)
# (sta_k1 in (m/s^2)/(m/s)^0.5 or (rad/s^2)/(rad/s)^0.5, sta_k2 in m/s^3 or rad/s^3). Roll/pitch sta_k1 24 and
# sta_k2 40 (were 8 and 20, 2026-12-15): the softer law limit-cycled on a MAVLink flight's inputs (docs/results.md).
switching: sat                     # sign | sat | super_twisting
max_tilt_deg: 13.0                 # clamp on |phi_d|, |theta_d| and the cos(phi)cos(theta) guard [deg]
min_vertical_accel_g: 0.1          # a_z' >= this * g in the thrust-vector inversion [-]
attitude_feedforward: true         # feed the tilt (and its rates) implied by the reference into roll/pitch
disturbance_feedforward: true      # subtract the estimated unmodelled acceleration w (3-state KF only)
axes:
  north:    {lambda_per_s: 3.0,  k: 1.0,  boundary_layer: 0.4, sta_k1: 1.5, sta_k2: 1.0}
  east:     {lambda_per_s: 3.0,  k: 1.0,  boundary_layer: 0.4, sta_k1: 1.5, sta_k2: 1.0}
  altitude: {lambda_per_s: 6.0,  k: 2.0,  boundary_layer: 0.3, sta_k1: 1.5, sta_k2: 1.0}
  roll:     {lambda_per_s: 16.0, k: 20.0, boundary_layer: 0.3, sta_k1: 24.0, sta_k2: 40.0}
  pitch:    {lambda_per_s: 16.0, k: 20.0, boundary_layer: 0.3, sta_k1: 24.0, sta_k2: 40.0}
  yaw:      {lambda_per_s: 2.0,  k: 0.5,  boundary_layer: 0.3, sta_k1: 0.5, sta_k2: 0.5}
