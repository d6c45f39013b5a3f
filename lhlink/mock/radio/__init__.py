"""Radio for the mock: a virtual Crazyradio that cflib's own radio driver uses, the air, the nRF.

A Crazyflie talks to a computer through a Crazyradio on USB; cflib drives
the dongle through pyusb. Here the dongle is a pyusb backend
(:mod:`.crazyradio`) installed into a process by an environment variable and
a ``sitecustomize`` hook (:mod:`.install`), the air (:mod:`.air`) carries its
packets to mock Crazyflies in any process of the machine, and each mock's
radio chip (:mod:`.nrf`) acknowledges them as the Crazyflie's nRF51 does.
"""
