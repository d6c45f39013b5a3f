"""The protocol layer's own errors.

Every malformed input raises a subclass of :class:`FormatError` whose message
names what is wrong and where (a byte offset, a line, a key), so the CLI can
print one line and exit without a traceback. An output file that is not
written as asked (it exists, or is a symlink) raises :class:`OutputError`.
"""


class FormatError(ValueError):
    """Base class: a file or record does not follow its format."""


class LogFormatError(FormatError):
    """A uSD-card log is malformed; ``offset`` is the byte where it went wrong."""

    def __init__(self, message: str, offset: int):
        super().__init__(f"{message} at byte {offset}")
        self.offset = offset


class LogFieldError(FormatError):
    """A log's event lacks a field a reader needs: its header declared the event without it."""

    def __init__(self, event: str, field: str):
        super().__init__(f"its {event} events have no {field!r} field")
        self.event = event
        self.field = field


class ConfigFormatError(FormatError):
    """A uSD-deck ``config.txt`` is malformed; ``line`` is 1-based, ``source`` the file if known."""

    def __init__(self, message: str, line: int, source: str = ""):
        super().__init__(f"{source}: line {line}: {message}" if source else f"line {line}: {message}")
        self.line = line
        self.reason = message
        self.source = source


class SystemConfigError(FormatError):
    """A ``system-config.yaml`` is malformed; ``key`` is the path to the bad value."""

    def __init__(self, message: str, key: str = ""):
        super().__init__(f"{key}: {message}" if key else message)
        self.key = key


class LighthouseMemError(FormatError):
    """A Lighthouse memory record has the wrong size or an address is out of range."""


class OutputError(OSError):
    """An output file is not written as asked: it exists (and overwriting was not asked), or
    the name is a symlink or a folder (see ``output``); ``path`` is the file."""

    def __init__(self, message: str, path=None):
        super().__init__(message)
        self.path = path
