# The paper's quadcopter: Darwito & Agustina (2023) Table 1, corrected as in docs/model.md
# (docs/model.md §2). SI units; the unit of every field is in its name and its comment.
# Frames: world NED, body FRD. '+' layout, rotors 1 front, 2 right, 3 rear, 4 left.
mass_kg: 1.5                       # m [kg]
arm_length_m: 0.56                 # l, centre to rotor axis [m]
inertia_kg_m2: [0.04989, 0.04989, 0.24057]   # J_x, J_y, J_z, FRD principal moments [kg m^2]
rotor_inertia_kg_m2: 0.013         # J_r [kg m^2] (implausibly large, kept as published; A#5)
thrust_coeff_n_s2_per_rad2: 2.39e-5      # K_T: T_i = K_T w_i^2 [N s^2/rad^2]
drag_torque_coeff_nm_s2_per_rad2: 1.39e-6  # K_d: Q_i = K_d w_i^2 [N m s^2/rad^2]
linear_drag_n_s_per_m: [0.319, 0.164, 0.0] # d_N, d_E, d_D world-axis drag [N s/m] (docs/model.md §2 assignment)
rotational_drag_nm_s2_per_rad2: [0.0, 0.0, 0.0]  # K_4, K_5, K_6 [N m s^2/rad^2]
gravity_m_s2: 9.81                 # g [m/s^2] (paper's 0.81 is a typo; A#1)
thrust_to_weight: 2.0              # U1_max / (m g) [-]; sets w_max = sqrt(T/W) w_hover
idle_fraction: 0.15                # w_min / w_max [-]
motor_time_constant_s: 0.0         # first-order rotor lag tau_m [s]; 0 = ideal (the paper)
front_rear_spin_cw: true           # rotors 1 and 3 turn CW seen from above (docs/model.md §1)
