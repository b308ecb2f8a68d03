# The paper spiral on the mock twin of PX4 SIH with the PX4 SIH controller (configs/controllers/px4_sih.yaml),
# entered smoothly from the hover as configs/missions/px4_sih.yaml flies it; the loop ticks at 250 Hz.
# Run: offboard sim configs/scenarios/sih_spiral.yaml --controller smc,smc_do [--output rates|torque]
vehicle: ../vehicles/sih_quad.yaml
controller: ../controllers/px4_sih.yaml
duration_s: 30.0
dt_s: 0.004
physics_dt_s: 0.001
output: attitude
seed: 1
trajectory:
  type: spiral
  center_ned_m: [0.0, 0.0, 0.0]
  radius_m: 2.0
  omega_rad_s: 0.41887902047863906   # 2 pi / 15
  altitude_m: 1.0
  climb_rate_m_s: 0.1
  yaw_mode: oscillate
  yaw_amplitude_rad: 0.5
  entry_s: 2.0
