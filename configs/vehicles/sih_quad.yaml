# PX4's simulator-in-hardware quadrotor (SIH, src/modules/simulation/simulator_sih) defaults.
name: sih_quad
mass_kg: 1.0                      # SIH_MASS
inertia_kg_m2: [0.025, 0.025, 0.030]  # SIH_IXX, SIH_IYY, SIH_IZZ
rotor_x_m: 0.2                    # SIH_L_PITCH
rotor_y_m: 0.2                    # SIH_L_ROLL
max_thrust_per_rotor_n: 5.0       # SIH_T_MAX
yaw_moment_per_thrust_m: 0.02     # SIH_Q_MAX 0.1 N m / SIH_T_MAX 5 N
motor_time_constant_up_s: 0.05    # SIH_T_TAU
motor_time_constant_down_s: 0.05
drag_n_s_m: [1.0, 1.0, 1.0]       # SIH_KDV
angular_drag_n_m_s: [0.025, 0.025, 0.025]  # SIH_KDW
tilt_max_deg: 35.0
