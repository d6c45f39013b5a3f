"""Writing output files: whole or not at all, never through a symlink, never over a file unasked.

Every file lhlink writes for its user (exports, figures, JSON, downloaded logs
and their ``.part``, a session's files, the mock's card and storage) goes
through here, so one rule holds everywhere:

- The data goes to a temporary file in the destination's folder, created
  with ``O_CREAT | O_EXCL | O_NOFOLLOW``, then moves into place: a reader sees
  the old file or the whole new one, never half of it.
- Without ``force`` a name that exists, or appears while the file is
  written (another run, the user), is refused: the file is placed with
  ``link(2)``, which fails rather than replace anything.
- With ``force`` an existing regular file is replaced by ``rename(2)``,
  which replaces the name itself: a symlink that appears at the last moment
  is replaced as a link, its target untouched.
- A symlink (dangling or not) at the destination is refused, ``force`` or
  not: following it would write outside the folder asked for, and replacing
  it would silently undo what whoever placed it set up.
- Names taken from inputs (a log's event names, a ``config.txt`` stem) become
  file names only through :func:`safe_names` or after :func:`is_safe_name`.

The folder a user names is theirs and is followed as named (it may be a
symlink to a disk elsewhere); what is checked is every file created in it.
On a filesystem without hard links (FAT, some network shares) a file
written without ``force`` is placed after one last look, by ``rename(2)``.
"""
from __future__ import annotations

import errno
import hashlib
import os
import re
import secrets
import stat
from pathlib import Path
from typing import BinaryIO, Iterable

from .errors import OutputError

_NEW = os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]")
MAX_NAME = 120  # characters of a name made from input: room for a suffix within NAME_MAX (255)
_NO_HARD_LINKS = {errno.EPERM, errno.EMLINK, errno.ENOSYS, errno.EXDEV,
                  getattr(errno, "ENOTSUP", errno.EPERM), getattr(errno, "EOPNOTSUPP", errno.EPERM)}


def check(path: str | os.PathLike, force: bool = False) -> Path:
    """Refuse ``path`` as a destination: a symlink or folder always, an existing file without
    ``force``. Commands call it before their work, so a refusal costs nothing; the write checks
    again."""
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return path
    if stat.S_ISLNK(st.st_mode):
        raise OutputError(f"{path} is a symlink; not writing through it (remove it or choose "
                          "another name)", path)
    if stat.S_ISDIR(st.st_mode):
        raise OutputError(f"{path} is a folder, not a file", path)
    if not force:
        raise OutputError(f"{path} exists; pass --force to overwrite it", path)
    return path


def write(path: str | os.PathLike, data: bytes | str, force: bool = False) -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` atomically, creating its folder; the rule is
    the module's."""
    path = check(path, force)
    if isinstance(data, str):
        data = data.encode("utf-8")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp, f = _temporary(path)
    try:
        with f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        place(tmp, path, force)
    except BaseException:
        _remove(tmp)
        raise
    return path


def create(path: str | os.PathLike) -> BinaryIO:
    """A new, empty file at ``path`` open for writing, for data that arrives piece by piece (a
    ``.part``, a card's log); refused when anything, a symlink included, is there."""
    path = Path(path)
    try:
        fd = os.open(path, _NEW | os.O_WRONLY, 0o666)
    except FileExistsError:
        check(path)  # says what is there
        raise OutputError(f"{path} exists; pass --force to overwrite it", path) from None
    return os.fdopen(fd, "wb")


def reopen(path: str | os.PathLike) -> BinaryIO:
    """An existing regular file at ``path`` open for reading and writing (to continue it),
    refused when it is a symlink."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDWR | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        if e.errno == errno.ELOOP:
            check(path)
        raise
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise OutputError(f"{path} is not a regular file", path)
    return os.fdopen(fd, "r+b")


def place(source: str | os.PathLike, path: str | os.PathLike, force: bool = False) -> Path:
    """Move the finished file ``source`` (in ``path``'s folder) to ``path``: without ``force``
    only if nothing is there, with it replacing a regular file; never through a symlink."""
    path = Path(path)
    if force:
        check(path, force=True)
        os.replace(source, path)  # rename(2) replaces the name, never a link's target
        return path
    try:
        os.link(source, path)
    except FileExistsError:
        check(path)
        raise OutputError(f"{path} exists; pass --force to overwrite it", path) from None
    except OSError as e:
        if e.errno not in _NO_HARD_LINKS:
            raise
        check(path)  # no hard links here: one last look, then rename
        os.replace(source, path)
        return path
    os.unlink(source)
    return path


def is_safe_name(name: str) -> bool:
    """Whether ``name`` can be a file name as it is: letters, digits, ``_.-``, not starting
    with a dot (no ``..``, no hidden file), no separator, at most :data:`MAX_NAME` long."""
    return (0 < len(name) <= MAX_NAME and not _UNSAFE.search(name)
            and not name.startswith("."))


def safe_names(names: Iterable[str]) -> dict[str, str]:
    """A file-name stem for each of ``names`` (taken from an input): a safe name stays as it is;
    any other is cleaned (other characters ``_``, leading dots dropped) and tagged with a hash
    of the original, so distinct names never share a file, even where case is not told apart."""
    out: dict[str, str] = {}
    taken: set[str] = set()
    for name in names:
        stem = name
        if not is_safe_name(name) or name.casefold() in taken:
            digest = hashlib.sha1(name.encode("utf-8", "surrogatepass")).hexdigest()[:8]
            clean = _UNSAFE.sub("_", name).lstrip(".")[:MAX_NAME - 9] or "_"
            stem = f"{clean}-{digest}"
            n = 1
            while stem.casefold() in taken:
                n += 1
                stem = f"{clean}-{digest}-{n}"
        taken.add(stem.casefold())
        out[name] = stem
    return out


def _temporary(path: Path) -> tuple[Path, BinaryIO]:
    for _ in range(100):
        tmp = path.with_name(f".{path.name[:MAX_NAME]}.{secrets.token_hex(4)}.tmp")
        try:
            return tmp, os.fdopen(os.open(tmp, _NEW | os.O_WRONLY, 0o666), "wb")
        except FileExistsError:
            continue
    raise OutputError(f"{path.parent}: no free temporary name beside {path.name}", path)


def _remove(path: Path) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass
