"""Pure codecs for the formats a Crazyflie speaks: no I/O beyond bytes and paths, no cflib.

- :mod:`protocol.usdlog`: the uSD-card deck's binary event log.
- :mod:`protocol.usdconfig`: the uSD-card deck's ``config.txt``.
- :mod:`protocol.lighthouse_mem`: Lighthouse geometry/calibration memory records.
- :mod:`protocol.system_config`: cfclient's ``system-config.yaml``.

Byte layouts are collected in ``protocol/SPEC.md``.
"""
from .errors import (ConfigFormatError, FormatError, LighthouseMemError,
                     LogFormatError, SystemConfigError)

__all__ = ["FormatError", "LogFormatError", "ConfigFormatError",
           "SystemConfigError", "LighthouseMemError"]
