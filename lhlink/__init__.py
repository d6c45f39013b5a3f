"""lhlink: record Lighthouse experiments with a Crazyflie and measure how good the positioning was.

Subpackages, one per concern: ``cli`` (the ``lhlink`` command). Pure formats
live in the top-level ``protocol`` package.
"""
__version__ = "0.1.0"
