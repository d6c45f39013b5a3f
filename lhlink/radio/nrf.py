"""The Crazyflie's radio chip (the nRF51): ESB acknowledgements, safelink, the downlink queue.

As ``esb.c`` of crazyflie2-nrf-firmware does it: every packet heard on the
Crazyflie's address is acknowledged at once, and the ACK carries the oldest
packet of the downlink queue (or an empty ACK, one byte ``0xF3`` with the
down bit); the uplink packet then goes to the STM32. The STM32's radio link
hands the chip one packet of its own transmit queue for every packet it is
given, before it processes that packet (``radiolink.c``), so the downlink
can never outpace the uplink and an answer rides on the second ACK after
its request at the earliest. The
queue holds seven packets (``TXQ_LEN`` 8, one slot kept free).

Without safelink the chip assumes every ACK arrived: a lost ACK loses its
payload, and an uplink packet retried after a lost ACK reaches the STM32
twice. With safelink (the host's ``0xFF 0x05 0x01`` handshake) the header's
bit 3 numbers uplink packets and bit 2 acknowledges downlink ones, so
neither is lost nor doubled. Packets ``0xF3 0xFE ...`` are the chip's own
commands (power, bootloader): acknowledged at once, then handled. Broadcasts
(no ACK) reach the STM32 without being acknowledged.
"""
from __future__ import annotations

from collections import deque

TXQ_SLOTS = 7
SAFELINK = (0xFF, 0x05)


class RadioChip:
    def __init__(self, deliver, next_downlink, safelink_supported: bool = True):
        """``deliver(raw)`` hands an uplink CRTP packet's bytes to the STM32 (which checks they
        are one); ``next_downlink()`` takes
        the next packet of the STM32's transmit queue, or None. Without ``safelink_supported``
        the chip is an nRF firmware from before safelink: the handshake is an ordinary packet."""
        self.deliver = deliver
        self.safelink_supported = safelink_supported
        self.next_downlink = next_downlink
        self.txq: deque[bytearray] = deque()
        self.safelink = False
        self.curr_up = self.curr_down = 1
        self._last = "empty"  # what the last ACK carried: "empty", "service" or "tx"
        self._service: bytes | None = None  # the answer to a safelink handshake
        self.heard = 0  # packets heard on this Crazyflie's address

    def hear(self, payload: bytes, broadcast: bool = False) -> bytes | None:
        """One packet heard on this Crazyflie's address; returns the ACK payload (None: no ACK).

        The ACK is made first, from the queue as it stands; the packet then goes to the STM32,
        whose answer can ride on a later ACK at the earliest."""
        self.heard += 1
        if broadcast:
            self._to_stm(payload)
            return None
        if self.safelink_supported and len(payload) == 3 and payload[0] & 0xF3 == 0xF3 \
                and payload[1] == SAFELINK[1]:
            self.safelink = bool(payload[2])
            self._service = bytes(payload)
            ack = self._setup_tx(retry=False)
            self.curr_up = self.curr_down = 1
            return ack
        if len(payload) >= 2 and payload[0] & 0xF3 == 0xF3 and payload[1] == 0xFE:
            ack = self._setup_tx(retry=False)
            self._to_stm(payload)  # the chip's own commands: power, bootloader
            return ack
        new = not self.safelink or (payload[0] & 0x08) != self.curr_up << 3
        if new:
            self.curr_up = 1 - self.curr_up
        if not self.safelink or (payload[0] & 0x04) != self.curr_down << 2:
            self.curr_down = 1 - self.curr_down
            ack = self._setup_tx(retry=False)
        else:
            ack = self._setup_tx(retry=True)  # the host did not get the last payload: again
        if new:
            self._to_stm(payload)
        return ack

    def _to_stm(self, payload: bytes) -> None:
        """``radiolinkSyslinkDispatch``: the STM32 answers a packet it is given with the oldest of
        its own, taken before it has processed this one (whose answer waits for the next)."""
        if len(self.txq) < TXQ_SLOTS:
            pk = self.next_downlink()
            if pk is not None:
                self.txq.append(bytearray(pk.to_bytes()))
        self.deliver(bytes(payload))

    def _setup_tx(self, retry: bool) -> bytes:
        """``setupTx``: the last payload again, or the next one (service, queue, empty ACK)."""
        if retry:
            return self._payload()
        if self._last != "empty" and self.txq:
            self.txq.popleft()  # (after a service answer too, as the firmware does)
        if self._last == "service":
            self._service = None
        if self._service is not None:
            self._last = "service"
        elif self.txq:
            self._last = "tx"
            if self.safelink:
                self.txq[0][0] = (self.txq[0][0] & 0xF3) | self.curr_down << 2
        else:
            self._last = "empty"
        return self._payload()

    def _payload(self) -> bytes:
        if self._last == "service":
            return self._service
        if self._last == "tx" and self.txq:
            return bytes(self.txq[0])
        return bytes([0xF3 | self.curr_down << 2])
