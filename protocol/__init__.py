"""The protocol shelf: pure codecs for the formats a Crazyflie speaks; no I/O beyond bytes and
paths, no cflib, nothing else of lhlink. Installed as ``lhlink.protocol``.

Every format has the same verbs: ``loads(data)`` / ``dumps(obj)`` for bytes or
text, ``load(path)`` / ``dump(obj, path)`` for files.

- `usdlog`: the uSD-card deck's binary event log (and :class:`usdlog.LogWriter`);
- `usdconfig`: the uSD-card deck's ``config.txt``;
- `lighthouse_mem`: Lighthouse geometry and calibration memory records;
- `system_config`: cfclient's ``system-config.yaml``;
- `mocap`: the dataset's ``mocapNN.npy`` motion capture;
- `tum`: TUM trajectories, as evo reads them;
- `crtp`: CRTP packets, ports and commands, and a capture file of them;
- `angle_stream`: the Lighthouse sweep-angle streams on the localization port;
- `safe_yaml`: how every YAML file is read: plain data, within size and alias bounds;
- `events`, `firmware`, `recording`: the firmware's event triggers, its parameter
  values and table of contents, and how a recording folder names its files;
- `output`: how every file is written (atomically, never through a symlink, never over a
  file unasked): the ``dump`` verbs here and every writer in lhlink use it.

Malformed input raises a :class:`FormatError`, under the one root of lhlink's errors,
:class:`LhlinkError` (both in `errors`). Byte layouts are collected in ``SPEC.md`` beside
this file.
"""
from .errors import (ConfigFormatError, FormatError, LhlinkError, LighthouseMemError,
                     LogFieldError, LogFormatError, OutputError, SystemConfigError)

__all__ = ["LhlinkError", "FormatError", "LogFormatError", "LogFieldError", "ConfigFormatError",
           "SystemConfigError", "LighthouseMemError", "OutputError", "usdlog", "usdconfig",
           "lighthouse_mem", "system_config", "mocap", "tum", "crtp", "events", "firmware",
           "recording", "output", "safe_yaml", "angle_stream"]
