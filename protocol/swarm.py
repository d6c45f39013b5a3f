"""Swarm files: which Crazyflies fly together, their names and where each flies.

One Crazyflie per line, ``NAME URI [DX DY DZ]``: a name (its recording folder
within the session's), its cflib URI and, optionally, the offset in metres
by which its flight pattern is shifted from the common one (so that drones
flying the same pattern together keep apart). ``#`` starts a comment.

```
# name  uri                            offset [m]
cf1     radio://0/20/2M/E7E7E7E701     -0.75 0 0
cf2     radio://0/20/2M/E7E7E7E702     -0.25 0 0
```
"""
from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from .errors import FormatError, excerpt

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
FILE_NAME = "swarm.txt"  # in a swarm session's folder, beside one recording folder per member


class SwarmFileError(FormatError):
    """A swarm file that cannot be read, with the line that is wrong."""


@dataclass(frozen=True)
class Member:
    name: str
    uri: str
    offset: tuple = (0.0, 0.0, 0.0)  # metres, added to every set point of its flight


def row(n: int, spacing_m: float) -> list[tuple]:
    """Offsets of ``n`` Crazyflies in a row along x, ``spacing_m`` apart, centred on the origin."""
    return [((k - (n - 1) / 2) * spacing_m, 0.0, 0.0) for k in range(n)]


def loads(text: str, source: str = "swarm file") -> list[Member]:
    members = []
    for number, line in enumerate(text.splitlines(), 1):
        fields = line.split("#", 1)[0].split()
        if not fields:
            continue
        where = f"{source}:{number}"
        if len(fields) not in (2, 5):
            raise SwarmFileError(f"{where}: expected NAME URI [DX DY DZ], got {len(fields)} fields")
        name, uri = fields[:2]
        if not NAME.fullmatch(name):
            raise SwarmFileError(f"{where}: {excerpt(name)!r} is not a name "
                                 "(letters, digits, _ . -)")
        if "://" not in uri:
            raise SwarmFileError(f"{where}: {excerpt(uri)!r} is not a URI (radio://..., udp://...)")
        try:
            offset = tuple(float(v) for v in fields[2:]) or (0.0, 0.0, 0.0)
        except ValueError:
            raise SwarmFileError(f"{where}: the offset is not three numbers") from None
        if not all(math.isfinite(v) for v in offset):
            raise SwarmFileError(f"{where}: the offset is not finite")
        members.append(Member(name, uri, offset))
    check(members, source)
    return members


def check(members: list[Member], source: str = "swarm") -> None:
    if not members:
        raise SwarmFileError(f"{source}: no Crazyflie listed")
    for attribute in ("name", "uri"):
        counts = Counter(getattr(m, attribute) for m in members)
        repeated = sorted(v for v, count in counts.items() if count > 1)
        if repeated:
            raise SwarmFileError(f"{source}: {attribute} {excerpt(repeated[0])} listed twice")


def load(path: str | Path) -> list[Member]:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise SwarmFileError(f"{path}: not a text file (UTF-8)") from None
    except OSError as e:
        raise SwarmFileError(f"{path}: {e.strerror or e}") from None
    return loads(text, str(path))


def dumps(members: list[Member]) -> str:
    return "".join(f"{m.name} {m.uri} {' '.join(repr(float(v)) for v in m.offset)}\n"
                   for m in members)
