# The paper's spiral on the mock twin of PX4 SIH in a steady 3 m/s wind towards north (as PX4_SIH_WIND_N=3).
# Mock twin: mock-autopilot --vehicle configs/vehicles/sih_quad.yaml --scenario configs/scenarios/sih_wind.yaml
#            then: offboard fly configs/missions/px4_sih.yaml
# In process:  offboard sim configs/scenarios/sih_wind.yaml --controller smc,smc_do
vehicle: ../vehicles/sih_quad.yaml
controller: ../controllers/paper_smc.yaml
duration_s: 30.0
dt_s: 0.01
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
disturbance:
  wind_ned_m_s: [3.0, 0.0, 0.0]
