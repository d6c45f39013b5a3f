"""Talking to a Crazyflie through cflib: connect, status, geometry, uSD logging, download, session.

Everything here works the same on ``radio://``, ``usb://``, ``serial://`` and
the mock's ``udp://``: the client side is cflib throughout.
"""
