# 3DR Iris, as in the PX4/ArduPilot Gazebo iris model.
name: iris
mass_kg: 1.545
inertia_kg_m2: [0.0291, 0.0291, 0.0552]
rotor_x_m: 0.13
rotor_y_m: 0.22
max_thrust_per_rotor_n: 7.07
yaw_moment_per_thrust_m: 0.016
motor_time_constant_up_s: 0.0125
motor_time_constant_down_s: 0.025
drag_n_s_m: [0.2, 0.2, 0.4]
angular_drag_n_m_s: [0.003, 0.003, 0.004]
tilt_max_deg: 35.0
