"""Log variables from a connected Crazyflie: one sample, or a stream with the Crazyflie's clock."""
from __future__ import annotations

import threading

from cflib.crazyflie.log import LogConfig

from .link import Device, DeviceError



class Stream:
    """A started log block whose latest values and Crazyflie timestamp (ms) are kept."""

    def __init__(self, device: Device, names: list[str], period_ms: int = 100, name: str = "lhlink",
                 on_sample=None):
        self.device = device
        self.config = LogConfig(name, period_in_ms=period_ms)
        for n in names:
            group, short = n.split(".")
            # fetched as its own type: the TOC's C type names are LogConfig's type names
            self.config.add_variable(n, device.cf.log.toc.toc[group][short].ctype)
        self.values: dict[str, float] = {}
        self.t_ms = None
        self.on_sample = on_sample  # called with each sample's Crazyflie time (ms)
        self.updated = threading.Condition()
        self.config.data_received_cb.add_callback(self._received)

    def _received(self, timestamp, data, config):
        with self.updated:
            self.values = dict(data)
            self.t_ms = timestamp
            self.updated.notify_all()
        if self.on_sample:
            self.on_sample(timestamp)

    def __enter__(self) -> "Stream":
        self.device.cf.log.add_config(self.config)
        if not self.config.valid:
            raise DeviceError(f"{self.device.uri}: the Crazyflie refused the log block "
                              f"{', '.join(v.name for v in self.config.variables)}")
        self.config.start()
        self.next()
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.config.delete()
        except Exception:  # the link may be gone; nothing to clean up then
            pass

    def next(self, timeout_s: float | None = None) -> dict[str, float]:
        """Wait for the next sample."""
        timeout_s = self.device.timeout_s if timeout_s is None else timeout_s
        with self.updated:
            before = self.t_ms
            if not self.updated.wait_for(lambda: self.t_ms != before or self.device.lost.is_set(),
                                         timeout_s):
                raise DeviceError(f"{self.device.uri}: no log data within {timeout_s:g} s")
        self.device.check_link()
        return self.values

    def wait_until(self, t_ms: float, stop: threading.Event | None = None) -> bool:
        """Wait until the Crazyflie's clock reads ``t_ms``; False if ``stop`` was set first."""
        while self.t_ms < t_ms:
            if stop is not None and stop.is_set():
                return False
            self.next()
        return True


def sample(device: Device, names: list[str]) -> dict[str, float]:
    with Stream(device, names) as stream:
        return dict(stream.values)
