"""Gymnasium and PettingZoo environments of the Sailing layer.

``ilfas/HarbourSailing-v0`` (Gymnasium): the autonomous ship ``own`` is the agent among the
ships of a case file (``case="inward_2"``, the default) or a plain ``[[ships]]`` scenario.
Neighbours are driven by ``neighbour_policy``; by default that is the case file's scripted
waypoint follower, which sails each neighbour's case (a plain scenario's neighbours keep
their targets). ``parallel_env(case=...)`` (PettingZoo ParallelEnv): every ship is an agent,
and the case orchestrator still hands the neighbours their sub-goals (self-play).

## Action Space
``MultiDiscrete([3, 3])``: speed (0 up, 1 keep, 2 down) by the vessel's speed step, and
heading (0 left, 1 keep, 2 right) by its heading step (paper Formula 2). The targets go to the
PID autopilot (the named stand-in for the Control layer). With ``[simulation] helm_hold``
(off by default), a heading order the other way within that many seconds of the ship's
last heading order is not obeyed (the heading is kept). With ``[simulation] course_orders``
(on in the project's ``config.toml``) the heading choice names a course instead: it moves
the course offset, in heading steps off the bearing of the goal block's point (the track
under the route wrappers), and a helmsman (:class:`.helmsman.CourseOrders`, put outermost
by ``gym.make``; built into the vector and parallel envs) turns it into these helm orders.

## Observation Space
``Box(-inf, inf, (22 + 7 k + rays (+ 2 k) (+ 1) (+ 1),), float32)`` (paper Formula 1; the layout
is ``envs/observation.py``'s, the one place it is written):

| index | observation | unit |
| --- | --- | --- |
| 0-1 | own north, east / 1000 | km |
| 2-4 | u, v, 10 r (through the water) | m/s, m/s, 0.1 rad/s |
| 5-6 | sin, cos heading | - |
| 7-9 | target speed, sin/cos target heading relative to the bow | m/s, - |
| 10-18 | current N/E, wind speed, sin/cos wind_from, Hs, Tp/10, sin/cos wave_from | SI |
| 19-21 | goal distance / 1000, sin/cos goal bearing relative to the target heading | km, - |
| 22.. | per tracked ship (k nearest): body x, y, vx, vy, CPA, TCPA, present | km, m/s, km, 100 s |
| next rays | LiDAR ranges / max range, from the bow clockwise | - |
| next 2 k | with ``[sensors] duties``: per tracked ship, give-way / stand-on duty held | 0 or 1 |
| next | with ``[simulation] helm_hold``: last heading side x share of the hold left | -1..1 |
| last | with ``[simulation] course_orders``: the named course off the track (the | rad/pi |
| | helmsman writes it; the bare class leaves it 0) | |

## Rewards
Per decision: ``step`` + ``progress`` x metres gained towards the goal + ``close_quarters``
x the worst CPA/TCPA collision risk, at least 1 - distance / ``cpa_limit`` (between centres,
or between the hulls with ``cpa_between_hulls = 1``) (+ optional rule
penalties, off by default: ``wrong_lane``, ``recreation_zone``, and ``control_action`` per
changed speed or heading order); ``arrival`` on reaching the goal, ``collision`` on touching
a ship or a structure or on leaving the map.

## Episode End
Termination: arrival (within ``arrival_radius``), collision, grounding, leaving the map.
Truncation: ``[simulation] max_time``. ``info["outcome"]`` gives the reason (under
``ilfas/HarbourSailingRoute-v0`` also ``stalled``, a termination), ``info["sailing"]`` whether
the agent sailed this decision, ``info["goal_progress"]`` the metres it gained towards its
goal, and
``info["metrics"]`` the human-rule metrics (lane compliance, recreation-zone time, minimum
distance to every other ship, control actions: the orders that changed the target speed
or heading). A collision with a ship adds ``info["contact"]``: the ship touched, the
encounter in COLREG terms (``cosim.encounters``) and both speeds over ground.

## Wrappers, ids and the vector environment
``ilfas/HarbourSailingRoute-v0`` is this env under :func:`.wrappers.route_task`: the Mission
layer's route goal and progress, the stall limit and the route-heading shaping, i.e. the
problem ``ilfas-cosim train`` solves (``envs/wrappers.py`` tables them). Both ids have a
vector form, ``gym.make_vec(id, num_envs=N)`` (:class:`.vector.HarbourSailingVectorEnv`):
N episodes in one process, their physics in one C call per decision.

## Version History
- v0: first version; ``info`` gained ``sailing`` and ``goal_progress`` (for the wrappers)
  without changing the problem.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ..config import Config, load_config
from ..cosim.orders import KEEP
from ..cosim.world import load_harbour
from ..errors import ConfigError
from ..render import sim_picture
from .harbour import HarbourSim
from .helmsman import CourseOrders, helmsman_for

if TYPE_CHECKING:
    from .episode import PlainTraffic
    from .traffic import CaseTraffic

TERMINAL = ("arrival", "collision", "grounding", "left_map", "stalled")
OPTIONS = ("case", "config", "agent", "neighbour_policy", "render_mode")


def _sim(case: str | Path,
         config: Config | str | Path | None) -> tuple[HarbourSim, CaseTraffic | PlainTraffic]:
    """The simulation of a case file or a plain ``[[ships]]`` scenario, and its traffic."""
    from .episode import load_traffic

    cfg = config if isinstance(config, Config) else load_config(config)
    traffic = load_traffic(case, cfg, load_harbour(cfg.world.map))
    return traffic.sim, traffic


class HarbourSailingEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, case: str | Path = "inward_2",
                 config: Config | str | Path | None = None, agent: str = "own",
                 neighbour_policy: Callable[[np.ndarray], np.ndarray] | None = None,
                 render_mode: str | None = None, **unknown: object) -> None:
        if unknown:
            raise ConfigError(f"ilfas/HarbourSailing-v0 has no option "
                              f"{', '.join(sorted(unknown))}; its options are "
                              f"{', '.join(OPTIONS)}")
        self.sim, self.traffic = _sim(case, config)
        if agent not in self.sim.ids:
            raise ValueError(f"agent {agent!r} is not a ship of the case; ships: {self.sim.ids}")
        self.agent_index = self.sim.ids.index(agent)
        if neighbour_policy is None:  # a case's scripted follower; a scenario's: keep
            neighbour_policy = self.traffic.neighbour_actions
        self.neighbour_policy = neighbour_policy
        self.render_mode = render_mode
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.sim.obs_size,), np.float32)
        self.action_space = spaces.MultiDiscrete([3, 3])
        self._obs: np.ndarray | None = None

    def reset(self, *, seed: int | None = None,
              options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._obs = self.traffic.reset(int(self.np_random.integers(2**31)))
        return self._obs[self.agent_index].copy(), {}

    def step(self, action: np.ndarray | Sequence[int]
             ) -> tuple[np.ndarray, float, bool, bool, dict]:
        assert self._obs is not None, "call reset() before step()"
        assert self.action_space.contains(np.asarray(action)), f"invalid action {action!r}"
        actions = np.full((len(self.sim.ids), 2), KEEP)
        if self.neighbour_policy is not None:
            actions[:] = self.neighbour_policy(self._obs)
        actions[self.agent_index] = action
        k = self.agent_index
        sailing = bool(self.sim.active[k])
        self._obs, rewards, outcomes = self.sim.step(actions)
        outcome = outcomes[k]
        info = {"outcome": outcome, "sailing": sailing,
                "goal_progress": float(self.sim.goal_progress[k])}
        if outcome is not None:
            info["metrics"] = self.sim.metrics.summary(k)
        if outcome == "collision":
            info["contact"] = self.sim.contacts[k]
        return (self._obs[k].copy(), float(rewards[k]), outcome in TERMINAL,
                outcome == "timeout", info)

    def render(self) -> np.ndarray:
        return sim_picture(self.sim)

    def close(self) -> None:
        self.sim.close()


class HarbourParallelEnv(ParallelEnv):
    """Every ship of the case is an agent; same spaces, rewards and ends as the Gym env."""

    metadata = {"render_modes": ["rgb_array"], "name": "harbour_sailing_v0"}

    def __init__(self, case: str | Path = "inward_2",
                 config: Config | str | Path | None = None,
                 render_mode: str | None = None) -> None:
        self.sim, self.traffic = _sim(case, config)
        self.helmsman = helmsman_for(self.sim.config, self.sim.heading_step)  # every agent's
        self._obs: np.ndarray | None = None
        self.possible_agents = list(self.sim.ids)
        self.agents: list[str] = []
        self.render_mode = render_mode
        self._index = {a: k for k, a in enumerate(self.possible_agents)}

    @functools.cache  # noqa: B019 - spaces are fixed per instance
    def observation_space(self, agent: str) -> spaces.Space:
        return spaces.Box(-np.inf, np.inf, (self.sim.obs_size,), np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Space:
        return spaces.MultiDiscrete([3, 3])

    def reset(self, seed: int | None = None, options: dict | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        rng = np.random.default_rng(seed)
        obs = self._observed(self.traffic.reset(int(rng.integers(2**31))), reset=True)
        self.agents = list(self.possible_agents)
        return ({a: obs[self._index[a]].copy() for a in self.agents},
                {a: {} for a in self.agents})

    def step(self, actions: dict) -> tuple[dict[str, np.ndarray], dict[str, float],
                                           dict[str, bool], dict[str, bool], dict[str, dict]]:
        arr = np.full((len(self.possible_agents), 2), KEEP)
        for a, act in actions.items():
            arr[self._index[a]] = act
        if self.helmsman is not None:
            if self._obs is None:
                raise RuntimeError("parallel_env.step before reset: call reset() first")
            arr = self.helmsman.orders(arr, self._obs)
        obs, rewards, outcomes = self.sim.step(arr)
        obs = self._observed(obs)
        out_obs, out_rew, term, trunc, infos = {}, {}, {}, {}, {}
        for a in self.agents:
            k = self._index[a]
            out_obs[a] = obs[k].copy()
            out_rew[a] = float(rewards[k])
            term[a] = outcomes[k] in TERMINAL
            trunc[a] = outcomes[k] == "timeout"
            infos[a] = {"outcome": outcomes[k]}
            if outcomes[k] is not None:
                infos[a]["metrics"] = self.sim.metrics.summary(k)
            if outcomes[k] == "collision":
                infos[a]["contact"] = self.sim.contacts[k]
        self.agents = [a for a in self.agents if not (term[a] or trunc[a])]
        return out_obs, out_rew, term, trunc, infos

    def _observed(self, obs: np.ndarray, reset: bool = False) -> np.ndarray:
        """Under course orders: each agent's offset written into its row (kept for the
        helmsman's next orders); at a reset every agent starts on its track."""
        if self.helmsman is None:
            return obs
        if reset:
            self.helmsman.reset(heading_step=self.sim.heading_step)
        self._obs = np.array(obs, np.float32)
        self.helmsman.observe(self._obs)
        return self._obs

    def state(self) -> np.ndarray:
        """Global state for centralised critics (COMA): every ship's hull state, flattened."""
        return self.sim.execution.states.astype(np.float32).ravel()

    def render(self) -> np.ndarray:
        return sim_picture(self.sim)

    def close(self) -> None:
        self.sim.close()


def parallel_env(case: str | Path = "inward_2", **kwargs) -> HarbourParallelEnv:
    return HarbourParallelEnv(case=case, **kwargs)


def with_helmsman(env: gym.Env) -> gym.Env:
    """``env`` in :class:`.helmsman.CourseOrders` if its config has course orders (the
    outermost layer: the helmsman reads the goal block the route wrappers write)."""
    return CourseOrders(env) if env.unwrapped.sim.config.simulation.course_orders else env


def make_env(**kwargs: object) -> gym.Env:
    """``gym.make``'s entry point for ``ilfas/HarbourSailing-v0``: :class:`HarbourSailingEnv`,
    with its helmsman under course orders."""
    return with_helmsman(HarbourSailingEnv(**kwargs))


def make_route_env(**kwargs: object) -> gym.Env:
    """``gym.make``'s entry point for ``ilfas/HarbourSailingRoute-v0``: the options of
    ``ilfas/HarbourSailing-v0``, under :func:`.wrappers.route_task` (and the helmsman)."""
    from .wrappers import route_task

    return with_helmsman(route_task(HarbourSailingEnv(**kwargs)))


def __getattr__(name: str) -> type:  # the class as first spelt, with a DeprecationWarning
    if name != "HarborSailingEnv":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn("HarborSailingEnv is the old spelling of HarbourSailingEnv, the same class",
                  DeprecationWarning, stacklevel=2)
    return HarbourSailingEnv
