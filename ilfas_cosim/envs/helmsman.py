"""Course orders: Sailing names a course off the Mission layer's track, a helmsman holds it.

With ``[simulation] course_orders`` the Sailing policy's heading choice (0 port, 1 keep,
2 starboard) no longer steps the autopilot's target heading itself. It moves the **course
offset**, the course Sailing wants, in heading steps off the bearing of the Mission layer's
look-ahead point (the track): ``keep`` holds the offset, so a ship on its track keeps to it
with no choice to make. The :class:`Helmsman` turns that course into the helm orders the
simulator takes (one heading step a decision at most, as before) and gives none while the
target heading is within half a step of the course, as the scripted pilots do.

Why: with helm orders alone, a course that lies between two heading steps can only be held
by alternating them (the weave: nine reversals a minute, sessions 20-31 of
docs/results/history.md), and a stand-on ship that weaves is not standing on. Here the
course is named once and holding it costs no orders (COLREG rule 8(b): no succession of
small alterations).

The simulator, the bus and the recordings see helm orders only; the course is the policy's
side of the hierarchy (Mission -> Sailing -> helmsman -> Control), like the goal rewrite of
:class:`.MissionGoal` whose bearing it reads from the observation's goal block (for a
self-play neighbour, whose row that transform leaves alone, the bearing of the sub-goal its
case orchestrator gives). The
observation's ``course_orders`` column (the last) is the offset in radians / pi, written
here before the policy reads the row (the simulator leaves it 0).

| helmsman | what |
| --- | --- |
| offset | int per row, heading steps off the track, within +-``MAX_OFFSET`` (90 degrees) |
| course | look-ahead bearing + offset x heading step |
| helm order | starboard if the course is to starboard of the target heading by more than |
| | half a step (the course just changed) or a whole step (``HOLD_BAND``: the course kept, |
| | as the COLREG pilot's dead band), port likewise, else keep; speed passes through |
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from ..config import Config
from ..cosim.geometry import wrap_pi
from ..cosim.orders import KEEP
from .observation import GOAL_SLICE, course_column

MAX_OFFSET_DEG = 90.0  # the furthest course off the track Sailing can name
HOLD_BAND = 1.0  # heading steps a kept course may wander before the helm corrects it


class Helmsman:
    """Holds the course Sailing names for ``len(heading_step)`` rows (agents)."""

    def __init__(self, heading_step: np.ndarray, column: int) -> None:
        """``heading_step`` (R,) rad per row's vessel; ``column``: the observation's
        ``course_orders`` feature (:func:`.observation.course_column`)."""
        self.heading_step = np.asarray(heading_step, float).copy()
        self.column = int(column)
        self.max_offset = np.floor(math.radians(MAX_OFFSET_DEG) / self.heading_step).astype(int)
        self.offset = np.zeros(len(self.heading_step), int)

    def reset(self, rows: Any = slice(None), heading_step: np.ndarray | None = None) -> None:
        """A new episode for ``rows`` (an index, a slice or a mask): back on the track."""
        if heading_step is not None:
            self.heading_step[rows] = heading_step
            self.max_offset[rows] = np.floor(math.radians(MAX_OFFSET_DEG)
                                             / self.heading_step[rows]).astype(int)
        self.offset[rows] = 0

    def observe(self, obs: np.ndarray) -> None:
        """Write each row's offset into ``obs`` (R, width), in place, before the policy."""
        obs[:, self.column] = self.offset * self.heading_step / math.pi

    def _track(self, obs: np.ndarray) -> np.ndarray:
        """(R,) the look-ahead point's bearing off the target heading [rad]."""
        g = GOAL_SLICE.start
        return np.arctan2(obs[:, g + 1], obs[:, g + 2])

    def orders(self, choices: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """The helm orders (R, 2) for Sailing's ``choices`` (R, 2) on ``obs`` (R, width):
        the offset moves by the heading choice, the helm steers for the course it names."""
        choices = np.asarray(choices)
        offset, helm = self._helm(self.offset, choices[:, 1], self._track(obs))
        self.offset = offset
        return np.stack([choices[:, 0], helm], -1).astype(choices.dtype)

    def _helm(self, offset: np.ndarray, choice: np.ndarray, track: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        """(the new offsets, the helm order (0, 1, 2)) for heading ``choice`` per row."""
        new = np.clip(offset + choice - KEEP, -self.max_offset, self.max_offset)
        off = wrap_pi(track + new * self.heading_step)  # the course off the target heading
        # a course Sailing changes is steered for at once (within half a step); one it keeps
        # (or cannot move further) is corrected only once it is a whole step off, so the
        # track's small wanderings get no orders back and forth
        band = np.where(new != offset, 0.5, HOLD_BAND) * self.heading_step
        return new, np.where(off > band, 2, np.where(off < -band, 0, KEEP))

    def taught(self, helm: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """The choices (R, 2) whose helm orders are a teacher's ``helm`` (R, 2) on ``obs``,
        from the present offsets (teach-student labels for a course-ordering student):
        "keep" if it gives the teacher's order, else the other choice that does; if none
        does, the one whose course lies nearest where the teacher puts the target heading."""
        helm = np.asarray(helm)
        track = self._track(obs)
        label = np.full(len(helm), -1)
        for choice in (KEEP, KEEP - 1, KEEP + 1):  # keep first: no new course if it serves
            _, order = self._helm(self.offset, np.full(len(helm), choice), track)
            label = np.where((label < 0) & (order == helm[:, 1]), choice, label)
        want = (helm[:, 1] - KEEP) - wrap_pi(track + self.offset * self.heading_step) \
            / self.heading_step
        nearest = np.clip(np.rint(want), -1, 1).astype(int) + KEEP
        label = np.where(label < 0, nearest, label)
        return np.stack([helm[:, 0], label], -1).astype(helm.dtype)


def helmsman_for(config: Config, heading_step: np.ndarray) -> Helmsman | None:
    """The helmsman of rows with these heading steps if ``config`` has course orders, else
    None (the policy's choices are helm orders already)."""
    column = course_column(config)
    return None if column is None else Helmsman(heading_step, column)


class CourseOrders(gym.Wrapper):
    """A single-ship Gymnasium env (``[simulation] course_orders`` on) whose actions are
    course orders: the wrapper's helmsman turns them into the env's helm orders and writes
    the offset into each observation. It is the outermost layer (it reads the track the
    route wrappers write), and ``gym.make`` puts it there itself when the config has course
    orders (:func:`.sailing.with_helmsman`)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        helmsman = helmsman_for(env.unwrapped.sim.config, np.ones(1))
        if helmsman is None:
            raise ValueError("CourseOrders needs [simulation] course_orders = true in the "
                             "env's config (the observation's course column)")
        self.helmsman = helmsman
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict]:
        obs, info = self.env.reset(**kwargs)
        base = self.env.unwrapped
        self.helmsman.reset(heading_step=base.sim.heading_step[base.agent_index])
        return self._observed(obs), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self._obs is None:
            raise RuntimeError("CourseOrders.step before reset: call reset() first")
        helm = self.helmsman.orders(np.asarray(action)[None, :], self._obs[None, :])[0]
        obs, reward, terminated, truncated, info = self.env.step(helm)
        return self._observed(obs), reward, terminated, truncated, info

    def _observed(self, obs: np.ndarray) -> np.ndarray:
        self._obs = np.array(obs, np.float32)
        self.helmsman.observe(self._obs[None, :])
        return self._obs
