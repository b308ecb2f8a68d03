# PX4 v1.16 SIH quadrotor (configs/missions/px4_sih.yaml) and its mock twin: the law told about the loop it
# drives (docs/control-law.md). One gain set for SMC and SMC+DO; the only difference is the observer.
# Channels: x, y, z (NED), roll, pitch, yaw (the angle channels act in torque output only).
lambda_per_s:   [2.0, 2.0, 2.0, 8.0, 8.0, 4.0]     # sliding surface s = e' + Lambda e
k_linear_per_s: [0.7, 0.7, 0.7, 10.0, 10.0, 6.0]   # K_s: s' = -K_s s - K sw(s); low: the attitude loop lags
k_switch:       [2.0, 2.0, 2.0, 5.0, 5.0, 2.0]     # K, m/s^2 (x, y, z), rad/s^2 (angles)
boundary_layer: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5]     # SMC: sat(s / phi)
kappa:          [2.0, 2.0, 2.0, 2.0, 2.0, 2.0]     # SMC+DO: tanh(kappa s), kappa = 1/phi
observer:
  form: auxiliary
  gain_per_s: [5.0, 5.0, 5.0, 20.0, 20.0, 20.0]
  d_max: [5.0, 5.0, 5.0, 0.5, 0.5, 0.5]             # N (x, y, z), N m (angles)
  output_filter_rad_s: 10.0
loop:
  prediction_s: 0.07              # PX4: ~0.06 s dead time, 0.17 s rise (px4-sih-data); 0.10 rang at 1.5 Hz
  thrust_time_constant_s: 0.05    # SIH_T_TAU
  velocity_blend_rad_s: 5.0       # EKF2 moves its position against its velocity by ~0.2 m/s (GPS fusion)
allocation:
  thrust_min_fraction: 0.05
  thrust_max_fraction: 0.95
  attitude_filter_rad_s: 30.0
