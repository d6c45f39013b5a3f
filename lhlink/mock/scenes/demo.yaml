# lhlink demo's scene: the packaged scene (default.yaml: two made-up LH2
# stations, a Crazyflie on the floor, a motion-capture room of its own) with the
# deck as the dataset's was: the FPGA's frames through the 2021 firmware's pulse
# processor (lhlink mock --pulse-processor; bench/mock_fidelity.py compares it
# with the real deck), and the sweep noise measured for LH2 on the dataset's
# stationary crossing-beam recordings (2.3e-5 rad: Noise.measured), and the uSD card
# pausing as the dataset's did (lhlink.mock.decks.usd.CardStalls).
like: default.yaml
pulse_processor: firmware
noise: measured
card_stalls: measured  # the card's pauses, so its ring buffer drops events as the real deck's did
