# ArduCopter 4.7.0-dev SITL, built-in multicopter physics (--model +), as flightctl flies it (GUIDED_NOGPS,
# ATC_ANGLE_BOOST 0, GUID_OPTIONS 8). Fly with: --params-file vehicle=params/vehicles/arducopter-sitl.yaml
# The rigid-body fields are the default quad's (the controller's outer loop and the thrust map do not use the
# mass: thrust = U1 * hover / (m g)); the last block is what the identification flight measured:
#   python -m flightctl.autopilots.identify_ardupilot --connect tcp:127.0.0.1:5760 --out id.yaml
mass_kg: 1.5
arm_length_m: 0.56
inertia_kg_m2: [0.04989, 0.04989, 0.24057]
rotor_inertia_kg_m2: 0.013
thrust_coeff_n_s2_per_rad2: 2.39e-5
drag_torque_coeff_nm_s2_per_rad2: 1.39e-6
linear_drag_n_s_per_m: [0.319, 0.164, 0.0]
rotational_drag_nm_s2_per_rad2: [0.0, 0.0, 0.0]
gravity_m_s2: 9.81
thrust_to_weight: 2.0
idle_fraction: 0.15
motor_time_constant_s: 0.0
front_rear_spin_cw: true
identified: "ArduCopter 4.7.0-dev SITL --model +, identify_ardupilot 2026-12-24"
hover_thrust_norm: 0.369          # mean thrust in hover, |climb rate| < 0.1 m/s (MOT_THST_HOVER said 0.39)
attitude_time_constant_s: 0.155   # roll attitude doublet +-5 deg (type_mask 7): first order ...
attitude_delay_s: 0.045           # ... plus dead time, gain 1.01
rate_time_constant_s: 0.03        # roll-rate doublet +-0.5 rad/s (type_mask 128), gain 1.02
rate_delay_s: 0.03
spool_delay_s: 2.51               # arm acknowledgement to EXTENDED_SYS_STATE leaving ON_GROUND
