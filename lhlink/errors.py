"""lhlink's own errors: library code raises them, only ``lhlink.cli`` prints them."""


class LhlinkError(Exception):
    """A failure the user can act on; its message names what and where, in one line."""


class EstimatorInputError(LhlinkError):
    """A log or configuration cannot feed the estimator asked for."""


class AnalysisInputError(LhlinkError):
    """A log or mocap file lacks what the analysis needs (LED sync events, estimates)."""


class ChoiceError(LhlinkError, ValueError):
    """A name that is no estimator or pulse processor, or none for the system asked for."""
