"""The paper's analysis (section IV): spatiotemporal alignment with motion capture, and metrics.

Pure numpy in, numbers out: no printing, no link code. Imports ``protocol``
and ``lhlink.estimate`` only.
"""
