# The paper's experiment: 30 s at dt = 0.01 s, SMC vs SMC+DO on the ascending spiral, x500, lumped disturbance.
# Run: offboard sim configs/scenarios/paper_spiral.yaml --controller smc,smc_do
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
  omega_rad_s: 0.41887902047863906   # 2 pi / 15
  altitude_m: 1.0
  climb_rate_m_s: 0.1
  yaw_mode: oscillate
  yaw_amplitude_rad: 0.5
disturbance:
  # Paper-style lumped disturbance (world-frame forces, body torques), bounded and slowly varying:
  #   force_x = 1.0 + 0.5 sin(0.5 t) N         -> north
  #   force_y = 0.8 cos(0.4 t) N               -> east (cos = sin with phase pi/2)
  #   force_up = -1.0 + 0.5 sin(0.3 t) N       -> down = 1.0 - 0.5 sin(0.3 t) (phase pi)
  #   roll/pitch torque 0.02 sin(0.7 t) N m, yaw torque 0.05 sin(0.6 t) N m (body FRD)
  sinusoid:
    offset:      [1.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    amplitude:   [0.5, 0.8, 0.5, 0.02, 0.02, 0.05]
    omega_rad_s: [0.5, 0.4, 0.3, 0.7, 0.7, 0.6]
    phase_rad:   [0.0, 1.5707963267948966, 3.141592653589793, 0.0, 0.0, 0.0]
