# Fast spiral: radius 3 m at 1.26 rad/s (3.8 m/s), entered smoothly from the hover in 3 s.
# Run: offboard sim configs/scenarios/fast_spiral.yaml --controller smc,smc_do [--output torque|rates]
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
  radius_m: 3.0
  omega_rad_s: 1.26
  altitude_m: 1.0
  climb_rate_m_s: 0.1
  yaw_mode: oscillate
  yaw_amplitude_rad: 0.5
  entry_s: 3.0
