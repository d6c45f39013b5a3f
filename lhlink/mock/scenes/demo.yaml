# lhlink demo's scene: the packaged scene (default.yaml: two made-up LH2
# stations, a Crazyflie on the floor, a motion-capture room of its own) with the
# deck as the dataset's was: the FPGA's frames through the 2021 firmware's pulse
# processor (lhlink mock --pulse-processor; bench/mock_fidelity.py compares it
# with the real deck), and no noise line, so the sweep noise is the one measured
# for LH2 on the dataset's stationary crossing-beam recordings (2.3e-5 rad:
# Noise.measured).
system_config: default-system-config.yaml
preload_geometry: true
motion: {kind: flight, start: [0.1, -0.2, 0.0]}
pulse_processor: firmware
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
