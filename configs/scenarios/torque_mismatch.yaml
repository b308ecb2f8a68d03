# Torque output on the paper spiral with a wrong nominal model: the controller believes 0.8x the mass and the
# inertia and a 10 % high hover thrust (before the sweep's own --vary errors). A check scenario for tuned gains.
# Run: offboard sweep configs/scenarios/torque_mismatch.yaml --n 200 [--controller-file T.yaml]
vehicle: ../vehicles/x500.yaml
controller: ../controllers/paper_smc.yaml
duration_s: 30.0
dt_s: 0.01
physics_dt_s: 0.001
output: torque
seed: 1
trajectory:
  type: spiral
  center_ned_m: [0.0, 0.0, 0.0]
  radius_m: 2.0
  omega_rad_s: 0.41887902047863906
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
mismatch:
  mass_scale: 0.8
  inertia_scale: 0.8
  hover_thrust_scale: 1.1
