"""The virtual devices a client reaches the mock through: a Crazyradio that cflib's own radio
driver uses, the air, the Crazyflie's nRF side, and the UART as a serial port.

A Crazyflie talks to a computer through a Crazyradio on USB; cflib drives
the dongle through pyusb. Here the dongle is a pyusb backend
(:mod:`.crazyradio`) installed into a process by an environment variable and
a ``sitecustomize`` hook (:mod:`.install`), the air (:mod:`.air`) carries its
packets to mock Crazyflies in any process of the machine, and each mock's
radio chip (:mod:`.nrf`) acknowledges them as the Crazyflie's nRF51 does. The
Crazyflie's UART is a pty speaking CPX (:mod:`.uart`), listed by the same hook.
Nothing here imports the mock: packets cross between them, nothing else.
"""
