"""What Sailing learns on: a case's traffic, the Mission layer, and the learning agents.

:class:`SailingTask` runs the episodes of one worker. Each episode is a case file, which the
curriculum chooses. The autonomous ship (row 0) always learns. Its goal features come from
the Mission layer's route (the next waypoint), and its reward scores progress along that
route rather than the straight line to the destination. With ``self_play``, the
case-driven neighbours are learning agents too: the same network, each with its case's
sub-goal (Formula 10), and their own rewards. Without it, the scripted waypoint follower
sails them.

- Row 0, the own ship. Observation: Formula 1, with the goal at the route's look-ahead point.
  Reward per decision: step + progress × metres gained along the route, plus arrival and
  collision, plus ``route_heading`` × the radians by which the target heading came nearer
  the bearing of the look-ahead point. That last term is potential-based shaping (Ng et
  al. 1999: it leaves the best policy as it was): a steering decision's effect on progress
  shows only tens of decisions later, while this credits it at once.
- Rows 1.., the neighbours (self-play). Observation: Formula 1, with the goal at the case's
  sub-goal. Reward: the simulator's (step + progress to the sub-goal), where a done case
  counts as arrival, plus collision.

Episode end: the own ship's (arrival, collision, grounding, leaving the map, timeout), and
in training also ``stalled``: less than ``stall_distance`` metres gained along the route in
``stall_time`` decisions. Such an episode ends with the collision penalty. A ship that has
learnt to stop short of danger would otherwise fill the rest of the step budget with
timeouts, and stopping would look safe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..cases.model import load_case_file
from ..cases.traffic import CaseTraffic
from ..config import Config
from ..cosim.scenario import ShipSpec
from ..cosim.world import Harbour
from .mission import GOAL_SLICE, Mission, MissionLayer, RoutePlanner, lookahead_of, reach_of


@dataclass
class EpisodeResult:
    case: str
    outcome: str
    steps: int
    ret: float
    lane_compliance: float
    min_distance: float
    speed_actions: int
    steering_actions: int
    tag: object = None  # the curriculum's Episode this was run for
    mission_name: str = ""  # which of the case's own missions (see CaseTraffic.mission_name)


def own_mission_of(own: ShipSpec) -> Mission:
    """The own ship's mission in a case: enter (its goal lies further north, in the
    harbour) or depart, to its goal."""
    kind = "enter" if own.goal[0] > own.start[0] else "depart"
    return Mission(kind, (tuple(float(x) for x in own.goal),))


class SailingTask:
    """One worker's simulation. ``max_agents`` pads the agent rows of small cases."""

    def __init__(self, config: Config, harbour: Harbour, self_play: bool = False,
                 max_agents: int = 1, planner: RoutePlanner | None = None,
                 stall_time: int = 120, stall_distance: float = 30.0,
                 control: str | None = None) -> None:
        self.config, self.harbour, self.self_play = config, harbour, self_play
        self.control = control
        self.stall_time, self.stall_distance = stall_time, stall_distance
        self.max_agents = max_agents if self_play else 1
        self.mission = MissionLayer(harbour, planner)
        self._traffic: dict[str, CaseTraffic] = {}
        self.traffic: CaseTraffic | None = None
        self.rows = np.zeros(0, int)

    def _case(self, name: str) -> CaseTraffic:
        if name not in self._traffic:
            self._traffic[name] = CaseTraffic(load_case_file(name, self.harbour), self.config,
                                              self.harbour, control=self.control)
        return self._traffic[name]

    def reset(self, case: str, seed: int, mission: int | None = None,
              rewards: dict[str, float] | None = None) -> np.ndarray:
        """The first observations (max_agents, obs); rows past the case's ships are zero.
        ``mission``: which of the case's own missions (None: the case draws one).
        ``rewards``: ``[rewards]`` keys that differ in this episode (a curriculum stage's)."""
        self.traffic = self._case(case)
        sim = self.traffic.sim
        sim.rewards = replace(self.config.rewards, **rewards) if rewards else self.config.rewards
        obs = self.traffic.reset(seed, mission)
        own = sim.scenario.ships[0]
        self.mission.routes.clear()
        self.mission.start(0, sim.execution.states[0], own_mission_of(own),
                           reach=reach_of(own.vessel),
                           lookahead=lookahead_of(own.vessel))
        rows = [0]
        if self.self_play:
            rows += [int(k) for k in np.flatnonzero(sim.scripted)][:self.max_agents - 1]
        self.rows = np.array(rows, int)
        self.ret = 0.0
        self.steps = 0
        self.case = case
        self._gained = np.zeros(self.stall_time)
        out = self._observe(obs)
        self._off_route = self._off_route_of(out)
        return out

    @staticmethod
    def _off_route_of(obs: np.ndarray) -> float:
        """|bearing of the own ship's look-ahead point off its target heading| [rad]."""
        sin, cos = obs[0, GOAL_SLICE][1:]
        return abs(math.atan2(float(sin), float(cos)))

    def _observe(self, obs: np.ndarray) -> np.ndarray:
        sim = self.traffic.sim
        obs = self.mission.rewrite(obs, sim.execution.states, sim.target_heading)
        out = np.zeros((self.max_agents, sim.obs_size), np.float32)
        out[:len(self.rows)] = obs[self.rows]
        return out

    @property
    def valid(self) -> np.ndarray:
        """Rows that are agents still sailing."""
        v = np.zeros(self.max_agents, bool)
        v[:len(self.rows)] = self.traffic.sim.active[self.rows]
        return v

    def step(self, actions: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, EpisodeResult | None]:
        """Apply the learning agents' actions (max_agents, 2); returns (obs, rewards, dones,
        result or None when the episode goes on)."""
        sim = self.traffic.sim
        before = sim.active[self.rows].copy()
        full = self.traffic.neighbour_actions(None)
        full[self.rows] = actions[:len(self.rows)]
        goal0 = sim.goals[0].copy()
        p0 = sim.execution.states[0, :2].copy()
        obs, rewards, _ = sim.step(full)
        # own ship: progress along the route instead of towards the destination
        straight = np.hypot(*(goal0 - p0)) - np.hypot(*(goal0 - sim.execution.states[0, :2]))
        route = self.mission.update(sim.execution.states)[0]
        r = sim.rewards
        if before[0]:
            rewards[0] += r.progress * (route - straight)
        self._gained[self.steps % self.stall_time] = route
        stalled = (sim.active[0] and self.steps >= self.stall_time
                   and self._gained.sum() < self.stall_distance)
        if stalled:  # ends the episode here, as a failure
            sim.active[0] = False
            sim.outcome[0] = "stalled"
            rewards[0] += r.collision
        out = self._observe(obs)
        off_route = self._off_route_of(out)
        if before[0]:
            rewards[0] += r.route_heading * (self._off_route - off_route)
        self._off_route = off_route
        out_r = np.zeros(self.max_agents)
        out_r[:len(self.rows)] = np.where(before, rewards[self.rows], 0.0)
        dones = np.zeros(self.max_agents, bool)
        dones[:len(self.rows)] = before & ~sim.active[self.rows]
        self.ret += float(out_r[0])
        self.steps += 1
        result = None
        if not sim.active[0]:
            dones[:len(self.rows)] |= before  # the episode ends for every agent
            m = sim.metrics.summary(0)
            dists = list(m["min_distance"].values())
            result = EpisodeResult(self.case, sim.outcome[0] or "timeout", self.steps,
                                   self.ret, m["lane_compliance"],
                                   min(dists) if dists else float("inf"),
                                   m["speed_actions"], m["steering_actions"],
                                   mission_name=self.traffic.mission_name)
        return out, out_r, dones, result

    def close(self) -> None:
        for t in self._traffic.values():
            t.sim.close()

