# Torque output on the paper spiral with two 1-cosine gusts (4 m/s east at 10 s for 2 s, 3 m/s north and
# 1 m/s down at 20 s for 1.5 s) on top of the paper's disturbance. A check scenario for tuned gains (docs/tuning.md).
# Run: offboard sweep configs/scenarios/torque_gust.yaml --n 200 [--controller-file T.yaml]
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
  gust:
    start_s: 10.0
    duration_s: 2.0
    peak_ned_m_s: [0.0, 4.0, 0.0]
  wind_ned_m_s: [0.0, 0.0, 0.0]
  sinusoid:
    offset:      [1.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    amplitude:   [0.5, 0.8, 0.5, 0.02, 0.02, 0.05]
    omega_rad_s: [0.5, 0.4, 0.3, 0.7, 0.7, 0.6]
    phase_rad:   [0.0, 1.5707963267948966, 3.141592653589793, 0.0, 0.0, 0.0]
