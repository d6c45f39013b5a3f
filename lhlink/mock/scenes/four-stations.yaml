# The packaged four-station room: a typical LH2 set-up for a 4 x 4 m flight
# space (x and y from -2 to 2 m), one station high in each corner of the room
# (2.6-2.9 m up, 0.4 m outside the flight space, looking 35-38 degrees down at
# the centre), with calibrations drawn like factory ones
# (four-stations-system-config.yaml, written by tools/four_station_room.py).
# The firmware keeps four stations by default (max_n_bs, the Kconfig's
# CONFIG_DECK_LIGHTHOUSE_MAX_N_BS), so every one of them is used. Everything
# else (decks, pulse processor, noise, motion capture, card) is the packaged
# default scene's; the Crazyflie stands near the middle of the floor and flies
# what it is told.
like: default.yaml
system_config: four-stations-system-config.yaml
motion: {kind: flight, start: [0.2, 0.3, 0.0]}
max_n_bs: 4
