"""The one root of lhlink's errors, and the protocol layer's own.

Every failure a user can act on raises a subclass of :class:`LhlinkError`, at
every layer: it lives here, in the leaf module that the protocol layer (which
imports nothing of lhlink) and everything above it may import. Its message
names what is wrong and where in one line, so the CLI catches the root alone,
prints it and exits without a traceback. Malformed input raises a
:class:`FormatError` naming the byte offset, line or key; a message that
quotes the input quotes an :func:`excerpt` of it, never a whole line. An
output file that is not written as asked (it exists, or is a symlink) raises
:class:`OutputError`.
"""

EXCERPT_CHARS = 60


class LhlinkError(Exception):
    """A failure the user can act on; its message names what and where, in one line."""


class FormatError(LhlinkError, ValueError):
    """A file or record does not follow its format (a ValueError too, as it was before the
    root existed: callers that caught ValueError still do)."""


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


class OutputError(LhlinkError, OSError):
    """An output file is not written as asked: it exists (and overwriting was not asked), or
    the name is a symlink or a folder (see ``output``); ``path`` is the file. An OSError too:
    where a write may fail for any reason of the disk's (the mock's storage), this is one."""

    def __init__(self, message: str, path=None):
        super().__init__(message)
        self.path = path


def excerpt(text, limit: int = EXCERPT_CHARS) -> str:
    """``text`` (or ``str(text)``) cut to ``limit`` characters, with ``...`` when cut: an error
    message quoting a 10 MB line (or value) would be the whole 10 MB."""
    text = text if isinstance(text, str) else str(text)
    return text if len(text) <= limit else text[:limit] + "..."
