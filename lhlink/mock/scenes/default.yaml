# The packaged mock scene: two LH2 stations (made up, not the dataset's room),
# a Crazyflie on the floor that flies what the high-level commander tells it,
# and a motion-capture room whose frame, clock and latency differ from the
# Crazyflie's, as in the paper's setup. Its Lighthouse and uSD decks work as
# the dataset's did, each setting left at the scene default:
# - pulse_processor: firmware. The deck's FPGA frames through the 2021
#   firmware's pulse processor (lhlink.estimate.frames; for LH1 pulse_v1),
#   losing what the real deck loses (docs/results.md, bench/mock_fidelity.py).
#   'ideal' gives every sweep a sensor sees, 'relaxed' lhlink's less
#   conservative processor.
# - noise: measured. The sweep noise that reproduces the dataset's stationary
#   jitter (Table III), fitted on its crossing-beam jitter recordings
#   (Noise.measured: LH2 2.3e-5 rad, LH1 1.2e-4 rad and 0.0023 of a station's
#   sweeps lost to every sensor).
# - card_stalls: measured. The uSD card pauses as the dataset's did
#   (lhlink.mock.decks.usd.CardStalls), so a 2048-byte ring drops events as
#   the real deck's; the packaged config.txt's 4096 bytes ride them out.
system_config: default-system-config.yaml
preload_geometry: true
motion: {kind: flight, start: [0.1, -0.2, 0.0]}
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
