"""A simulated Crazyflie that real cflib connects to over its UDP driver.

It is the far side of the real protocol: a CRTP endpoint (``server``) in
front of a simulated Crazyflie (``crazyflie``) with the services cflib uses
(``services``), a Lighthouse, uSD-card and active-marker deck (``decks``), a
scene with its motion-capture recorder (``scene``), and the onboard pipeline
shared with the offline replay (``lhlink.estimate``).
"""
from .server import MockServer

__all__ = ["MockServer", "server", "crazyflie", "services", "decks", "scene", "motion",
           "memories", "variables", "playback"]
