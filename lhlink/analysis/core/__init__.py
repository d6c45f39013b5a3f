"""The analysis proper: numpy in, numbers out; no files, no printing, no plotting.

Spatiotemporal alignment with motion capture (:mod:`.alignment`) and the
paper's metrics (:mod:`.metrics`). Imports ``lhlink.protocol`` and
``lhlink.estimate`` only.
"""
