"""A decision step as one bytes record, the form in which the simulation hands it to the
writer process through the ring: packed in the simulation's process in microseconds,
unpacked and encoded in the writer's."""

from __future__ import annotations

import json
import struct
from typing import TYPE_CHECKING

import numpy as np

from ..envs.harbour import OUTCOMES

if TYPE_CHECKING:
    from ..envs.harbour import HarbourSim

_STEP_HEAD = struct.Struct("<IIdI")  # step, ships, time, obs size
STEP = b"S"  # a step record's first byte
SLOT = struct.Struct("<H")  # a step record's slot: which episode in flight it belongs to
MAX_SLOTS = 1 << 16


def pack_step(slot: int, step: int, time: float, sim: HarbourSim, obs: np.ndarray,
              actions: np.ndarray, rewards: np.ndarray, events: list[dict]) -> bytes:
    """One decision of episode slot ``slot`` as a ring record: ``S``, the slot, a fixed
    float64 block, the float32 observations, JSON events."""
    ex = sim.execution
    n = len(sim.ids)
    codes = [0 if o is None else 1 + OUTCOMES.index(o) if o in OUTCOMES else len(OUTCOMES) + 1
             for o in sim.outcome]
    block = np.concatenate([ex.states.ravel(), ex.targets.ravel(), ex.commands.ravel(),
                            ex.mooring, np.asarray(rewards, float), ex.environment,
                            sim.goals.ravel(), sim.active, codes,
                            np.asarray(actions, float).ravel()])
    head = STEP + SLOT.pack(slot) + _STEP_HEAD.pack(step, n, time, obs.shape[1])
    return head + block.tobytes() + np.ascontiguousarray(obs, np.float32).tobytes() + \
        json.dumps(events).encode()


def is_step(raw: bytes) -> bool:
    """A ring record that is a step (the others are pickled jobs)."""
    return raw[:1] == STEP


def step_slot(raw: bytes) -> int:
    """The episode slot a step record belongs to."""
    return SLOT.unpack_from(raw, 1)[0]


def unpack_step(raw: bytes) -> dict:
    """A step record (:func:`pack_step`) as the arrays an :class:`.EpisodeFile` writes."""
    data = raw[len(STEP) + SLOT.size:]
    step, n, t, width = _STEP_HEAD.unpack_from(data)
    floats = 8 * n + 2 * n + 2 * n + n + n + 7 + 2 * n + n + n + 2 * n
    block = np.frombuffer(data, np.float64, floats, _STEP_HEAD.size)
    at = 0

    def take(size: int, shape: tuple[int, ...] | None = None) -> np.ndarray:
        nonlocal at
        part = block[at:at + size]
        at += size
        return part.reshape(shape) if shape else part

    job = {"step": step, "time": t, "states": take(8 * n, (n, 8)),
           "targets": take(2 * n, (n, 2)), "commands": take(2 * n, (n, 2)),
           "mooring": take(n), "rewards": take(n), "environment": take(7),
           "goals": take(2 * n, (n, 2)), "active": take(n).astype(np.uint8),
           "outcome": take(n).astype(np.uint8), "actions": take(2 * n, (n, 2)).astype(np.uint8)}
    offset = _STEP_HEAD.size + 8 * floats
    job["obs"] = np.frombuffer(data, np.float32, n * width, offset).reshape(n, width)
    job["events"] = json.loads(data[offset + 4 * n * width:])
    return job
