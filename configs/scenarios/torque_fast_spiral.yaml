# Torque output (the paper's experiment) on a fast spiral: radius 3 m at 1.26 rad/s (3.8 m/s), the paper's
# lumped disturbance. A check scenario for tuned gains (docs/tuning.md): not what they were tuned on.
# Run: offboard sweep configs/scenarios/torque_fast_spiral.yaml --n 200 [--controller-file T.yaml]
vehicle: ../vehicles/x500.yaml
controller: ../controllers/paper_smc.yaml
duration_s: 20.0
dt_s: 0.01
physics_dt_s: 0.001
output: torque
seed: 1
trajectory:
  type: spiral
  center_ned_m: [0.0, 0.0, 0.0]
  radius_m: 3.0
  omega_rad_s: 1.26
  altitude_m: 1.0
  climb_rate_m_s: 0.1
  yaw_mode: oscillate
  yaw_amplitude_rad: 0.5
disturbance:
  sinusoid:
    offset:      [1.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    amplitude:   [0.5, 0.8, 0.5, 0.02, 0.02, 0.05]
    omega_rad_s: [0.5, 0.4, 0.3, 0.7, 0.7, 0.6]
    phase_rad:   [0.0, 1.5707963267948966, 3.141592653589793, 0.0, 0.0, 0.0]
