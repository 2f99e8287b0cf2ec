"""What turns the harbour's Sailing problem into the one ``ilfas-cosim train`` solves.

Four transforms of the agent's observation, reward and episode end, each a Gymnasium
wrapper of :class:`.HarbourSailingEnv` (``TaskWrapper(env, MissionGoal())``) and, the same
objects, applied by the training's vector environment (:class:`.SailingBatch`), so the
published problem and the trained one are one definition:

| transform | changes |
| --- | --- |
| :class:`MissionGoal` | goal block: distance to go along the Mission layer's route and the |
| | bearing of its look-ahead point; reward + ``progress`` x (metres gained along the |
| | route - metres gained straight to the goal) |
| :class:`StallLimit` | terminates as ``outcome = "stalled"``, paid ``collision``, after less |
| | than ``distance`` m gained in ``time`` decisions |
| :class:`RouteShaping` | reward + ``route_heading`` x the radians by which the goal's bearing |
| | off the target heading shrank |
| :class:`RuleBreaches` | at the episode's end, reward + ``rule_breach`` x the encounters the |
| | COLREG judge finds sailed against their rule (off at the default 0) |

``ilfas/HarbourSailingRoute-v0`` is ``ilfas/HarbourSailing-v0`` with all four, in that order
(:func:`route_task`). RouteShaping is potential-based shaping (Ng et al. 1999: it leaves the
best policy as it was): a steering decision's effect on progress shows only tens of
decisions later, and this credits it at once. StallLimit ends, as a failure, an episode in
which a ship that has learnt to stop short of danger would otherwise fill the step budget
with timeouts, so that stopping would look safe.

A transform works on one agent's observation row and reward, with the step's ``info``:
``sailing`` (the agent sailed this decision), ``goal_progress`` (metres gained straight
to its goal) and ``outcome``; :class:`MissionGoal` adds ``route_progress``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np

from ..colreg import judge
from ..cosim.geometry import wrap_pi
from .mission import Mission, MissionLayer, RoutePlanner, lookahead_of, own_mission_of, reach_of
from .observation import GOAL_SLICE
from .tracks import TrackLog

if TYPE_CHECKING:
    from ..cosim.scenario import ShipSpec
    from ..cosim.world import Harbour
    from .harbour import HarbourSim

_PLANNERS: dict[str, RoutePlanner] = {}  # map file -> planner (its grid takes 0.2 s to build)


def planner_for(harbour: Harbour) -> RoutePlanner:
    """The route planner of ``harbour``, built once per map file and process."""
    key = str(harbour.source)
    if key not in _PLANNERS:
        _PLANNERS[key] = RoutePlanner(harbour)
    return _PLANNERS[key]


class Transform:
    """One change to an agent's problem: :meth:`reset` after the episode's reset,
    :meth:`step` after each decision (in place on ``obs``; returns the new reward)."""

    def reset(self, sim: HarbourSim, agent: int, obs: np.ndarray, info: dict) -> None:
        """A new episode; ``obs`` is the agent's first observation row."""

    def step(self, sim: HarbourSim, agent: int, obs: np.ndarray, reward: float,
             info: dict) -> float:
        return reward


class MissionGoal(Transform):
    """The Mission layer: the agent steers for the look-ahead point of its A* route (own
    ship: enter or depart to the case's goal) and is paid for progress along it. The
    learned pilot of ``run`` and the bus's policy node use its :meth:`begin`,
    :meth:`advance` and :meth:`rewrite` on what they are sent, with no simulator."""

    def __init__(self, mission: Mission | None = None) -> None:
        self.mission_override = mission
        self.layer: MissionLayer | None = None

    def begin(self, harbour: Harbour, agent: int, ship: ShipSpec,
              position: np.ndarray) -> None:
        """Plan the route of ``ship`` (row ``agent``) from ``position``."""
        if self.layer is None or self.layer.harbour is not harbour:
            self.layer = MissionLayer(harbour, planner_for(harbour))
        self.layer.routes.clear()
        self.layer.start(agent, position, self.mission_override or own_mission_of(ship),
                         reach=reach_of(ship.vessel), lookahead=lookahead_of(ship.vessel))

    def advance(self, agent: int, states: np.ndarray) -> float:
        """Move the agent along its route; the metres it gained along it."""
        return self.layer.update(states)[agent]

    def rewrite(self, agent: int, obs: np.ndarray, states: np.ndarray,
                target_heading: np.ndarray) -> None:
        """The goal block of ``obs`` (the agent's row): distance still to sail along the
        route to its next destination (when to slow for a berth), and the look-ahead
        point's bearing off the target heading (where to steer, as
        :meth:`.HarbourSim.observe` gives the goal's)."""
        route = self.layer.routes[agent]
        p = states[agent, :2]
        dn, de = route.waypoint - p
        bearing = wrap_pi(math.atan2(de, dn) - target_heading[agent])
        obs[GOAL_SLICE] = (route.to_go(p) / 1000.0, math.sin(bearing), math.cos(bearing))

    def reset(self, sim: HarbourSim, agent: int, obs: np.ndarray, info: dict) -> None:
        states = sim.execution.states
        self.begin(sim.harbour, agent, sim.scenario.ships[agent], states[agent])
        self.rewrite(agent, obs, states, sim.target_heading)

    def step(self, sim: HarbourSim, agent: int, obs: np.ndarray, reward: float,
             info: dict) -> float:
        states = sim.execution.states
        gained = info["route_progress"] = self.advance(agent, states)
        if info["sailing"]:
            reward += sim.rewards.progress * (gained - info["goal_progress"])
        self.rewrite(agent, obs, states, sim.target_heading)
        return reward


class StallLimit(Transform):
    """Ends the episode, as a failure paid ``[rewards] collision``, when the agent has
    gained less than ``distance`` metres (along its route, if it has one) in ``time``
    decisions."""

    def __init__(self, time: int = 120, distance: float = 30.0) -> None:
        self.time, self.distance = time, distance
        self._gained = np.zeros(time)
        self._steps = 0

    def reset(self, sim: HarbourSim, agent: int, obs: np.ndarray, info: dict) -> None:
        self._gained[:] = 0.0
        self._steps = 0

    def step(self, sim: HarbourSim, agent: int, obs: np.ndarray, reward: float,
             info: dict) -> float:
        self._gained[self._steps % self.time] = info.get("route_progress",
                                                         info["goal_progress"])
        stalled = (bool(sim.active[agent]) and self._steps >= self.time
                   and self._gained.sum() < self.distance)
        self._steps += 1
        if stalled:
            sim.active[agent] = False
            sim.outcome[agent] = info["outcome"] = "stalled"
            reward += sim.rewards.collision
        return reward


class RouteShaping(Transform):
    """Pays ``[rewards] route_heading`` per radian by which the goal's bearing off the
    target heading shrank (the goal block's, so after :class:`MissionGoal` the route's)."""

    def reset(self, sim: HarbourSim, agent: int, obs: np.ndarray, info: dict) -> None:
        self._off = self.off_course(obs)

    @staticmethod
    def off_course(obs: np.ndarray) -> float:
        sin, cos = obs[GOAL_SLICE][1:]
        return abs(math.atan2(float(sin), float(cos)))

    def step(self, sim: HarbourSim, agent: int, obs: np.ndarray, reward: float,
             info: dict) -> float:
        off = self.off_course(obs)
        if info["sailing"]:
            reward += sim.rewards.route_heading * (self._off - off)
        self._off = off
        return reward


class RuleBreaches(Transform):
    """Pays ``[rewards] rule_breach`` per encounter the agent (the own ship) did not sail by
    its rule, as :func:`ilfas_cosim.colreg.judge` finds it on the episode's tracks when the
    episode ends (a collision's encounter excepted: ``collision`` pays for that). The
    figure ``eval --suite`` reports, paid where it is decided; off (no tracks kept) at 0."""

    def reset(self, sim: HarbourSim, agent: int, obs: np.ndarray, info: dict) -> None:
        self.log = TrackLog() if sim.rewards.rule_breach and agent == 0 else None
        if self.log is not None:
            self.log.start(sim)

    def step(self, sim: HarbourSim, agent: int, obs: np.ndarray, reward: float,
             info: dict) -> float:
        if self.log is None:
            return reward
        self.log.sample(sim)
        if not sim.active[agent]:
            judged = judge(self.log.tracks(sim), sim.config.colreg)
            breaches = sum(not e.complied and "collision" not in e.failures
                           for e in judged.encounters)
            info["rule_breaches"] = breaches
            reward += sim.rewards.rule_breach * breaches
            self.log = None
        return reward


def route_transforms() -> list[Transform]:
    """The own ship's transforms in training, in their order."""
    return [MissionGoal(), StallLimit(), RouteShaping(), RuleBreaches()]


class TaskWrapper(gym.Wrapper):
    """``transform`` applied to a :class:`.HarbourSailingEnv` (or a wrapper of one)."""

    def __init__(self, env: gym.Env, transform: Transform) -> None:
        super().__init__(env)
        self.transform = transform

    def reset(self, *, seed: int | None = None,
              options: dict | None = None) -> tuple[np.ndarray, dict]:
        obs, info = self.env.reset(seed=seed, options=options)
        base = self.env.unwrapped
        self.transform.reset(base.sim, base.agent_index, obs, info)
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        base = self.env.unwrapped
        reward = self.transform.step(base.sim, base.agent_index, obs, reward, info)
        if info["outcome"] == "stalled" and not terminated:
            terminated, truncated = True, False
            info["metrics"] = base.sim.metrics.summary(base.agent_index)
        return obs, float(reward), terminated, truncated, info


def route_task(env: gym.Env) -> gym.Env:
    """``env`` with :func:`route_transforms` stacked on it."""
    for t in route_transforms():
        env = TaskWrapper(env, t)
    return env
