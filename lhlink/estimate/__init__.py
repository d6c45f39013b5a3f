"""The onboard Lighthouse pipeline, replayed offline: calibration, rays, crossing beam, measurement model.

Faithful first: every function computes in float32, in the firmware's order of
operations, unless given ``dtype=np.float64`` for analysis. All functions are
vectorised over samples. Imports ``protocol`` only, never link code.
"""
