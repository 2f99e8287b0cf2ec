"""A single-producer single-consumer queue of byte records in shared memory.

The simulation hands every step to the recording writer process through it. A pipe write
costs about 30 us here, most of it waking the reader on the other core. A record put into
shared memory costs a copy, and the writer picks it up when it next looks (it polls every
millisecond while idle). The memory outlives a simulation that dies, so the writer still
drains and writes every step that was put.

Layout: three uint64 counters (bytes ever written, read, and committed), then the data
area. A record is a uint32 length and its bytes, wrapping around the end of the area. The
producer copies a record in before it advances the write counter, and the consumer reads
it before it advances the read counter. On x86 (total store order) that is enough. On
other machines (ARM, POWER, RISC-V) another core may see the stores out of order, so each
side puts a full memory fence (``fence.c``, a C kernel built on first use) between the
bytes and the counter that hands them over.

The consumer *commits* what it has read once that is safely on disk (:meth:`commit`), and
the producer only reuses committed room. So when the consumer dies, every record it had not
yet made safe is still in the ring, and the producer can take them back
(:meth:`uncommitted`): a writer killed mid-chunk loses nothing it was handed.
"""

from __future__ import annotations

import platform
import struct
import time
from collections.abc import Callable
from multiprocessing import shared_memory
from pathlib import Path

import numpy as np

_LEN = struct.Struct("<I")
_HEAD = 24
# machines whose stores every core sees in program order (total store order)
STORE_ORDERED = platform.machine().lower() in {"x86_64", "amd64", "i386", "i486", "i586",
                                               "i686", "x86"}


def _no_fence() -> None:
    return None


def memory_fence(ordered: bool = STORE_ORDERED) -> Callable[[], None]:
    """What the ring calls between a record's bytes and its counters: nothing where stores
    are seen in order, else a full fence (``fence.c``)."""
    if ordered:
        return _no_fence
    from ..native import load_kernel

    fence = load_kernel(Path(__file__).with_name("fence.c")).ilfas_fence
    fence.restype, fence.argtypes = None, []
    return fence


class RingClosed(Exception):
    """The other side is gone while we wait for room."""


class ByteRing:
    """``ByteRing(size)`` creates one; ``ByteRing(name=...)`` attaches to it in another
    process."""

    def __init__(self, size: int = 8 << 20, name: str | None = None,
                 ordered: bool = STORE_ORDERED) -> None:
        """``ordered``: whether this machine's stores are seen in program order (x86); if
        not, the fence is put between bytes and counters."""
        self._fence = memory_fence(ordered)
        if name is None:
            self.shm = shared_memory.SharedMemory(create=True, size=_HEAD + size)
            self.shm.buf[:_HEAD] = bytes(_HEAD)
        else:
            self.shm = shared_memory.SharedMemory(name=name)
        self.name = self.shm.name
        self.capacity = self.shm.size - _HEAD
        self._counters = np.ndarray((3,), np.uint64, buffer=self.shm.buf)
        self._data = self.shm.buf[_HEAD:]

    def _copy_in(self, at: int, data: bytes) -> None:
        at %= self.capacity
        first = min(len(data), self.capacity - at)
        self._data[at:at + first] = data[:first]
        if first < len(data):
            self._data[:len(data) - first] = data[first:]

    def _copy_out(self, at: int, n: int) -> bytes:
        at %= self.capacity
        first = min(n, self.capacity - at)
        if first == n:
            return bytes(self._data[at:at + n])
        return bytes(self._data[at:at + first]) + bytes(self._data[:n - first])

    def put(self, data: bytes, alive: Callable[[], bool] | None = None) -> None:
        """Append one record; while the ring is full, wait (and give up if not ``alive()``)."""
        need = _LEN.size + len(data)
        if need > self.capacity:
            raise ValueError(f"a record of {len(data)} bytes does not fit a ring of "
                             f"{self.capacity}")
        written = int(self._counters[0])
        while self.capacity - (written - int(self._counters[2])) < need:
            if alive is not None and not alive():
                raise RingClosed("the reader is gone")
            time.sleep(0.0005)
        self._fence()  # the room is read as freed before it is written
        self._copy_in(written, _LEN.pack(len(data)))
        self._copy_in(written + _LEN.size, data)
        self._fence()  # the bytes before the counter that publishes them
        self._counters[0] = written + need

    def get(self) -> bytes | None:
        """The oldest record, or None when the ring is empty."""
        read = int(self._counters[1])
        if int(self._counters[0]) == read:
            return None
        self._fence()  # the counter read before the bytes it published
        (n,) = _LEN.unpack(self._copy_out(read, _LEN.size))
        data = self._copy_out(read + _LEN.size, n)
        self._fence()  # the bytes read before their room is handed back
        self._counters[1] = read + _LEN.size + n
        return data

    def commit(self) -> None:
        """The consumer: everything read so far is safe; its room may be reused."""
        self._fence()
        self._counters[2] = self._counters[1]

    def uncommitted(self) -> list[bytes]:
        """The producer, once the consumer is gone: every record put but not committed,
        oldest first (the consumer may have read some of them, not made them safe)."""
        at, end, out = int(self._counters[2]), int(self._counters[0]), []
        self._fence()
        while at < end:
            (n,) = _LEN.unpack(self._copy_out(at, _LEN.size))
            out.append(self._copy_out(at + _LEN.size, n))
            at += _LEN.size + n
        return out

    def close(self, unlink: bool = False) -> None:
        del self._counters
        self._data.release()
        self.shm.close()
        if unlink:
            self.shm.unlink()
