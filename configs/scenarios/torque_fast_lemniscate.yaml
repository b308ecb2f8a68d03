# Torque output on a fast lemniscate (half-width 3 m at 0.9 rad/s: up to 3.8 m/s), the paper's disturbance.
# A check scenario for tuned gains (docs/tuning.md).
# Run: offboard sweep configs/scenarios/torque_fast_lemniscate.yaml --n 200 [--controller-file T.yaml]
vehicle: ../vehicles/x500.yaml
controller: ../controllers/paper_smc.yaml
duration_s: 20.0
dt_s: 0.01
physics_dt_s: 0.001
output: torque
seed: 1
trajectory:
  type: lemniscate
  center_ned_m: [0.0, 0.0, 0.0]
  radius_m: 3.0
  omega_rad_s: 0.9
  altitude_m: 1.5
  yaw_mode: fixed
disturbance:
  sinusoid:
    offset:      [1.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    amplitude:   [0.5, 0.8, 0.5, 0.02, 0.02, 0.05]
    omega_rad_s: [0.5, 0.4, 0.3, 0.7, 0.7, 0.6]
    phase_rad:   [0.0, 1.5707963267948966, 3.141592653589793, 0.0, 0.0, 0.0]
