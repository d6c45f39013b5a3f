"""A wrong geometry uploaded mid-flight through cflib: the EKF diverges, its supervisor resets
it, and the mock goes on serving cflib, as a real Crazyflie does.

Once such an upload drove the mock's EKF to NaN, ``arm_math`` raised and the server thread
ended. The filter's supervisor (``kalman_supervisor.c``: a state out of bounds resets the
filter, ``estimator_kalman.c`` telling it on the console) and the mock's guarded steps keep
it answering.
"""
from __future__ import annotations

import threading

import numpy as np
import pytest
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.mem import LighthouseBsGeometry
from cflib.crazyflie.syncLogger import SyncLogger
from cflib.localization.lighthouse_config_manager import LighthouseConfigWriter

from support import connected, set_param

pytestmark = pytest.mark.cflib

RESET_LINE = "State out of bounds, resetting"
SHIFT_M = 30.0  # the uploaded stations stand this far off along x: every sweep disagrees


class Console:
    """The Crazyflie's console as cflib hears it, and an event for a line to wait for."""

    def __init__(self, cf, wanted: str):
        self.text, self.wanted, self.seen = "", wanted, threading.Event()
        cf.console.receivedChar.add_callback(self._heard)

    def _heard(self, text: str) -> None:
        self.text += text
        if self.wanted in self.text:
            self.seen.set()


def _wait_until(mock, condition, simulated_s: float) -> bool:
    """Whether ``condition(cf)`` comes true before ``simulated_s`` more of the mock's time pass
    (or its server stops)."""
    with mock.lock:
        end = mock.cf.t + simulated_s
    pause = threading.Event()
    while all(t.is_alive() for t in mock._threads):
        with mock.lock:
            if condition(mock.cf):
                return True
            if mock.cf.t > end:
                return False
        pause.wait(0.02)  # let the simulation run
    return False


def test_a_wrong_geometry_mid_flight_resets_the_ekf_and_the_mock_keeps_serving(tmp_path):
    with connected(tmp_path, speed=2.0) as (mock, scf):
        cf = scf.cf
        console = Console(cf, RESET_LINE)
        assert cf.param.get_value("lighthouse.method") == "1"  # the firmware's default: the EKF
        cf.high_level_commander.takeoff(0.5, 1.0)
        assert _wait_until(mock, lambda sim: sim.pose(sim.t)[2] > 0.3, 10.0), "never took off"

        wrong = {}
        for sid, geo in mock.scene.system.geometries.items():
            g = LighthouseBsGeometry()
            g.origin = (np.asarray(geo.origin, float) + [SHIFT_M, 0.0, 0.0]).tolist()
            g.rotation_matrix = np.asarray(geo.rotation, float).reshape(3, 3).tolist()
            g.valid = True
            wrong[sid] = g
        assert RESET_LINE not in console.text  # flying on the right stations: no reset yet
        stored, result = threading.Event(), {}
        writer = LighthouseConfigWriter(cf, nr_of_base_stations=max(wrong) + 1)
        writer.write_and_store_config(lambda ok: (result.setdefault("ok", ok), stored.set()),
                                      geos=wrong)
        assert stored.wait(30) and result["ok"]
        assert console.seen.wait(60), f"no reset; console: {console.text[-300:]!r}"

        with mock.lock:
            estimate = mock.cf.estimate.copy()
            threads = [t.is_alive() for t in mock._threads]
        assert np.all(np.isfinite(estimate)) and all(threads)
        # and cflib is still served: parameters and log data answer
        assert set_param(cf, "activeMarker.front", 42) == "42"
        assert cf.param.get_value("usd.canLog") == "1"
        config = LogConfig("after", period_in_ms=20)
        for axis in "xyz":
            config.add_variable(f"stateEstimate.{axis}", "float")
        with SyncLogger(scf, config) as logger:
            _, data, _ = next(iter(logger))
        assert all(np.isfinite(data[f"stateEstimate.{axis}"]) for axis in "xyz")
        assert not mock.health.failed_steps, mock.health.failed_steps  # nothing had to be skipped
