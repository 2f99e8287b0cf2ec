"""Episodes of case files as training sails them: the harbour, the own ship's route task
and, with self-play, the case-driven neighbours as further agents.

:class:`SailingEpisode` is one slot of the vector environment (:class:`.SailingBatch`):
each episode is a case file, which the curriculum chooses. Row 0, the own ship, always
learns, under :func:`.route_transforms` (the problem ``ilfas/HarbourSailingRoute-v0``
publishes). With ``self_play``, rows 1.. are the neighbours the case orchestrator drives:
the same network, each with its case's sub-goal (Formula 10) as goal and the simulator's
reward (step + progress to the sub-goal; a done case counts as arrival; collision).
Without it, the scripted waypoint follower sails them.

Ends, per row: the own ship's end ends every row. Its arrival, collision, grounding,
leaving the map or stall *terminate* it; its timeout *truncates* it, as it does every
neighbour still sailing when the own ship's episode ends, so learners bootstrap from the
value of the last observation there (Gymnasium's ``truncated``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..cases.files import is_case_file, load_case_file
from ..config import Config
from ..cosim.orders import KEEP
from ..cosim.scenario import find_scenario, load_scenario
from ..cosim.world import Harbour
from .harbour import ControlFactory, HarbourSim
from .observation import obs_size
from .traffic import CaseTraffic
from .wrappers import Transform, route_transforms

if TYPE_CHECKING:
    from ..colreg import Judgement

TRUNCATING = ("timeout",)  # outcomes that cut an episode short rather than end it


@dataclass
class EpisodeResult:
    """How one episode of the own ship ended: the one record every path reports, training's
    slots (with the return), ``run`` and the bus's sim node (with the episode's number,
    seed, times and recording), and ``eval`` (with its encounters judged and its path)."""

    case: str
    outcome: str
    steps: int
    lane_compliance: float
    min_distance: float
    speed_actions: int
    steering_actions: int
    sim_time: float = 0.0
    ret: float | None = None  # the own ship's return, under the route task's transforms
    mission_name: str = ""  # which of the case's own missions (see CaseTraffic.mission_name)
    episode: int = 0
    seed: int = 0
    wall_time: float = 0.0
    recording: str | None = None
    outcomes: dict[str, str | None] = field(default_factory=dict)  # every ship's end
    contact: dict | None = None  # a collision: with whom, the encounter, both speeds
    tag: object = None  # the curriculum's Episode this was run for
    recreation_time: float = 0.0  # s in the recreation zone
    helm_reversals: int = 0  # steering orders the other way from the last
    helm_held: int = 0  # orders the other way that the helm's hold did not obey
    path_ratio: float = math.nan  # eval, an arrival: path sailed over the no-traffic route
    judgement: Judgement | None = None  # eval: every encounter judged by the rules

    @property
    def reversals_per_minute(self) -> float:
        return self.helm_reversals / (self.sim_time / 60.0) if self.sim_time else 0.0

    @classmethod
    def of(cls, sim: HarbourSim, case: str, outcome: str, steps: int,
           **more: object) -> EpisodeResult:
        """The record of ``sim``'s episode as it stands, its own ship's metrics."""
        m = sim.metrics.summary(0)
        dists = list(m["min_distance"].values())
        return cls(case, outcome, steps, m["lane_compliance"],
                   min(dists) if dists else math.inf, m["speed_actions"],
                   m["steering_actions"], sim_time=sim.execution.time,
                   outcomes=dict(zip(sim.ids, sim.outcome)), contact=sim.contacts[0],
                   recreation_time=m["recreation_zone_time"],
                   helm_reversals=m["helm_reversals"], helm_held=m["helm_held"], **more)


class PlainTraffic:
    """A plain ``[[ships]]`` scenario run as a case is: its neighbours keep their targets."""

    mission_name = ""

    def __init__(self, sim: HarbourSim) -> None:
        self.sim = sim

    def reset(self, seed: int, mission: int | None = None) -> np.ndarray:
        return self.sim.reset(seed)

    def neighbour_actions(self, observations: np.ndarray | None) -> np.ndarray:
        return np.full((len(self.sim.ids), 2), KEEP, int)


def load_traffic(case: str | Path, config: Config, harbour: Harbour,
                 control: ControlFactory | None = None) -> CaseTraffic | PlainTraffic:
    """The traffic of a case file (name or path), or of a plain ``[[ships]]`` scenario."""
    path = find_scenario(case)
    if is_case_file(path):
        return CaseTraffic(load_case_file(path, harbour), config, control=control)
    return PlainTraffic(HarbourSim(config, harbour, load_scenario(path, harbour), control))


class SailingEpisode:
    """One slot's episodes. ``max_agents`` pads the agent rows of small cases."""

    def __init__(self, config: Config, harbour: Harbour, self_play: bool = False,
                 max_agents: int = 1,
                 transforms: Callable[[], list[Transform]] = route_transforms,
                 control: ControlFactory | None = None) -> None:
        self.config, self.harbour, self.self_play = config, harbour, self_play
        self.control = control
        self.max_agents = max_agents if self_play else 1
        self.transforms = transforms()
        self._traffic: dict[str, CaseTraffic] = {}
        self.traffic: CaseTraffic | None = None
        self.rows = np.zeros(0, int)
        self._obs = np.zeros((self.max_agents, obs_size(config)), np.float32)

    @property
    def sim(self) -> HarbourSim:
        return self.traffic.sim

    def traffic_of(self, name: str) -> CaseTraffic | PlainTraffic:
        """The traffic of case ``name``, built on first use and kept."""
        if name not in self._traffic:
            self._traffic[name] = load_traffic(name, self.config, self.harbour, self.control)
        return self._traffic[name]

    def reset(self, case: str, seed: int, mission: int | None = None,
              rewards: dict[str, float] | None = None) -> np.ndarray:
        """The first observations (max_agents, obs); rows past the case's ships are zero.
        ``mission``: which of the case's own missions (None: the case draws one).
        ``rewards``: ``[rewards]`` keys that differ in this episode (a curriculum stage's)."""
        self.traffic = self.traffic_of(case)
        sim = self.sim
        sim.rewards = replace(self.config.rewards, **rewards) if rewards else self.config.rewards
        obs = self.traffic.reset(seed, mission)
        rows = [0]
        if self.self_play:
            rows += [int(k) for k in np.flatnonzero(sim.scripted)][:self.max_agents - 1]
        self.rows = np.array(rows, int)
        self.ret, self.steps, self.case = 0.0, 0, case
        info = {"outcome": None}
        for t in self.transforms:
            t.reset(sim, 0, obs[0], info)
        return self._rows_of(obs)

    def _rows_of(self, obs: np.ndarray) -> np.ndarray:
        out = self._obs.copy()
        out[:len(self.rows)] = obs[self.rows]
        return out

    @property
    def heading_steps(self) -> np.ndarray:
        """(max_agents,) each agent row's vessel's heading step [rad] (padding: own's)."""
        out = np.full(self.max_agents, self.sim.heading_step[0])
        out[:len(self.rows)] = self.sim.heading_step[self.rows]
        return out

    @property
    def valid(self) -> np.ndarray:
        """Rows that are agents still sailing."""
        v = np.zeros(self.max_agents, bool)
        v[:len(self.rows)] = self.sim.active[self.rows]
        return v

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  np.ndarray, EpisodeResult | None]:
        """:meth:`order`, the decision period's physics, :meth:`settle`."""
        self.order(actions)
        self.sim.sail()
        return self.settle()

    def order(self, actions: np.ndarray) -> None:
        """The agents' actions (max_agents, 2), the scripted follower's for the others."""
        sim = self.sim
        self._before = sim.active[self.rows].copy()
        full = self.traffic.neighbour_actions(None)
        full[self.rows] = actions[:len(self.rows)]
        sim.order(full)

    def settle(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                              EpisodeResult | None]:
        """(obs, rewards, terminated, truncated) per row, and the own ship's result when
        its episode ended (else None)."""
        sim, before = self.sim, self._before
        obs, rewards, _ = sim.settle()
        info = {"sailing": bool(before[0]), "goal_progress": float(sim.goal_progress[0]),
                "outcome": sim.outcome[0]}
        reward = float(rewards[0])
        for t in self.transforms:
            reward = t.step(sim, 0, obs[0], reward, info)
        rewards[0] = reward
        n = len(self.rows)
        out_r = np.zeros(self.max_agents)
        out_r[:n] = np.where(before, rewards[self.rows], 0.0)
        ended = np.zeros(self.max_agents, bool)
        ended[:n] = before & ~sim.active[self.rows]
        own_over = not sim.active[0]
        if own_over:
            ended[:n] |= before  # the episode ends for every agent
        cut = np.zeros(self.max_agents, bool)
        for j in np.flatnonzero(ended):
            outcome = sim.outcome[self.rows[j]]
            cut[j] = outcome is None or outcome in TRUNCATING
        self.ret += float(out_r[0])
        self.steps += 1
        result = None
        if own_over:
            result = EpisodeResult.of(sim, self.case, sim.outcome[0] or "timeout", self.steps,
                                      ret=self.ret, mission_name=self.traffic.mission_name)
        return self._rows_of(obs), out_r, ended & ~cut, ended & cut, result

    def close(self) -> None:
        for t in self._traffic.values():
            t.sim.close()
