"""A swarm in one room: several simulated Crazyflies under the same base stations.

The Crazyflies start in a row along the room's x axis, a spacing apart and
centred on the scene's start (so a session flying the same pattern on every
one, each shifted by its own offset, never brings two together). The k-th
listens at the k-th
next radio address on the channel and at the k-th next UDP port, logs to a
card of its own (``CARD/cfK``) and draws its own noise (seed ``seed + k``).
All share one simulated clock and one motion-capture system (its frame and
clock; a recording per body, as a multi-body export gives), and each
Lighthouse deck is shadowed by the other bodies: a sensor whose ray to a
station passes within a body's radius of another Crazyflie misses that
station's sweeps. One thread serves them all (:class:`~.server.MockGroup`).
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from lhlink.protocol.swarm import row

from ..radio import air
from .scene import DEFAULT_SCENE, Scene, load
from .server import BASE_PORT, MockGroup, MockServer

SPACING_M = 0.5


class Swarm(MockGroup):
    """``n`` mock Crazyflies in one room, served by one thread; a context manager, as a group."""

    def __init__(self, n: int, scene: Scene | None = None, card: Path | str | None = None,
                 port: int = BASE_PORT, radio: air.RadioAddress | None = None,
                 spacing_m: float = SPACING_M, **server_options):
        if n < 1:
            raise ValueError(f"a swarm of {n}: at least one Crazyflie")
        scene = scene or load(DEFAULT_SCENE)
        self._tmp = tempfile.TemporaryDirectory(prefix="lhlink-swarm-") if card is None else None
        cards = Path(card if card is not None else self._tmp.name)
        self.offsets = [np.array(offset) for offset in row(n, spacing_m)]
        servers = [MockServer(scene.moved(offset, scene.seed + k), cards / f"cf{k}",
                              port + k if port else 0,
                              radio=radio.with_address_offset(k) if radio else None,
                              **server_options)
                   for k, offset in enumerate(self.offsets)]
        super().__init__(servers)
        for server in servers:
            server.cf.lighthouse.others = self._others_of(server)

    def _others_of(self, server: MockServer):
        others = [s.cf for s in self.servers if s is not server]
        return lambda: [cf.body.position(cf.t) for cf in others]

    def __exit__(self, *exc) -> None:
        super().__exit__(*exc)
        if self._tmp:
            self._tmp.cleanup()
