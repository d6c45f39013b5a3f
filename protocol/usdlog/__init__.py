"""The uSD-card deck's binary event log (format versions 1 and 2).

``decode(path_or_bytes)`` gives a :class:`UsdLog`; ``encode(log)`` writes it
back in the firmware's exact format. See ``protocol/SPEC.md`` for the layout.
"""
from .decode import decode
from .encode import LogWriter, encode, encode_record
from .log import Event, UsdLog
from .schema import (FIXED_FREQUENCY_ID, TIMESTAMP_DTYPES, TYPE_DTYPES, EventType,
                     Field, encode_header, parse_header)

__all__ = ["decode", "encode", "encode_record", "encode_header", "parse_header",
           "LogWriter", "UsdLog", "Event", "EventType", "Field",
           "FIXED_FREQUENCY_ID", "TYPE_DTYPES", "TIMESTAMP_DTYPES"]
