"""cflib's own system tests (``sys_test/`` of a clone in ``$CFLIB_REPO``) against mocks.

``swarm_test_rig`` expects ten Crazyflies at fixed radio addresses; here its
``RigSupport`` gets the URIs of ten mocks instead (its only change: the
addresses). The rig's Crazyflies are bare, so the mocks carry no decks; each runs in its
own process.
``single_cf_grounded`` reads ``CFLIB_URI``; its tests that hard-code
``usb://`` are left out, and ``test_bootloader``, which reopens the link on a
``radio://`` address, runs once the virtual Crazyradio exists. The tests' own timing checks are cflib's.
Both suites run against every firmware build the mock runs (``protocol.firmware.BUILDS``).
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from contextlib import contextmanager

import pytest

from support import CFLIB_REPO, build_scene
from lhlink.mock.server import MockServer
from lhlink.protocol.firmware import BUILDS

pytestmark = pytest.mark.cflib

RIG_SIZE = 10
POINT_THE_RIG = """
import os, sys, unittest
from sys_test.swarm_test_rig import rig_support
uris = os.environ["LHLINK_RIG_URIS"].split()
original = rig_support.RigSupport.__init__
def __init__(self):
    original(self)
    self.all_uris = uris
rig_support.RigSupport.__init__ = __init__
unittest.main(module=None, argv=["rig", "discover", "-s", "sys_test/swarm_test_rig", "-t", ".", "-v"])
"""


@contextmanager
def mock_processes(tmp_path, count: int, build: str):
    """``count`` bare mocks of ``build``, each its own ``lhlink mock`` process (as many
    Crazyflies are many computers: the rig's timing checks then measure the mocks, not one
    interpreter's lock)."""
    procs = []
    try:
        for k in range(count):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "lhlink.cli.main", "mock", "--port", "0", "--decks", "none",
                 "--firmware", build, "--card", str(tmp_path / f"card{k}")],
                stdout=subprocess.PIPE, text=True))
        uris = [re.search(r"udp://\S+", p.stdout.readline()).group(0) for p in procs]
        yield uris
    finally:
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            p.wait(timeout=30)


def run(args, cwd, env, timeout):
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize("build", BUILDS)
def test_swarm_test_rig_passes_against_ten_mocks(tmp_path, build):
    with mock_processes(tmp_path, RIG_SIZE, build) as uris:
        env = dict(os.environ, LHLINK_RIG_URIS=" ".join(uris))
        result = run(["-c", POINT_THE_RIG], CFLIB_REPO, env, timeout=1500)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stderr.splitlines()[-1] == "OK"


@pytest.mark.parametrize("module", ["test_power_switch"])  # test_bootloader opens radio://: issue 12
@pytest.mark.parametrize("build", BUILDS)
def test_single_cf_grounded_passes_against_a_mock(tmp_path, build, module):
    with MockServer(scene=build_scene(build), port=0, card=tmp_path / "card") as mock:
        env = dict(os.environ, CFLIB_URI=mock.uri)
        result = run(["-m", "unittest", "-v", module], CFLIB_REPO / "sys_test" / "single_cf_grounded",
                     env, timeout=120)
        power = mock.cf.power
    assert result.returncode == 0, result.stderr[-3000:]
    assert power == "on"
