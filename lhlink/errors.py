"""lhlink's own errors: library code raises them, only ``lhlink.cli`` prints them.

The root, :class:`LhlinkError`, lives in :mod:`lhlink.protocol.errors` so that the protocol
layer's errors can derive from it too; it is re-exported here for the layers above.
"""
from lhlink.protocol.errors import LhlinkError

__all__ = ["LhlinkError", "EstimatorInputError", "AnalysisInputError", "ChoiceError"]


class EstimatorInputError(LhlinkError):
    """A log or configuration cannot feed the estimator asked for."""


class AnalysisInputError(LhlinkError):
    """A log or mocap file lacks what the analysis needs (LED sync events, estimates)."""


class ChoiceError(LhlinkError, ValueError):
    """A name that is no estimator or pulse processor, or none for the system asked for."""
