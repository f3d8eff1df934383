name: car-s1
description: simulated car drive, S1 scenario (MEMS IMU + GNSS, highway out-and-back)
origin:
  lat_deg: 55.7
  lon_deg: 37.53
  h_m: 150.0
imu:
  file: imu.csv
  format: rate
  rate_hz: 50.0
  axes: FLU
  noise:
    gyro_arw_deg_per_sqrt_h: 0.51
    accel_vrw_mps_per_sqrt_h: 0.24
    gyro_bias_initial_sigma_deg_per_h: 100.0
    accel_bias_initial_sigma_mps2: 0.02
    gyro_bias_instability_deg_per_h: 7.2
    gyro_bias_corr_time_s: 600.0
    accel_bias_instability_mps2: 0.0006
    accel_bias_corr_time_s: 600.0
gnss:
  file: gnss.csv
  lever_arm_b_m:
  - 0.5
  - 0.0
  - 1.3
  rate_hz: 1.0
  position_bias:
    sigma_e_m: 1.0
    sigma_n_m: 1.0
    sigma_u_m: 1.5
    corr_time_s: 600.0
truth:
  file: truth.csv
  description: exact simulated trajectory of the IMU (body origin)
odometer:
  file: odometer.csv
  rate_hz: 10.0
  use: auto
  wheels: rear
  metres_per_pulse: 0.02
  lever_arm_b_m:
  - -1.1
  - 0.0
  - -0.4
  nhc_point_b_m:
  - 0.0
  - 0.0
  - 0.0
  mounting_pitch_deg: 0.0
  mounting_heading_deg: 0.0
  mounting_sigma_deg: 2.0
  speed_sigma_mps: 0.02
  distance_sigma_m: 0.0
  speed_corr_time_s: 0.0
  time_offset_s: 0.0
  scale_factor:
    initial_sigma: 0.02
    rw_per_sqrt_h: 0.002
