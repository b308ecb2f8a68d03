# PX4 x500 (Holybro X500 V2), as in PX4's Gazebo model x500/model.sdf.
name: x500
mass_kg: 2.064
inertia_kg_m2: [0.0217, 0.0217, 0.040]
rotor_x_m: 0.174                  # rotors at (+-0.174, +-0.174) m, FRD
rotor_y_m: 0.174
max_thrust_per_rotor_n: 8.55      # motorConstant 8.54858e-06 * maxRotVelocity 1000^2
yaw_moment_per_thrust_m: 0.016    # momentConstant
motor_time_constant_up_s: 0.0125  # timeConstantUp
motor_time_constant_down_s: 0.025 # timeConstantDown
drag_n_s_m: [0.25, 0.25, 0.5]
angular_drag_n_m_s: [0.003, 0.003, 0.004]
tilt_max_deg: 35.0
