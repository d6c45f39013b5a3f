"""Shared helpers for tests that talk to the mock through real cflib."""
from __future__ import annotations

import threading
from contextlib import contextmanager

import cflib.crtp
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

from lhlink.mock.server import LinkSettings, MockServer

cflib.crtp.init_drivers()


class ManualClock:
    """A wall clock the test moves itself (``MockServer(clock=...)``): nothing waits on real time."""

    def __init__(self, t: float = 0.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


@contextmanager
def connected(tmp_path, speed: float = 1.0, link: LinkSettings | None = None, **kwargs):
    with MockServer(port=0, card=tmp_path / "card", speed=speed, link=link, **kwargs) as mock:
        cf = Crazyflie(rw_cache=str(tmp_path / "cache"))
        with SyncCrazyflie(mock.uri, cf=cf) as scf:
            yield mock, scf


def read_memory(cf, mem, timeout: float = 30.0) -> bytes | None:
    """Read a whole memory through cflib's generic memory interface."""
    done = threading.Event()
    result = {}

    def ok(m, addr, data):
        if m.id == mem.id:
            result["data"] = bytes(data)
            done.set()

    def failed(m, addr, data):
        if m.id == mem.id:
            done.set()

    cf.mem.mem_read_cb.add_callback(ok)
    cf.mem.mem_read_failed_cb.add_callback(failed)
    cf.mem.read(mem, 0, mem.size)
    done.wait(timeout)
    cf.mem.mem_read_cb.remove_callback(ok)
    cf.mem.mem_read_failed_cb.remove_callback(failed)
    return result.get("data")


def refresh_memories(cf, timeout: float = 10.0):
    done = threading.Event()
    cf.mem.refresh(done.set)
    assert done.wait(timeout), "memory refresh did not finish"


def set_param(cf, name: str, value, timeout: float = 10.0) -> str:
    """Set a parameter and wait until the Crazyflie's answer updates cflib's cached value."""
    group, short = name.split(".")
    done = threading.Event()
    seen = {}

    def updated(full_name, new_value):
        seen["value"] = new_value
        done.set()

    cf.param.add_update_callback(group=group, name=short, cb=updated)
    cf.param.set_value(name, value)
    assert done.wait(timeout), f"no answer to setting {name}"
    cf.param.remove_update_callback(group=group, name=short, cb=updated)
    return seen["value"]
