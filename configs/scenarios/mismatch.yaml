# Model and hover-thrust mismatch: the controller believes 20 % less mass and inertia and a hover thrust 10 % too
# high, on the paper spiral. Run: offboard sim configs/scenarios/mismatch.yaml --controller smc,smc_do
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
mismatch:
  mass_scale: 0.8
  inertia_scale: 0.8
  hover_thrust_scale: 1.1
