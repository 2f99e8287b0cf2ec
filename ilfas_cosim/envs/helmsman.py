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
:class:`.MissionGoal` whose bearing it reads from the observation's goal block. The
observation's ``course_orders`` column (the last) is the offset in radians / pi, written
here before the policy reads the row (the simulator leaves it 0).

| helmsman | what |
| --- | --- |
| offset | int per row, heading steps off the track, within +-``MAX_OFFSET`` (90 degrees) |
| course | look-ahead bearing + offset x heading step |
| helm order | starboard if the course is to starboard of the target heading by more than |
| | half a step (the course just changed) or a whole step (``HOLD_BAND``: the course kept, |
| | as the scripted pilots' dead band), port likewise, else keep; speed passes through |
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from ..cosim.orders import KEEP
from .observation import GOAL_SLICE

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
        self.offset = np.clip(self.offset + choices[:, 1] - KEEP, -self.max_offset,
                              self.max_offset)
        off = self._track(obs) + self.offset * self.heading_step
        off = (off + np.pi) % (2 * np.pi) - np.pi  # the course off the target heading
        # a course Sailing changes is steered for at once (within half a step); one it keeps
        # is corrected only when it is a whole step off, so the track's small wanderings get
        # no orders back and forth
        band = np.where(choices[:, 1] == KEEP, HOLD_BAND, 0.5) * self.heading_step
        helm = np.where(off > band, 2, np.where(off < -band, 0, KEEP))
        return np.stack([choices[:, 0], helm], -1).astype(choices.dtype)

    def taught(self, helm: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """The choices (R, 2) that come nearest to a teacher's helm orders ``helm`` (R, 2)
        on ``obs``, from the present offsets (teach-student labels for a course-ordering
        student): the offset whose course lies where the teacher's order puts the target
        heading, one step at most from today's."""
        helm = np.asarray(helm)
        want = (helm[:, 1] - KEEP) - self._track(obs) / self.heading_step - self.offset
        turn = np.clip(np.rint(want), -1, 1).astype(helm.dtype)
        return np.stack([helm[:, 0], turn + KEEP], -1)


class CourseOrders(gym.Wrapper):
    """A single-ship Gymnasium env (``[simulation] course_orders`` on) whose actions are
    course orders: the wrapper's helmsman turns them into the env's helm orders and writes
    the offset into each observation. ``gym.make("ilfas/HarbourSailingRoute-v0",
    config=...)`` wrapped in it is the problem ``ilfas-cosim train`` solves with course
    orders."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        from .observation import course_column

        base = env.unwrapped
        column = course_column(base.sim.config)
        if column is None:
            raise ValueError("CourseOrders needs [simulation] course_orders = true in the "
                             "env's config (the observation's course column)")
        self.helmsman = Helmsman(np.ones(1), column)
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict]:
        obs, info = self.env.reset(**kwargs)
        base = self.env.unwrapped
        self.helmsman.reset(heading_step=base.sim.heading_step[base.agent_index])
        return self._observed(obs), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        helm = self.helmsman.orders(np.asarray(action)[None, :], self._obs[None, :])[0]
        obs, reward, terminated, truncated, info = self.env.step(helm)
        return self._observed(obs), reward, terminated, truncated, info

    def _observed(self, obs: np.ndarray) -> np.ndarray:
        self._obs = np.array(obs, np.float32)
        self.helmsman.observe(self._obs[None, :])
        return self._obs
