# Controller for PX4 SIH (params/vehicles/px4-sih-quadx.yaml), rates output. PX4's rate loop answers in about
# 0.1 s (40 ms dead time + 60 ms first order, end to end), so the rate mapping's lead is 0.1 s; the SMC's inner
# law must then not ask for more than that loop can give: with lead L the mapping feeds the measured rate back
# with gain L (lambda + k/Phi) - 1, which the defaults (16 + 20/0.3, L 0.05: 3.4) made an unstable rate loop
# through PX4's delay (an oscillation that grew, then a flip). Here roll/pitch lambda 8, k 7, Phi 1.0 (gain
# 0.5; attitude bandwidth about 5.6 /s, near PX4's own MC_ROLL_P 4), yaw k 2.4 (gain 0), and the north/east
# loop slower than the attitude loop (lambda 1.0, k 1.5, Phi 0.5); the desired tilt is capped at 14 deg per
# axis (an attitude flight peaked at 21.6 deg with 30). No disturbance feed-forward: on PX4 SIH's
# estimates the unmodelled-acceleration state wandered (0.3 m/s of velocity error for seconds).
# Everything else is params/controller.yaml's.
# Sliding-mode controller (MODEL.md §6), one (lambda, k, Phi) per axis; e = x_d - x, s = e_dot + lambda e.
# Units per axis: translational k in m/s^2 and Phi in m/s; angular k in rad/s^2 and Phi in rad/s.
# Defaults: tuned by a coordinate search over seeds 1-8 (docs/results.md); MODEL.md §6's table is the paper's.
# Super-twisting (switching: super_twisting): nu += sta_k1 |s|^0.5 sgn(s) + v,  v_dot = sta_k2 sgn(s)
# (sta_k1 in (m/s^2)/(m/s)^0.5 or (rad/s^2)/(rad/s)^0.5, sta_k2 in m/s^3 or rad/s^3). Roll/pitch sta_k1 24 and
# sta_k2 40 (were 8 and 20, 2026-12-15): the softer law limit-cycled on a MAVLink flight's inputs (docs/results.md).
switching: sat                     # sign | sat | super_twisting
max_tilt_deg: 14.0                 # clamp on |phi_d|, |theta_d| and the cos(phi)cos(theta) guard [deg]
min_vertical_accel_g: 0.1          # a_z' >= this * g in the thrust-vector inversion [-]
attitude_feedforward: true         # feed the tilt (and its rates) implied by the reference into roll/pitch
disturbance_feedforward: false     # subtract the estimated unmodelled acceleration w (3-state KF only)
axes:
  north:    {lambda_per_s: 1.0,  k: 1.5,  boundary_layer: 0.5, sta_k1: 1.5, sta_k2: 1.0}
  east:     {lambda_per_s: 1.0,  k: 1.5,  boundary_layer: 0.5, sta_k1: 1.5, sta_k2: 1.0}
  altitude: {lambda_per_s: 6.0,  k: 2.0,  boundary_layer: 0.3, sta_k1: 1.5, sta_k2: 1.0}
  roll:     {lambda_per_s: 8.0,  k: 7.0,  boundary_layer: 1.0, sta_k1: 24.0, sta_k2: 40.0}
  pitch:    {lambda_per_s: 8.0,  k: 7.0,  boundary_layer: 1.0, sta_k1: 24.0, sta_k2: 40.0}
  yaw:      {lambda_per_s: 2.0,  k: 2.4,  boundary_layer: 0.3, sta_k1: 0.5, sta_k2: 0.5}
