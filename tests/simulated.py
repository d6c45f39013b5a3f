"""Recording folders made by the simulated Crazyflie, offline: analysable without the dataset."""
from __future__ import annotations

import shutil
from pathlib import Path

from lhlink.mock.crazyflie import SimCrazyflie
from lhlink.mock.scene import DEFAULT_SCENE, Scene
from lhlink.protocol import system_config, usdlog

LED_MARGIN_S = 0.5
"""The log runs this long before the LEDs go on and after they go off, as in the dataset."""


def record(folder: Path, scene: Scene, seconds: float, method: int = 0,
           config: str | None = None) -> SimCrazyflie:
    """``folder`` as the room leaves it: ``log00`` with the LEDs lit for ``seconds``, the motion
    capture's ``mocap00.npy`` and the scene's stations as ``system-config.yaml``. ``method`` is
    ``lighthouse.method`` (0 crossing beam, 1 EKF); ``config`` the card's ``config.txt`` text
    (default: the packaged scene's)."""
    folder.mkdir(parents=True)
    if config is None:
        shutil.copy(DEFAULT_SCENE.parent / "config.txt", folder)
    else:
        (folder / "config.txt").write_text(config)
    system_config.dump(scene.system, folder / "system-config.yaml")
    cf = SimCrazyflie(scene, folder)
    cf.set_param("lighthouse.method", method)
    cf.set_param("activeMarker.mode", 0)
    cf.usd.set_logging(1, cf.cf_us(0))
    cf.advance(cf.t + LED_MARGIN_S)
    cf.set_param("activeMarker.mode", 1)
    cf.advance(cf.t + seconds)
    cf.set_param("activeMarker.mode", 0)
    cf.advance(cf.t + LED_MARGIN_S)
    cf.usd.set_logging(0, cf.cf_us(cf.t))
    (folder / "config.txt").unlink()  # the card's, not the recording's
    return cf


def last_log(cf: SimCrazyflie) -> usdlog.UsdLog:
    return usdlog.loads(cf.usd.last_closed)
