# The paper's ascending spiral (section 4): x = 2 cos(w t), y = 2 sin(w t), altitude 1 m + 0.1 m/s t,
# w = 2 pi / 15 rad/s, yaw_ref = 0.5 sin(w t). The paper's x, y are north, east here; its z (up) is -z_ned.
type: spiral
center_ned_m: [0.0, 0.0, 0.0]
radius_m: 2.0
omega_rad_s: 0.41887902047863906   # 2 pi / 15
altitude_m: 1.0
climb_rate_m_s: 0.1
yaw_mode: oscillate
yaw_rad: 0.0
yaw_amplitude_rad: 0.5
