"""Putting virtual Crazyradios (and the mocks' serial ports) where cflib looks, here or in a child.

cflib asks ``libusb_package.get_libusb1_backend()`` for the backend it hands
to ``usb.core.find``; :func:`install` replaces that function with one that
returns a :class:`~.crazyradio.VirtualBackend` (virtual dongles first, then
the real USB devices, so a real Crazyradio still works beside them), and
pyserial's ``comports()`` with one that adds the mocks' virtual serial ports
(:mod:`lhlink.radio.uart`). A
process gets it at start from the environment: ``LHLINK_VIRTUAL_RADIO=N``
(N dongles) and the folder of :data:`SITE` on ``PYTHONPATH``, whose
``sitecustomize`` installs it lazily (lhlink is imported only when cflib
first looks for a dongle). ``lhlink mock --radio ... -- COMMAND`` sets both
for its COMMAND; anyone can set them, or call :func:`install` themselves.
"""
from __future__ import annotations

import os
from pathlib import Path

from . import air

COUNT_ENV = "LHLINK_VIRTUAL_RADIO"
SEED_ENV = "LHLINK_AIR_SEED"
SITE = Path(__file__).resolve().parent / "site"
"""The folder to put on ``PYTHONPATH``: its ``sitecustomize`` installs the dongles at start."""

_installed: dict = {}


def install(count: int = 1, seed: int | None = None):
    """Present ``count`` virtual dongles to cflib in this process; returns the backend."""
    import libusb_package

    from .crazyradio import VirtualBackend

    if "backend" in _installed:
        return _installed["backend"]
    real_finder = libusb_package.get_libusb1_backend
    try:
        real = real_finder()
    except Exception:  # no libusb on this machine: the virtual dongles alone
        real = None
    backend = VirtualBackend(count, real, seed)
    _installed.update(backend=backend, real_finder=real_finder)
    air.shorten_thread_switch(True)  # the dongles' threads answer cflib within a round trip
    libusb_package.get_libusb1_backend = lambda *args, **kwargs: backend
    _list_virtual_serial_ports()
    return backend


def _list_virtual_serial_ports() -> None:
    """pyserial's ``comports()`` (which cflib's serial driver asks) lists the mocks' ports too."""
    try:
        import serial.tools.list_ports as list_ports
        from serial.tools.list_ports_common import ListPortInfo
    except ImportError:
        return
    from .uart import listed_ports

    real = list_ports.comports

    def comports(*args, **kwargs):
        ports = list(real(*args, **kwargs))
        for name, device in listed_ports():
            info = ListPortInfo(device, skip_link_detection=True)
            info.name, info.description = name, "lhlink mock Crazyflie UART (CPX)"
            ports.append(info)
        return ports

    _installed["real_comports"] = real
    list_ports.comports = comports


def uninstall() -> None:
    """Give cflib the real backend again (the pytest fixture's teardown)."""
    import libusb_package

    if "backend" not in _installed:
        return
    backend = _installed.pop("backend")
    libusb_package.get_libusb1_backend = _installed.pop("real_finder")
    if "real_comports" in _installed:
        import serial.tools.list_ports as list_ports
        list_ports.comports = _installed.pop("real_comports")
    _forget_cflib_radios()
    for device in backend.devices:
        device.firmware.close()
    air.shorten_thread_switch(False)


def _forget_cflib_radios() -> None:
    """cflib keeps one shared radio thread per dongle index for the process's life; drop them so
    the next link opens whatever dongle the backend presents then (not while cflib opens one)."""
    try:
        from cflib.crtp.radiodriver import RadioManager
    except ImportError:
        return
    with RadioManager._lock:
        RadioManager._radios = []


def environment(count: int = 1, seed: int | None = None) -> dict:
    """The variables that give a child process ``count`` virtual dongles."""
    path = os.pathsep.join(p for p in (str(SITE), os.environ.get("PYTHONPATH", "")) if p)
    env = {COUNT_ENV: str(count), "PYTHONPATH": path}
    if seed is not None:
        env[SEED_ENV] = str(seed)
    return env


def install_from_environment() -> None:
    """What the ``sitecustomize`` hook calls when cflib first asks for the USB backend."""
    count = int(os.environ.get(COUNT_ENV) or 0)
    if count > 0:
        seed = os.environ.get(SEED_ENV)
        install(count, int(seed) if seed else None)
