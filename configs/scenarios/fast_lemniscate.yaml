# Fast lemniscate (Gerono): half-width 3 m at 0.9 rad/s, up to 3.8 m/s, entered smoothly in 3 s.
# Run: offboard sim configs/scenarios/fast_lemniscate.yaml --controller smc,smc_do [--output torque|rates]
vehicle: ../vehicles/x500.yaml
controller: ../controllers/x500_loop.yaml
duration_s: 20.0
dt_s: 0.01
physics_dt_s: 0.001
output: attitude
seed: 1
trajectory:
  type: lemniscate
  center_ned_m: [0.0, 0.0, 0.0]
  radius_m: 3.0
  omega_rad_s: 0.9
  altitude_m: 1.5
  yaw_mode: fixed
  entry_s: 3.0
