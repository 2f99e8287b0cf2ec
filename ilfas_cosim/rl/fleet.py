"""Evaluation episodes on the vector environment: a fleet of ``num_envs`` episodes of one
case at a time, each sailed exactly as ``ilfas-cosim run`` sails it (the own ship by its
pilot, the neighbours by the case's follower, no stall limit), each ending as one
:class:`.EpisodeResult` with its encounters judged. ``eval`` runs fleets in one process,
in worker processes or as Ray tasks (``ray_eval``)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..cases.files import load_case_file
from ..colreg import judge
from ..config import Config
from ..cosim.orders import KEEP
from ..cosim.world import load_harbour
from ..envs.episode import EpisodeResult, SailingEpisode
from ..envs.harbour import HarbourSim
from ..envs.tracks import TrackLog
from ..envs.vector import SailingBatch
from ..envs.wrappers import planner_for
from ..policies import check_policy, make_pilot
from . import NUM_ENVS
from .control_layer import control_layer


def case_label(case: str) -> str:
    """A case as a table names it: a case file by its file name, not its whole path."""
    return Path(case).stem if case.endswith(".toml") else case


class Fleet:
    """``num_envs`` episodes of one case at a time, each sailed as ``run`` sails it."""

    def __init__(self, config: Config, case: str, policy: str, control: str | None,
                 num_envs: int = NUM_ENVS, render: Path | None = None) -> None:
        self.policy = check_policy(policy, config)
        harbour = load_harbour(config.world.map)
        load_case_file(case, harbour)  # a case file, or one clear line now
        self.batch = SailingBatch(config, harbour, num_envs,
                                  transforms=list,
                                  control=control_layer(control, config))
        self.case = case
        self.logs = [TrackLog() for _ in range(num_envs)]
        self.render = render  # a folder: draw each job's first episode there
        self._routes: dict = {}

    def _start(self, i: int, seed: int) -> tuple[np.ndarray, object]:
        slot = self.batch.slots[i]
        obs = slot.reset(self.case, seed)
        sim = slot.sim
        pilot = make_pilot(self.policy, sim.harbour, sim.scenario,
                           slot.traffic.case_file.own.vessel.service_speed, sim.config)
        self.logs[i].start(sim)
        return obs, pilot

    def route_length(self, sim: HarbourSim) -> float:
        """Metres of the own ship's route with no traffic (the Mission layer's plan), less
        the arrival radius: what a ship that met no one would sail."""
        own = sim.scenario.ships[0]
        key = (own.start[:2], tuple(own.goal))
        if key not in self._routes:
            pts = np.array(planner_for(sim.harbour).path(np.array(own.start[:2]), own.goal))
            length = float(np.hypot(*np.diff(pts, axis=0).T).sum())
            self._routes[key] = max(length - sim.rewards.arrival_radius, 1.0)
        return self._routes[key]

    def sail(self, jobs: list[tuple[int, int]]) -> list[tuple[int, EpisodeResult]]:
        """(episode, its row of measures) for every (episode, seed) of ``jobs``."""
        E = self.batch.num_envs
        pending, done = list(jobs), []
        running: dict[int, tuple[int, np.ndarray, object]] = {}  # slot -> (ep, obs, pilot)
        for i in range(min(E, len(pending))):
            ep, seed = pending.pop(0)
            running[i] = (ep, *self._start(i, seed))
        while running:
            actions = np.full((E, 1, 2), KEEP, int)
            for i, (_, obs, pilot) in running.items():
                ex = self.batch.slots[i].sim.execution
                actions[i, 0] = pilot.act(obs, ex.states, ex.targets)
            mask = np.zeros(E, bool)
            mask[list(running)] = True
            obs, _, _, _, results = self.batch.step(actions, mask)
            for i in list(running):
                ep, _, pilot = running[i]
                slot = self.batch.slots[i]
                self.logs[i].sample(slot.sim)
                if results[i] is None:
                    running[i] = (ep, obs[i], pilot)
                    continue
                done.append((ep, self._row(slot, results[i], self.logs[i], ep)))
                del running[i]
                if pending:
                    ep, seed = pending.pop(0)
                    running[i] = (ep, *self._start(i, seed))
        return done

    def close(self) -> None:
        self.batch.close()


    def _row(self, slot: SailingEpisode, result: EpisodeResult, log: TrackLog,
             ep: int) -> EpisodeResult:
        """One finished episode's record, completed from its simulator (before the slot is
        reset) and its tracks: its encounters judged, its path over the route's."""
        sim = slot.sim
        tracks = log.tracks(sim)
        judgement = judge(tracks, sim.config.colreg)
        if self.render is not None and ep == 0:
            from ..render import encounter_picture

            encounter_picture(sim.harbour, tracks, judgement,
                              self.render / f"{case_label(self.case).replace('/', '_')}.png",
                              f"{case_label(self.case)}, episode 0: {result.outcome}")
        ratio = (log.path_length() / self.route_length(sim) if result.outcome == "arrival"
                 else math.nan)
        return replace(result, judgement=judgement, path_ratio=ratio)
