"""A single-producer single-consumer ring of fixed-size records in shared memory.

Header: write index, read index, dropped count (three u64 in the machine's order). The
producer writes the record, then advances the write index; the consumer reads up to it,
then advances the read index. A full ring drops the new record and counts it: the producer
never waits. One writer thread and one reader thread per ring.

The indices are read and written as whole aligned 8-byte words (a ``memoryview`` cast to
``Q``: one load or store each), never through ``struct`` with an explicit byte order, which
packs and unpacks byte by byte: the other process then saw half-written indices (a stress
test of 300 000 records through a ring never full: 66 drops counted and millions of stale
records read again, ``tests/test_telemetry.py``). The record is written before the write
index: x86-64 keeps stores in order; a weakly ordered machine (ARM) would need a fence here.
"""

from __future__ import annotations

import struct
from multiprocessing import shared_memory

HEADER_BYTES = 64


class Ring:
    def __init__(self, record: struct.Struct, capacity: int, name: str | None = None, create: bool = True):
        self.record = record
        self.capacity = capacity
        self.size = record.size
        nbytes = HEADER_BYTES + capacity * record.size
        self.shm = shared_memory.SharedMemory(name=name, create=create, size=nbytes if create else 0)
        # An attaching process (the telemetry process, spawned) shares its creator's resource
        # tracker, where the segment is already registered: it must not unregister it.
        self.buf = self.shm.buf
        self.idx = self.buf[:24].cast("Q")   # write, read, dropped: whole-word loads and stores
        self.owner = create
        if create:
            self.idx[0] = self.idx[1] = self.idx[2] = 0

    @property
    def name(self) -> str:
        return self.shm.name

    def push(self, *values) -> bool:
        idx = self.idx
        w = idx[0]
        if w - idx[1] >= self.capacity:
            idx[2] += 1   # the producer alone writes it
            return False
        self.record.pack_into(self.buf, HEADER_BYTES + (w % self.capacity) * self.size, *values)
        idx[0] = w + 1  # publish after the record is written
        return True

    def drain(self, limit: int = 1 << 30) -> list[tuple]:
        idx = self.idx
        w, r = idx[0], idx[1]
        n = min(w - r, limit)
        out = []
        buf, unpack, size, cap = self.buf, self.record.unpack_from, self.size, self.capacity
        for k in range(r, r + n):
            out.append(unpack(buf, HEADER_BYTES + (k % cap) * size))
        if n:
            idx[1] = r + n
        return out

    @property
    def dropped(self) -> int:
        return self.idx[2]

    @property
    def waiting(self) -> int:
        """Records written and not yet drained."""
        return self.idx[0] - self.idx[1]

    @property
    def written(self) -> int:
        return self.idx[0]

    def close(self) -> None:
        if self.idx is not None:
            self.idx.release()   # the segment cannot close while a view of it is exported
            self.idx = None
        self.buf = None
        self.shm.close()
        if self.owner:
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass
