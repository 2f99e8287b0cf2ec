"""Bus messages: a small JSON header (schema version, run, episode, step, ...) and numpy
arrays as raw bytes. Decoding checks the magic and version, so a foreign or stale
publisher's message is recognised and dropped, never misread."""

from __future__ import annotations

import json
import math
import struct

import numpy as np

MAGIC = b"ILFB"
VERSION = 2  # 2: a step message is a round of every episode in flight
_HEAD = struct.Struct("<4sHI")  # magic, version, header length


class BadMessage(ValueError):
    """Not an ilfas-cosim bus message of this version."""


def encode(header: dict, arrays: dict[str, np.ndarray] | None = None) -> bytes:
    arrays = arrays or {}
    specs, blobs, at = [], [], 0
    for name, a in arrays.items():
        a = np.ascontiguousarray(a)
        specs.append([name, a.dtype.str, list(a.shape), at])
        blobs.append(a.tobytes())
        at += a.nbytes
    text = json.dumps({**header, "v": VERSION, "arrays": specs}).encode()
    return _HEAD.pack(MAGIC, VERSION, len(text)) + text + b"".join(blobs)


def decode(data: bytes) -> tuple[dict, dict[str, np.ndarray]]:
    if len(data) < _HEAD.size:
        raise BadMessage("message too short")
    magic, version, n = _HEAD.unpack_from(data)
    if magic != MAGIC or version != VERSION:
        raise BadMessage(f"not an ilfas-cosim v{VERSION} message (magic {magic!r}, v{version})")
    header = json.loads(data[_HEAD.size:_HEAD.size + n])
    base = _HEAD.size + n
    arrays = {}
    for name, dtype, shape, at in header.pop("arrays"):  # math.prod: np.prod costs 5 us
        arrays[name] = np.frombuffer(data, dtype, math.prod(shape), base + at).reshape(tuple(shape))
    return header, arrays
