# Two 1-cosine gusts (4 m/s east at 6 s, 3 m/s north-down at 13 s), paper spiral.
# Run: offboard sim configs/scenarios/gust.yaml --controller smc,smc_do
vehicle: ../vehicles/x500.yaml
controller: ../controllers/x500_loop.yaml
duration_s: 20.0
dt_s: 0.01
physics_dt_s: 0.001
output: attitude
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
  entry_s: 2.0
disturbance:
  gust:
    start_s: 6.0
    duration_s: 2.0
    peak_ned_m_s: [0.0, 4.0, 0.0]
