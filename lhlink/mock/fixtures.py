"""pytest fixtures for testing cflib code against the mock over a virtual Crazyradio.

Load them with ``pytest_plugins = ["lhlink.mock.fixtures"]`` in a ``conftest.py``.
``virtual_crazyradio`` installs one dongle in the test's own process (cflib's
``radio://0/...`` finds it) in an air folder of the test's own, so nothing
else on the machine hears it; ``radio_mock`` adds a mock Crazyflie listening
on ``radio://0/80/2M/E7E7E7E7E7``. The interpreter's thread switch interval is
shortened meanwhile: the dongle, cflib and the mock share one interpreter,
and a radio round trip is shorter than the default 5 ms switch.
"""
from __future__ import annotations

import pytest

from ..radio import air
from ..radio.install import _forget_cflib_radios, install, uninstall
from .server import MockServer

DEFAULT_RADIO = air.RadioAddress.parse("80/2M/E7E7E7E7E7")


@pytest.fixture
def virtual_crazyradio(tmp_path_factory, monkeypatch):
    monkeypatch.setenv(air.AIR_ENV, str(tmp_path_factory.mktemp("air")))
    _forget_cflib_radios()
    backend = install(1, seed=0)  # shortens the interpreter's thread switch meanwhile
    yield backend
    uninstall()


@pytest.fixture
def radio_mock(virtual_crazyradio, tmp_path):
    with MockServer(port=0, card=tmp_path / "card", radio=DEFAULT_RADIO) as mock:
        yield mock
