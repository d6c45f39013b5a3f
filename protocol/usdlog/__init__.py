"""The uSD-card deck's binary event log (format versions 1 and 2).

``load(path)`` / ``loads(data)`` give a :class:`UsdLog`; ``dump(log, path)`` /
``dumps(log)`` write it back in the firmware's exact format; :class:`LogWriter`
writes one as the deck does, record by record. See ``SPEC.md`` for the layout.
"""
from .decode import load, loads
from .encode import LogWriter, dump, dumps, encode_record
from .export import csv_tables, npz_bytes
from .log import Event, UsdLog
from .schema import (FIXED_FREQUENCY_ID, TIMESTAMP_DTYPES, TYPE_DTYPES, EventType,
                     Field, encode_header, parse_header)

__all__ = ["load", "loads", "dump", "dumps", "LogWriter", "UsdLog", "Event", "EventType",
           "Field", "csv_tables", "npz_bytes", "encode_record", "encode_header", "parse_header",
           "FIXED_FREQUENCY_ID", "TYPE_DTYPES", "TIMESTAMP_DTYPES"]
