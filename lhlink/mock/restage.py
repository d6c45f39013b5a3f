"""A recording re-staged in the mock and recorded without a link: what the real log's
Crazyflie would have logged in the simulated room, so the mock's deck can be compared with the
real one (``bench/mock_fidelity.py``, the frame-level tests)."""
from __future__ import annotations

from pathlib import Path

from lhlink.protocol import output, usdlog
from lhlink.protocol.system_config import SystemConfig

from ..estimate.registry import LH2_FIRMWARE, PulseProcessorSpec
from .crazyflie import SimCrazyflie
from .scene import SCENES, Scene, standing


def record_standing(system: SystemConfig, position, yaw_deg: float, seconds: float, card: Path,
                    pulse_processor: PulseProcessorSpec = LH2_FIRMWARE,
                    seed: int = 1) -> usdlog.UsdLog:
    """``seconds`` of crossing-beam logging by a Crazyflie standing at ``position``, turned
    ``yaw_deg``, in the room ``system``, onto a fresh ``card`` folder (the packaged config.txt)."""
    return record(standing(system, position, yaw_deg, pulse_processor, seed), seconds, card)


def record(scene: Scene, seconds: float, card: Path, config: str | None = None) -> usdlog.UsdLog:
    """``seconds`` of crossing-beam logging in ``scene``, onto a fresh ``card`` folder holding
    ``config`` (the text of a config.txt; default the packaged one: the dataset's crossing-beam
    events, without the raw frames, in a 4096-byte ring)."""
    card = Path(card)
    card.mkdir(parents=True)
    output.write(card / "config.txt", config or (SCENES / "config.txt").read_text())
    cf = SimCrazyflie(scene, card)
    cf.set_param("lighthouse.method", 0)
    cf.usd.set_logging(1, cf.cf_us(cf.t))
    cf.advance(cf.t + seconds)
    cf.usd.set_logging(0, cf.cf_us(cf.t))
    return usdlog.loads(cf.usd.last_closed)
