"""The vehicle side of Crazyflie logging: log blocks and their periodic data packets.

A log block is a list of (TOC variable, fetch type) pairs the host created with
CREATE_BLOCK_V2 / APPEND_BLOCK_V2 and started with a period. Every period the vehicle sends
``[block id, timestamp ms (24 bit), values...]`` on the log data channel, each value read in
its stored type and packed in the fetch type (≤ 26 data bytes a block). Commands answer
``[command, block id, errno]``; the errno values are the firmware's (and cflib's) POSIX ones.
Time here is the vehicle's, in s.
"""
from __future__ import annotations

import errno
import struct
from dataclasses import dataclass, field
from typing import Callable

from aerial_manipulator.crazyflie import protocol as p


@dataclass
class _Block:
    ident: int
    ops: list[tuple[int, int]] = field(default_factory=list)   # (variable index, fetch code)
    period_s: float = 0.0
    started: bool = False
    next_due_s: float = 0.0

    def data_length(self) -> int:
        return sum(struct.calcsize(p.LOG_TYPES[code][1]) for _, code in self.ops)


class LogBlocks:
    """Log blocks over a TOC of ``n_variables`` variables, with the firmware's limits."""

    def __init__(self, n_variables: int) -> None:
        self._n_variables = n_variables
        self._blocks: dict[int, _Block] = {}

    def reset(self) -> None:
        """Delete every block (the RESET command, sent by cflib before each TOC download)."""
        self._blocks.clear()

    @property
    def block_ids(self) -> list[int]:
        return sorted(self._blocks)

    def _n_ops(self) -> int:
        return sum(len(b.ops) for b in self._blocks.values())

    def create(self, ident: int, settings: bytes) -> int:
        """CREATE_BLOCK_V2: a new block ``ident`` with the (type, id u16) triplets given."""
        if ident in self._blocks:
            return errno.EEXIST
        if len(self._blocks) >= p.MAX_LOG_BLOCKS:
            return errno.ENOMEM
        self._blocks[ident] = _Block(ident)
        status = self.append(ident, settings)
        if status != 0:
            del self._blocks[ident]
        return status

    def append(self, ident: int, settings: bytes) -> int:
        """APPEND_BLOCK_V2: add the (fetch|stored << 4, id u16) triplets to block ``ident``."""
        block = self._blocks.get(ident)
        if block is None:
            return errno.ENOENT
        # A trailing partial triplet is ignored, as the firmware's integer division does
        # (cflib leaves a lone type byte at the end of a full create packet).
        new_ops = []
        for k in range(0, len(settings) - len(settings) % 3, 3):
            type_byte, var_id = struct.unpack_from('<BH', settings, k)
            fetch = type_byte & 0x0F
            if var_id >= self._n_variables:
                return errno.ENOENT          # 0xFFFF (raw memory) is not supported here
            if fetch not in p.LOG_TYPES:
                return errno.EINVAL
            new_ops.append((var_id, fetch))
        if self._n_ops() + len(new_ops) > p.MAX_LOG_OPS:
            return errno.ENOMEM
        trial = _Block(ident, block.ops + new_ops)
        if trial.data_length() > p.MAX_LOG_DATA:
            return errno.E2BIG
        block.ops = trial.ops
        return 0

    def delete(self, ident: int) -> int:
        return 0 if self._blocks.pop(ident, None) is not None else errno.ENOENT

    def start(self, ident: int, period_s: float, now_s: float) -> int:
        """Start block ``ident`` sending every ``period_s`` (the firmware's minimum is 10 ms)."""
        block = self._blocks.get(ident)
        if block is None:
            return errno.ENOENT
        if period_s <= 0.0:
            return errno.EINVAL
        block.period_s = period_s
        block.started = True
        block.next_due_s = now_s + period_s
        return 0

    def stop(self, ident: int) -> int:
        block = self._blocks.get(ident)
        if block is None:
            return errno.ENOENT
        block.started = False
        return 0

    def next_due_s(self) -> float | None:
        """Vehicle time of the next data packet, s, or None if no block is started."""
        due = [b.next_due_s for b in self._blocks.values() if b.started]
        return min(due) if due else None

    def due_packets(self, now_s: float, read: Callable[[int], float]) -> list[bytes]:
        """Log-data payloads of every block due at ``now_s``; reads values through ``read``.

        A block more than one period late skips the missed samples (as the firmware's timer
        does) instead of bursting.
        """
        out = []
        stamp_ms = int(now_s * 1000.0) & 0xFFFFFF
        for block in sorted(self._blocks.values(), key=lambda b: b.ident):
            if not block.started or block.next_due_s > now_s + 1e-9:
                continue
            payload = bytes((block.ident,)) + struct.pack('<I', stamp_ms)[:3]
            for var_id, fetch in block.ops:
                payload += p.encode_value(p.LOG_TYPES[fetch][1], read(var_id))
            out.append(payload)
            block.next_due_s += block.period_s
            if block.next_due_s <= now_s:
                block.next_due_s = now_s + block.period_s
        return out
