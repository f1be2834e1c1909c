# PX4 SITL with its SIH simulator, quadrotor x (airframe 10040_sihsim_quadx), PX4 main 02e73e3 (1.17.0 alpha),
# as flightctl flies it (OFFBOARD, SET_ATTITUDE_TARGET). Fly with:
#   --params-file vehicle=params/vehicles/px4-sih-quadx.yaml --params-file controller=params/vehicles/px4-sih-quadx-controller.yaml
#   --params-file estimator=params/vehicles/px4-sih-quadx-estimator.yaml
# Rigid body: SIH's own parameters, read from the firmware (SIH_MASS 1.0 kg, SIH_IXX/IYY/IZZ, SIH_L_ROLL 0.2 m,
# SIH_T_MAX 5 N per rotor, so thrust-to-weight 20 N / 9.81 N; SIH_Q_MAX 0.1 N m; SIH_KDV 1.0 N s/m linear drag on
# every axis; SIH_T_TAU 0.05 s). SIH has no rotor inertia. K_T and K_d are chosen so that T_max = 5 N and
# Q_max = 0.1 N m at 1000 rad/s (only their ratios matter to the controller).
# The last block is what the identification flight measured (reproduce: python -m flightctl.autopilots.px4_identify
#   --connect udpin:127.0.0.1:14540 --out id.yaml, against a PX4 SIH started as in docs/real-drone.md).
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
identified: "PX4 1.17.0 alpha SIH quadx, px4_identify 2026-12-24"
hover_thrust_norm: 0.494          # PX4's own thrust setpoint (ATTITUDE_TARGET) in AUTO.LOITER, |vz| < 0.25 m/s: 0.485-0.495
                                  # over 3 runs, and the mean offboard thrust holding altitude 0.493 (MPC_THR_HOVER says 0.5)
rate_time_constant_s: 0.06        # roll/pitch-rate doublets +-0.5 rad/s (type_mask 128), end to end on our clock
rate_delay_s: 0.04                # (sent setpoint -> ATTITUDE's rate as received): first order 55-65 ms plus dead
                                  # time 36-40 ms, gain 1.11-1.13 (slight overshoot)
