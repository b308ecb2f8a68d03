# Wind 3 m/s north with Dryden turbulence (sigma 1 m/s horizontal), paper spiral.
# Run: offboard sim configs/scenarios/dryden_wind.yaml --controller smc,smc_do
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
  wind_ned_m_s: [3.0, 0.0, 0.0]
  dryden:
    enabled: true
    sigma_m_s: [1.0, 1.0, 0.5]
    length_scale_m: [200.0, 200.0, 50.0]
    airspeed_m_s: 5.0
