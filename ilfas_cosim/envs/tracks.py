"""An episode's tracks: every ship's pose and velocity at every decision, for the judge.

The collision regulations are judged on whole encounters (when a risk began, what the own
ship did until the closest approach), so ``eval`` keeps each episode's tracks while it
sails and hands them to :func:`ilfas_cosim.colreg.judge` when it ends. One sample per
decision: what a bridge officer plotting the radar would have.
"""

from __future__ import annotations

import numpy as np

from ..colreg import Tracks
from .harbour import HarbourSim


class TrackLog:
    """Samples of one episode at a time: :meth:`start` after the reset, :meth:`sample`
    after every decision, :meth:`tracks` at its end."""

    def start(self, sim: HarbourSim) -> None:
        self._time: list[float] = []
        self._pose: list[np.ndarray] = []
        self._velocity: list[np.ndarray] = []
        self._active: list[np.ndarray] = []
        self._channel: list[bool] = []
        self._sailing = np.ones(len(sim.ids), bool)
        self.sample(sim)

    def sample(self, sim: HarbourSim) -> None:
        """This decision's states; a ship counts as sailing in the decision it ended in (a
        collision's closest approach is where the ships touched)."""
        self._time.append(sim.execution.time)
        self._pose.append(sim.execution.states[:, :3].copy())
        self._velocity.append(sim.velocity.copy())
        self._active.append(self._sailing.copy())
        self._channel.append(bool(sim.metrics.in_channel[0]))
        self._sailing = sim.active.copy()

    def path_length(self) -> float:
        """Metres the own ship sailed."""
        p = np.array([q[0, :2] for q in self._pose])
        return float(np.hypot(*np.diff(p, axis=0).T).sum()) if len(p) > 1 else 0.0

    def tracks(self, sim: HarbourSim) -> Tracks:
        contact = sim.contacts[0]
        return Tracks(ids=tuple(sim.ids), time=np.array(self._time),
                      pose=np.array(self._pose), velocity=np.array(self._velocity),
                      length=sim.length.copy(), beam=sim.beam.copy(),
                      active=np.array(self._active), in_channel=np.array(self._channel),
                      collided_with=contact["with"] if contact else None)
