"""Running episodes of a case: the loop shared by the in-process runner and the sim node.

One episode: draw the case's ships for the seed, reset, then each decision hand the agents
the observations, record the step while they think, take their actions and step.
:class:`Agents` is where the actions come from, the only difference between the paths: in
this process (:class:`LocalAgents`: the own-ship policy and the scripted follower called
directly) or over the bus (``bus.simulator.RemoteAgents``), where recording while the
policies think hides its cost. :func:`sail` is the loop as a generator that yields while the
agents think, so the bus's simulator can keep several episodes in flight and step one while
the nodes think about another; :func:`run_episode` sails one to its end. The summary is what
``ilfas-cosim run`` prints per episode.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Generator
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from .envs.episode import EpisodeResult
from .envs.harbour import HarbourSim
from .envs.traffic import CaseTraffic
from .errors import WriterDied
from .policies import check_policy, keep_actions, make_pilot

if TYPE_CHECKING:
    from .config import Config


class Agents(Protocol):
    def begin(self, episode: int, seed: int) -> None: ...
    def observe(self, step: int, obs: np.ndarray) -> None: ...
    def actions(self, step: int) -> np.ndarray: ...


class EpisodeObserver(Protocol):
    """What watches an episode decision by decision (the recorder: :class:`.Recorder`, or
    one :class:`.RecorderSlot` of it): :meth:`start` after the reset, :meth:`step` with each
    decision's state as it stands (the observations the agents were handed, the actions and
    rewards that led to it, the case's events), :meth:`end` with the summary. It only
    watches: nothing it does changes the episode. The execution's own observers
    (:class:`.Observer`) see the co-simulation between decisions instead."""

    def start(self, sim: HarbourSim, case_name: str, episode: int, seed: int,
              case_text: str, config: Config) -> Path | None: ...
    def step(self, sim: HarbourSim, step: int, obs: np.ndarray, actions: np.ndarray,
             rewards: np.ndarray, events: list[dict]) -> None: ...
    def end(self, summary: dict) -> Path | None: ...


class LocalAgents:
    """The own ship's pilot (``policy``: scripted, keep or a checkpoint) and the neighbours'
    scripted follower, in this process."""

    def __init__(self, traffic: CaseTraffic, policy: str = "scripted") -> None:
        self.traffic, self.policy = traffic, check_policy(policy, traffic.sim.config)
        self.pilot = None
        self._obs: np.ndarray | None = None

    def begin(self, episode: int, seed: int) -> None:
        sim = self.traffic.sim
        self.pilot = make_pilot(self.policy, sim.harbour, sim.scenario,
                                self.traffic.case_file.own.vessel.service_speed, sim.config)

    def observe(self, step: int, obs: np.ndarray) -> None:
        self._obs = obs

    def actions(self, step: int) -> np.ndarray:
        sim = self.traffic.sim
        actions = self.traffic.neighbour_actions(self._obs)
        actions[0] = self.pilot.act(self._obs, sim.execution.states, sim.execution.targets)
        return actions


def summarise(traffic: CaseTraffic, episode: int, seed: int, steps: int, wall: float,
              path: Path | None = None, outcome: str | None = None) -> EpisodeResult:
    sim = traffic.sim
    return EpisodeResult.of(sim, traffic.case_file.name, outcome or sim.outcome[0] or "running",
                            steps, episode=episode, seed=seed, wall_time=wall,
                            recording=str(path) if path else None,
                            mission_name=traffic.mission_name)


class AgentLost(Exception):
    """The agents stopped answering (a policy or orchestrator process is gone)."""

    def __init__(self, outcome: str, detail: str) -> None:
        super().__init__(detail)
        self.outcome = outcome


def sail(traffic: CaseTraffic, agents: Agents, episode: int, seed: int,
         recorder: EpisodeObserver | None = None,
         progress: Callable[[int, HarbourSim], None] | None = None
         ) -> Generator[int, None, EpisodeResult]:
    """One episode until the own ship ends (arrival, collision, ..., timeout). Each decision
    step it yields twice: once the agents have its observations (the bus sends them then),
    and once it has recorded the step while they think; resumed, it takes their actions.
    Returns (``StopIteration.value``) the episode's summary."""
    t0 = time.perf_counter()
    sim = traffic.sim
    try:
        obs = traffic.reset(seed)
    except AgentLost as e:  # lost before the first step: nothing to record
        return summarise(traffic, episode, seed, 0, time.perf_counter() - t0, None, e.outcome)
    agents.begin(episode, seed)
    path = None
    if recorder is not None:
        path = recorder.start(sim, traffic.case_file.name, episode, seed,
                              traffic.case_file.text, sim.config)
    n = len(sim.ids)
    step, outcome = 0, None
    actions, rewards = keep_actions(n), np.zeros(n)  # row 0: no decision led to it
    try:
        while True:
            running = bool(sim.active[0])
            if running:
                agents.observe(step, obs)
                yield step  # the observations are handed over (the bus: sent)
            if recorder is not None:  # step k as it stands, while the agents think
                recorder.step(sim, step, obs, actions, rewards, traffic.orchestrator.drain())
            if not running:
                break
            yield step  # the agents think
            actions = agents.actions(step)
            obs, rewards, _ = sim.step(actions)
            step += 1
            if progress is not None:
                progress(step, sim)
    except AgentLost as e:
        outcome = e.outcome
    except WriterDied:  # stop now, recorded to here: the recorder finishes the file itself
        outcome = "recorder_lost"
    summary = summarise(traffic, episode, seed, step, time.perf_counter() - t0, path, outcome)
    if recorder is not None:
        recorder.end({"case": summary.case, "episode": episode, "seed": seed,
                      "outcome": summary.outcome, "steps": step, "sim_time": summary.sim_time,
                      "outcomes": summary.outcomes, "contact": summary.contact,
                      "complete": True})
    return summary


def run_episode(traffic: CaseTraffic, agents: Agents, episode: int, seed: int,
                recorder: EpisodeObserver | None = None,
                progress: Callable[[int, HarbourSim], None] | None = None) -> EpisodeResult:
    """One episode until the own ship ends, the agents answering as soon as asked."""
    episode_loop = sail(traffic, agents, episode, seed, recorder, progress)
    while True:
        try:
            next(episode_loop)
        except StopIteration as done:
            return done.value
