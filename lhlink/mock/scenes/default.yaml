# The packaged mock scene: two LH2 stations (made up, not the dataset's room),
# a Crazyflie on the floor that flies what the high-level commander tells it,
# and a motion-capture room whose frame, clock and latency differ from the
# Crazyflie's, as in the paper's setup. Its deck gives ideal sweeps (every
# sweep a sensor sees becomes an angle: 50 estimates/s where the real deck gives
# about 20); demo.yaml is this scene with the deck as the dataset's was.
system_config: default-system-config.yaml
preload_geometry: true
motion: {kind: flight, start: [0.1, -0.2, 0.0]}
noise: {angle_std_rad: 2.0e-5, occlusion_prob: 0.002}  # made up, near the measured LH2 2.3e-5
clock_drift_ppm: 150
mocap:
  rate_hz: 300
  latency_ms: 15
  dropout_prob: 0.002
  noise_std_m: 4.0e-5
  clock_drift_ppm: -40
  rotation_deg: [0.0, 0.0, 30.0]
  translation_m: [0.5, -0.2, 0.0]
imu: {gyro_std_dps: 0.05, acc_std_g: 0.002}
battery_v: 4.1
seed: 1
