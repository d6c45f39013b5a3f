"""A room set up from scratch against a mock: its geometry estimated, uploaded, and judged.

What ``lhlink demo`` does before it records: the Crazyflie forgets where the
stations are, the mock's hand carries it through cfclient's geometry wizard
(``geometry estimate``), the estimate is uploaded, and how far it is from the
scene's true stations is told. One call: :func:`start_from_unknown_room`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lhlink.protocol import system_config
from lhlink.protocol.system_config import SystemConfig

from ..device import base_stations, geometry_estimate
from ..device.link import connect
from ..estimate.system import geometry_errors


@dataclass
class RoomSetUp:
    """The room as the estimate has it: the file written, the estimate, and per station its
    distance (m) and rotation (degrees) from the scene's truth."""

    path: Path
    estimate: geometry_estimate.Estimate
    config: SystemConfig
    errors: dict[int, tuple[float, float]]

    def lines(self) -> list[str]:
        worst = max(self.errors.values(), default=(0.0, 0.0))
        lines = [self.estimate.residuals.line(),
                 f"{self.path}: LH{self.config.system_type}, stations {self.config.stations}, "
                 "uploaded"]
        lines += [f"  station {sid}: {d * 1000:.1f} mm and {a:.2f} deg from the scene's"
                  for sid, (d, a) in self.errors.items()]
        lines.append(f"the estimate is within {worst[0] * 1000:.1f} mm and {worst[1]:.2f} deg of "
                     "the scene's stations")
        return lines


def start_from_unknown_room(uri: str, hand, truth: SystemConfig, path: Path,
                            force: bool = False, say=print, space: int = geometry_estimate.SPACE_SAMPLES,
                            **link) -> RoomSetUp:
    """Against the mock at ``uri``: forget its geometry, estimate it with ``hand`` (the
    ``MockServer`` in-process, or a :class:`lhlink.device.hand.HandClient`) moving the
    Crazyflie, write the estimate to ``path`` (a system-config.yaml; not over a file unless
    ``force``), upload it, and compare it with ``truth`` (the scene's ``system``). ``say`` hears
    each measurement; ``link`` goes to :func:`lhlink.device.link.connect` (timeouts)."""
    from lhlink.protocol import output
    output.check(path, force)
    start = hand.where()
    with connect(uri, **link) as device:
        forgotten = base_stations.forget_geometries(device)
        say(f"the Crazyflie forgot the geometry of stations {forgotten}: an unknown room")
        try:
            estimate, config = geometry_estimate.estimate(device, hand=hand, space=space, say=say)
        finally:  # back where it stood, and let go: what comes next flies it
            hand.place(start.position, start.yaw_deg)
            hand.put_down()
        system_config.dump(config, path, force)
        base_stations.upload(device, config)
    return RoomSetUp(Path(path), estimate, config, geometry_errors(config, truth))
