"""A virtual Crazyradio PA: the dongle's firmware, and the pyusb backend that presents it.

cflib's ``cflib.drivers.crazyradio`` finds dongles with ``usb.core.find``
(vendor 0x1915, product 0x7777) on the backend ``libusb_package`` gives it,
reads the serial-number string, sets configuration 1, reads the firmware
version from ``bcdDevice``, configures the radio with vendor requests
(channel, address, data rate, power, ARC, ARD, ACK enable, continuous
carrier), and per packet writes the payload to bulk endpoint 0x01 and reads
up to 64 bytes from 0x81: a status byte (bit 0 ACK, bit 1 power detector,
bits 4-7 retries) then the ACK payload. This module answers all of it as
crazyradio-firmware's ``legacyRun`` does, sending each attempt through the
air (:mod:`.air`); with ACKs disabled the packet is sent once and nothing
comes back on 0x81, as on the dongle. Attempts complete on a clock of one
round trip (USB moves transfers in fixed frames), so the dongle carries at
most one attempt per round trip, and exactly that many while cflib polls.

:class:`VirtualBackend` presents one or more such dongles and, in front of a
real libusb backend when there is one, every real USB device as well.
"""
from __future__ import annotations

import array
import math
import random
import socket
import threading
import time
from dataclasses import dataclass, field

import usb.backend
import usb.core

from . import air

VID, PID = 0x1915, 0x7777
BCD_DEVICE = 0x0053  # firmware 0.53, the Crazyradio PA's last
SET_RADIO_CHANNEL, SET_RADIO_ADDRESS, SET_DATA_RATE, SET_RADIO_POWER = 0x01, 0x02, 0x03, 0x04
SET_RADIO_ARD, SET_RADIO_ARC, ACK_ENABLE, SET_CONT_CARRIER = 0x05, 0x06, 0x10, 0x20
GET_DESCRIPTOR, SET_CONFIGURATION, GET_CONFIGURATION = 0x06, 0x09, 0x08
DESC_STRING = 0x03
STRINGS = {1: "Bitcraze AB", 2: "Crazyradio PA USB Dongle"}
ANSWER_WAIT_S = 0.05
"""How long an attempt waits for a mock's radio chip to answer before counting it unheard (the
chip answers at once; this only covers a busy machine's scheduling)."""
REFRESH_S = 0.5  # how often a dongle rereads who is listening in the air


def serial_of(index: int) -> str:
    """The k-th virtual dongle's serial number: ten hex digits, as cflib expects of a real one."""
    return f"1CEC0DE0{index:02X}"


@dataclass
class Radio:
    """The dongle's radio settings, as its vendor requests leave them (firmware defaults)."""

    channel: int = 2
    datarate: int = air.DATARATES["2M"]
    address: bytes = b"\xe7" * 5
    arc: int = 3
    ack_enable: bool = True
    power: int = 3
    cont_carrier: bool = False


class CrazyradioFirmware:
    """One dongle: vendor requests, and per packet the attempts through the air and the status."""

    def __init__(self, index: int, seed: int | None = None):
        self.index = index
        self.serial = serial_of(index)
        self.radio = Radio()
        self._answer = b""
        self._rng = random.Random(seed if seed is not None else index)
        self._seq = 0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self._listeners: list[air.Listener] = []
        self._listeners_at = -1.0
        self.attempts = 0  # every attempt sent, for measurements

    def close(self) -> None:
        self._sock.close()

    def vendor_request(self, request: int, value: int, data: bytes) -> None:
        r = self.radio
        if request == SET_RADIO_CHANNEL:
            r.channel = value
        elif request == SET_RADIO_ADDRESS and len(data) == 5:
            r.address = bytes(data)
        elif request == SET_DATA_RATE:
            r.datarate = value
        elif request == SET_RADIO_POWER:
            r.power = value
        elif request == SET_RADIO_ARC:
            r.arc = value & 0x0F
        elif request == ACK_ENABLE:
            r.ack_enable = bool(value)
        elif request == SET_CONT_CARRIER:
            r.cont_carrier = bool(value)
        # SET_RADIO_ARD: the attempt's round trip already includes the wait for an ACK

    def write(self, payload: bytes) -> None:
        """Bulk OUT: send one packet, retrying up to ARC times, and prepare the status."""
        if self.radio.cont_carrier:
            return
        where = air.RadioAddress(self.radio.channel, self.radio.datarate, self.radio.address)
        hearers = self._hearers(where)
        if not self.radio.ack_enable:
            for listener in hearers:
                self._send(listener, where, payload[:32], no_ack=True)
            self._answer = None  # the dongle sends nothing back without ACKs
            return
        for retries in range(self.radio.arc + 1):
            ack, rtt = self._attempt(hearers, where, payload[:32])
            _wait_until(_next_tick(time.monotonic(), rtt / 1000))
            if ack is not None:
                self._answer = bytes([0x01 | 0x02 | retries << 4]) + ack  # ACK, power detector
                return
        self._answer = b"\x00"

    def read(self) -> bytes | None:
        """Bulk IN: the status and ACK payload of the last packet (None: nothing to read)."""
        answer, self._answer = self._answer, None
        return answer

    def _hearers(self, where: air.RadioAddress) -> list[air.Listener]:
        now = time.monotonic()
        if now - self._listeners_at > REFRESH_S:
            self._listeners = air.listeners()
            self._listeners_at = now
        return [h for h in self._listeners if h.radio == where]

    def _attempt(self, hearers, where, payload: bytes) -> tuple[bytes | None, float]:
        """One attempt: the first hearer's ACK (None: lost or nobody heard) and its round trip."""
        self.attempts += 1
        if not hearers:
            return None, air.DEFAULT_RTT_MS
        first = hearers[0]
        conditions = first.conditions
        answers = []
        for listener in hearers:
            if self._rng.random() < listener.conditions.loss_up:
                continue  # this Crazyflie did not hear it
            seq = self._send(listener, where, payload)
            answer = self._answer_to(seq)
            if answer is not None and self._rng.random() >= listener.conditions.loss_down:
                answers.append(answer)
        return (answers[0] if len(answers) == 1 else None), conditions.rtt_ms  # two ACKs collide

    def _send(self, listener: air.Listener, where, payload: bytes, no_ack: bool = False) -> int:
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        try:
            self._sock.sendto(air.encode_attempt(self._seq, where, payload, no_ack),
                              ("127.0.0.1", listener.port))
        except OSError:
            pass
        return self._seq

    def _answer_to(self, seq: int) -> bytes | None:
        deadline = time.monotonic() + ANSWER_WAIT_S
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._sock.settimeout(remaining)
            try:
                raw = self._sock.recv(128)
            except (socket.timeout, OSError):
                return None
            if len(raw) >= air.REPLY.size and air.REPLY.unpack_from(raw)[0] == seq:
                return raw[air.REPLY.size:]  # an older attempt's late answer is dropped


def _next_tick(now: float, period: float) -> float:
    """When an attempt that is answered ``now`` completes: USB moves transfers on a fixed clock of
    frames, so attempts complete on a grid of one round trip, whatever the host does between
    them (as long as it keeps up), and a lone attempt waits for the next tick."""
    return (math.floor(now / period) + 1) * period


def _wait_until(deadline: float) -> None:
    """Sleep off the rest of the attempt (no busy wait: cflib's other threads need the time)."""
    left = deadline - time.monotonic()
    if left > 0:
        time.sleep(left)


# pyusb's view of the dongles
@dataclass
class _Descriptor:
    """A USB descriptor as pyusb's backends hand them over: named fields."""

    fields: dict = field(default_factory=dict)

    def __getattr__(self, name):
        try:
            return self.__dict__["fields"][name]
        except KeyError:
            raise AttributeError(name) from None


def _device_descriptor(index: int) -> _Descriptor:
    return _Descriptor(dict(
        bLength=18, bDescriptorType=1, bcdUSB=0x0200, bDeviceClass=0, bDeviceSubClass=0,
        bDeviceProtocol=0, bMaxPacketSize0=64, idVendor=VID, idProduct=PID, bcdDevice=BCD_DEVICE,
        iManufacturer=1, iProduct=2, iSerialNumber=3, bNumConfigurations=1,
        address=100 + index, bus=250, port_number=index + 1, port_numbers=(index + 1,), speed=2))


CONFIGURATION = _Descriptor(dict(
    bLength=9, bDescriptorType=2, wTotalLength=32, bNumInterfaces=1, bConfigurationValue=1,
    iConfiguration=0, bmAttributes=0x80, bMaxPower=50, extra_descriptors=[]))
INTERFACE = _Descriptor(dict(
    bLength=9, bDescriptorType=4, bInterfaceNumber=0, bAlternateSetting=0, bNumEndpoints=2,
    bInterfaceClass=0xFF, bInterfaceSubClass=0xFF, bInterfaceProtocol=0, iInterface=0,
    extra_descriptors=[]))
ENDPOINTS = [_Descriptor(dict(bLength=7, bDescriptorType=5, bEndpointAddress=address,
                              bmAttributes=0x02, wMaxPacketSize=64, bInterval=6, bRefresh=0,
                              bSynchAddress=0, extra_descriptors=[])) for address in (0x81, 0x01)]


class _VirtualDevice:
    def __init__(self, firmware: CrazyradioFirmware):
        self.firmware = firmware
        self.configuration = 0
        self.lock = threading.Lock()  # one packet at a time per dongle, as its USB endpoint


class VirtualBackend(usb.backend.IBackend):
    """``count`` virtual dongles, then whatever the real backend (if any) finds."""

    def __init__(self, count: int = 1, real=None, seed: int | None = None):
        self.real = real
        self.devices = [_VirtualDevice(CrazyradioFirmware(k, None if seed is None else seed + k))
                        for k in range(count)]

    def _mine(self, dev) -> bool:
        return isinstance(dev, _VirtualDevice)

    def enumerate_devices(self):
        yield from self.devices
        if self.real is not None:
            try:
                yield from self.real.enumerate_devices()
            except usb.core.USBError:
                return

    def get_device_descriptor(self, dev):
        if not self._mine(dev):
            return self.real.get_device_descriptor(dev)
        return _device_descriptor(self.devices.index(dev))

    def get_configuration_descriptor(self, dev, config):
        if not self._mine(dev):
            return self.real.get_configuration_descriptor(dev, config)
        if config != 0:
            raise usb.core.USBError("no such configuration", errno=2)
        return CONFIGURATION

    def get_interface_descriptor(self, dev, intf, alt, config):
        if not self._mine(dev):
            return self.real.get_interface_descriptor(dev, intf, alt, config)
        return INTERFACE

    def get_endpoint_descriptor(self, dev, ep, intf, alt, config):
        if not self._mine(dev):
            return self.real.get_endpoint_descriptor(dev, ep, intf, alt, config)
        return ENDPOINTS[ep]

    def open_device(self, dev):
        return dev if self._mine(dev) else self.real.open_device(dev)

    def close_device(self, dev_handle):
        if not self._mine(dev_handle):
            self.real.close_device(dev_handle)

    def set_configuration(self, dev_handle, config_value):
        if not self._mine(dev_handle):
            return self.real.set_configuration(dev_handle, config_value)
        dev_handle.configuration = config_value

    def get_configuration(self, dev_handle):
        if not self._mine(dev_handle):
            return self.real.get_configuration(dev_handle)
        return dev_handle.configuration

    def set_interface_altsetting(self, dev_handle, intf, altsetting):
        if not self._mine(dev_handle):
            self.real.set_interface_altsetting(dev_handle, intf, altsetting)

    def claim_interface(self, dev_handle, intf):
        if not self._mine(dev_handle):
            self.real.claim_interface(dev_handle, intf)

    def release_interface(self, dev_handle, intf):
        if not self._mine(dev_handle):
            self.real.release_interface(dev_handle, intf)

    def reset_device(self, dev_handle):
        if not self._mine(dev_handle):
            self.real.reset_device(dev_handle)

    def clear_halt(self, dev_handle, ep):
        if not self._mine(dev_handle):
            self.real.clear_halt(dev_handle, ep)

    def is_kernel_driver_active(self, dev_handle, intf):
        return False if self._mine(dev_handle) else self.real.is_kernel_driver_active(dev_handle, intf)

    def detach_kernel_driver(self, dev_handle, intf):
        if not self._mine(dev_handle):
            self.real.detach_kernel_driver(dev_handle, intf)

    def attach_kernel_driver(self, dev_handle, intf):
        if not self._mine(dev_handle):
            self.real.attach_kernel_driver(dev_handle, intf)

    def bulk_write(self, dev_handle, ep, intf, data, timeout):
        if not self._mine(dev_handle):
            return self.real.bulk_write(dev_handle, ep, intf, data, timeout)
        with dev_handle.lock:  # per dongle: two dongles carry their packets side by side
            dev_handle.firmware.write(bytes(data))
        return len(data)

    def bulk_read(self, dev_handle, ep, intf, buff, timeout):
        if not self._mine(dev_handle):
            return self.real.bulk_read(dev_handle, ep, intf, buff, timeout)
        answer = dev_handle.firmware.read()
        if answer is None:
            raise usb.core.USBTimeoutError("Operation timed out", errno=110)
        n = min(len(answer), len(buff))
        buff[:n] = array.array("B", answer[:n])
        return n

    def ctrl_transfer(self, dev_handle, bmRequestType, bRequest, wValue, wIndex, data, timeout):
        if not self._mine(dev_handle):
            return self.real.ctrl_transfer(dev_handle, bmRequestType, bRequest, wValue, wIndex,
                                           data, timeout)
        request_type = bmRequestType & 0x60
        if request_type == 0x40:  # vendor: the radio settings
            if bmRequestType & 0x80:
                return 0  # no vendor IN request (firmware scan) is offered: cflib scans itself
            dev_handle.firmware.vendor_request(bRequest, wValue, bytes(data))
            return len(data)
        if bRequest == GET_DESCRIPTOR and wValue >> 8 == DESC_STRING:
            answer = self._string(dev_handle, wValue & 0xFF)
            n = min(len(answer), len(data))
            data[:n] = array.array("B", answer[:n])
            return n
        if bRequest == GET_CONFIGURATION:
            data[0] = dev_handle.configuration
            return 1
        if bRequest == SET_CONFIGURATION:
            dev_handle.configuration = wValue
            return 0
        return 0

    def _string(self, dev: _VirtualDevice, index: int) -> bytes:
        if index == 0:
            return bytes([4, DESC_STRING, 0x09, 0x04])  # US English
        text = dev.firmware.serial if index == 3 else STRINGS.get(index, "")
        raw = text.encode("utf-16-le")
        return bytes([2 + len(raw), DESC_STRING]) + raw
