"""YAML files read as plain data, within bounds: the one way lhlink reads YAML.

A settings file is a few kilobytes (a system config of 16 stations is about 6 KB). Three
things in a hostile or broken one would cost far more than that, and are refused in one line:

- a file over :data:`MAX_BYTES` (a 100 MB YAML file takes gigabytes to parse);
- more than :data:`MAX_NODES` values once aliases are expanded: ``&a [x, x]``, ``&b [*a, *a]``
  and so on double at every line, so a 560-byte "billion laughs" is gigabytes to whoever walks
  the data; an alias inside what it names (a loop) is refused too;
- tags that build Python objects (``!!python/...``): only the safe loader is used.

Every function takes ``error``, the exception class to raise (a format's own
:class:`~lhlink.protocol.errors.FormatError`, or another
:class:`~lhlink.protocol.errors.LhlinkError`), called with one line naming the line of the
problem and, from :func:`load`, the file.
"""
from __future__ import annotations

import os

import yaml

from .errors import FormatError

MAX_BYTES = 256 * 1024
MAX_NODES = 50_000
try:
    from yaml import CSafeLoader as _SafeLoader  # libyaml, when PyYAML was built with it
except ImportError:  # pragma: no cover
    from yaml import SafeLoader as _SafeLoader  # type: ignore[assignment]


def load(path: str | os.PathLike, error: type[Exception] = FormatError):
    """The data of the YAML file at ``path`` (see :func:`loads`), its errors naming the file."""
    text = read_text(path, error)
    try:
        return loads(text, error)
    except error as e:
        raise error(f"{path}: {e}") from None


def read_text(path: str | os.PathLike, error: type[Exception] = FormatError) -> str:
    """A file's UTF-8 text, refused when it cannot be read, is larger than MAX_BYTES or is not
    UTF-8 (naming the line)."""
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_BYTES + 1)
    except OSError as e:
        raise error(f"cannot read {path}: {e.strerror or e}") from None
    if len(data) > MAX_BYTES:
        raise error(f"{path}: larger than {MAX_BYTES // 1024} KiB; not a settings file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[:e.start].count(b"\n") + 1
        raise error(f"{path}: line {line}: not UTF-8 text") from None


def loads(text: str, error: type[Exception] = FormatError):
    """The plain data (dicts, lists, strings, numbers) of a YAML text; None when it is empty."""
    if len(text) > MAX_BYTES:
        raise error(f"larger than {MAX_BYTES // 1024} KiB; not a settings file")
    loader = _Loader(text)
    try:
        return loader.get_single_data()
    except _TooLarge as e:
        raise error(f"line {e.line}: {e}") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark else ""
        raise error(f"{where}not valid YAML ({getattr(e, 'problem', None) or e})") from None
    except RecursionError:
        raise error("not valid YAML (nested too deeply)") from None
    finally:
        loader.dispose()


class _TooLarge(Exception):
    def __init__(self, message: str, node):
        super().__init__(message)
        self.line = node.start_mark.line + 1


class _Loader(_SafeLoader):
    """The safe loader, counting a document's values, aliases expanded, before building it."""

    def construct_document(self, node):
        _check_expanded_size(node)
        return super().construct_document(node)


def _children(node) -> list:
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return node.value if isinstance(node, yaml.SequenceNode) else []


def _check_expanded_size(root) -> None:
    """Raise _TooLarge when the node graph, every alias expanded, holds more than MAX_NODES
    nodes or an alias inside the node it names. Each node is visited once (its expanded size
    kept), so the check itself costs no more than the file."""
    sizes: dict[int, int] = {}
    open_nodes: set[int] = set()  # started, not finished: the path from the root
    stack = [(root, False)]
    while stack:
        node, finished = stack.pop()
        key = id(node)
        if finished:
            open_nodes.discard(key)
            sizes[key] = 1 + sum(sizes[id(child)] for child in _children(node))
            if sizes[key] > MAX_NODES:
                raise _TooLarge(f"more than {MAX_NODES} values with aliases expanded", node)
        elif key in open_nodes:
            raise _TooLarge("an alias inside the node it names", node)
        elif key not in sizes:
            open_nodes.add(key)
            stack.append((node, True))
            stack.extend((child, False) for child in _children(node))
