"""Port 5: log TOC, log blocks and the periodic data packets of started blocks."""
from __future__ import annotations

import errno
import struct
from dataclasses import dataclass, field

from lhlink.protocol.crtp import Log, Packet, Port

from ..variables import STRUCT, Registry, Variable, c_pack
from . import toc

MAX_BLOCK_BYTES = 26  # 30 payload bytes less the block id and 3-byte timestamp
FETCH_TYPES = {v: k for k, v in Log.TYPES.items()}


@dataclass
class Block:
    id: int
    items: list[tuple[Variable, str]] = field(default_factory=list)  # (variable, fetch type)
    period_ms: int = 0
    next_ms: float = 0.0

    @property
    def size(self) -> int:
        return sum(struct.calcsize(STRUCT[t]) for _, t in self.items)


class LogService:
    def __init__(self, registry: Registry):
        self.registry = registry
        self.blocks: dict[int, Block] = {}

    def handle(self, pk: Packet) -> list[Packet]:
        if pk.channel == Log.TOC:
            return toc.handle(Port.LOGGING, self.registry, pk.data)
        if pk.channel != Log.SETTINGS or not pk.data:
            return []
        cmd, args = pk.data[0], pk.data[1:]
        if cmd == Log.RESET:
            self.blocks.clear()
            return [self._reply(cmd, 0, 0)]
        if not args:
            return []
        block_id = args[0]
        if cmd in (Log.CREATE_BLOCK, Log.CREATE_BLOCK_V2, Log.APPEND_BLOCK, Log.APPEND_BLOCK_V2):
            return [self._reply(cmd, block_id, self._configure(cmd, block_id, args[1:]))]
        if cmd == Log.DELETE_BLOCK:
            return [self._reply(cmd, block_id, 0 if self.blocks.pop(block_id, None) else errno.ENOENT)]
        block = self.blocks.get(block_id)
        if block is None:
            return [self._reply(cmd, block_id, errno.ENOENT)]
        if cmd == Log.START and len(args) >= 2:
            block.period_ms = max(args[1], 1) * 10
            block.next_ms = -1.0  # first sample at the next tick
            return [self._reply(cmd, block_id, 0)]
        if cmd == Log.STOP:
            block.period_ms = 0
            return [self._reply(cmd, block_id, 0)]
        return []

    def _configure(self, cmd: int, block_id: int, spec: bytes) -> int:
        creating = cmd in (Log.CREATE_BLOCK, Log.CREATE_BLOCK_V2)
        if creating and block_id in self.blocks:
            return errno.EEXIST
        if not creating and block_id not in self.blocks:
            return errno.ENOENT
        v2 = cmd in (Log.CREATE_BLOCK_V2, Log.APPEND_BLOCK_V2)
        step = 3 if v2 else 2
        items = []
        for i in range(0, len(spec) - step + 1, step):
            fetch = FETCH_TYPES.get(spec[i] & 0x0F)
            index = struct.unpack_from("<H", spec, i + 1)[0] if v2 else spec[i + 1]
            if fetch is None or index >= len(self.registry.items):
                return errno.ENOENT
            items.append((self.registry.items[index], fetch))
        block = self.blocks.get(block_id) or Block(block_id)
        if block.size + sum(struct.calcsize(STRUCT[t]) for _, t in items) > MAX_BLOCK_BYTES:
            return errno.E2BIG
        block.items += items
        self.blocks[block_id] = block
        return 0

    def tick(self, now_ms: float) -> list[Packet]:
        """Data packets of every started block whose period has come (Crazyflie clock).

        A block runs on a timer of the Crazyflie's millisecond tick count, as ``log.c``'s
        FreeRTOS timers do: it is due at whole milliseconds, a period apart, and stamped with
        the tick it was due at, so its samples are whole periods apart whatever the phase of
        the simulation's own ticks (a period that passed while the block was not looked at is
        skipped, as a late timer's is)."""
        out = []
        for block in self.blocks.values():
            if block.period_ms == 0:
                continue
            if block.next_ms < 0:
                block.next_ms = float(int(now_ms))
            if now_ms < block.next_ms:
                continue
            due = block.next_ms + block.period_ms * int((now_ms - block.next_ms) // block.period_ms)
            stamp = int(due) & 0xFFFFFF
            data = bytes([block.id]) + stamp.to_bytes(3, "little")
            data += b"".join(c_pack(var.get(), fetch) for var, fetch in block.items)
            out.append(Packet(Port.LOGGING, Log.DATA, data))
            block.next_ms = due + block.period_ms
        return out

    @staticmethod
    def _reply(cmd: int, block_id: int, status: int) -> Packet:
        return Packet(Port.LOGGING, Log.SETTINGS, bytes([cmd, block_id, status]))
