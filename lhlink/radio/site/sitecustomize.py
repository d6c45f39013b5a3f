"""lhlink's virtual Crazyradio hook: with ``LHLINK_VIRTUAL_RADIO=N`` in the environment, cflib finds
N virtual dongles and the mocks' virtual serial ports (``lhlink.radio.install``). Nothing of
lhlink is imported until cflib asks for its USB backend or the serial ports, so Python starts
about as fast as without it. Any ``sitecustomize`` this one shadows on
``sys.path`` runs afterwards, unchanged.
"""
import os
import sys


def _lhlink_virtual_radio():
    if not os.environ.get("LHLINK_VIRTUAL_RADIO"):
        return
    try:
        import libusb_package
    except ImportError:
        return
    try:
        import serial.tools.list_ports as list_ports
    except ImportError:
        list_ports = None
    real_backend = libusb_package.get_libusb1_backend
    real_comports = list_ports.comports if list_ports else None
    installed = []

    def install_once():
        if not installed:
            installed.append(True)
            libusb_package.get_libusb1_backend = real_backend  # install() wraps the real ones
            if list_ports:
                list_ports.comports = real_comports
            from lhlink.radio.install import install_from_environment
            install_from_environment()

    def get_libusb1_backend(*args, **kwargs):
        install_once()
        return libusb_package.get_libusb1_backend(*args, **kwargs)

    def comports(*args, **kwargs):
        install_once()
        return list_ports.comports(*args, **kwargs)

    libusb_package.get_libusb1_backend = get_libusb1_backend
    if list_ports:
        list_ports.comports = comports


def _the_shadowed_sitecustomize():
    here = os.path.dirname(os.path.abspath(__file__))
    for entry in sys.path:
        folder = os.path.abspath(entry or os.curdir)
        candidate = os.path.join(folder, "sitecustomize.py")
        if folder != here and os.path.isfile(candidate):
            with open(candidate, encoding="utf-8") as f:
                code = compile(f.read(), candidate, "exec")
            exec(code, {"__name__": "sitecustomize", "__file__": candidate})
            return


_lhlink_virtual_radio()
_the_shadowed_sitecustomize()
