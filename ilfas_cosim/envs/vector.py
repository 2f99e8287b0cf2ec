"""N episodes in one process: the vector environment training and evaluation run.

:class:`SailingBatch` holds ``num_envs`` slots (:class:`.SailingEpisode`), each an episode
of its own case file, seed and curriculum stage. One decision of the batch: every slot's
orders, then the decision period's physics of every hull, autopilot and environment
instance of every slot in one C call per control period
(:class:`~ilfas_cosim.fmi.stepper.StepperBatch`), then every slot's sensors, rewards and
ends. The policy acts on all slots' rows at once, so its per-call overhead is paid once
per decision of the batch, not once per episode. Slots are independent: each episode's
floats are those it would have alone (a test holds them to it). With ``self_play`` each
slot's rows are every agent of its case, as ``parallel_env`` has them: the batched
multi-agent form, (num_envs, max_agents, ...) arrays, rows past a case's ships padded.

:class:`HarbourSailingVectorEnv` is the batch as a Gymnasium ``VectorEnv`` of one case for
the single agent (``gym.make_vec("ilfas/HarbourSailingRoute-v0", num_envs=8)``), with
Gymnasium 1.x's next-step autoreset: the step after an episode's end resets that slot,
ignores its action and returns its first observation with reward 0. Under ``[simulation]
course_orders`` its actions are course orders, turned into helm orders by a helmsman per
slot (:mod:`.helmsman`), as the single env's ``gym.make`` does.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from ..config import Config, load_config
from ..cosim.world import Harbour, load_harbour
from ..errors import ConfigError
from ..fmi.stepper import StepperBatch
from .episode import EpisodeResult, SailingEpisode
from .harbour import ControlFactory
from .helmsman import helmsman_for
from .observation import obs_size
from .wrappers import Transform, route_transforms


class SailingBatch:
    """``num_envs`` :class:`.SailingEpisode` slots stepped together."""

    def __init__(self, config: Config, harbour: Harbour, num_envs: int,
                 self_play: bool = False, max_agents: int = 1,
                 transforms: Callable[[], list[Transform]] = route_transforms,
                 control: ControlFactory | None = None) -> None:
        if not isinstance(num_envs, int | np.integer) or num_envs <= 0:
            raise ConfigError(f"num_envs = {num_envs!r}: a vector environment needs at least "
                              "one episode slot; give a whole number >= 1")
        self.config = config
        self.slots = [SailingEpisode(config, harbour, self_play, max_agents, transforms,
                                     control) for _ in range(int(num_envs))]
        self.max_agents = self.slots[0].max_agents
        self._physics = StepperBatch()

    @property
    def num_envs(self) -> int:
        return len(self.slots)

    def reset_slot(self, i: int, case: str, seed: int, mission: int | None = None,
                   rewards: dict[str, float] | None = None) -> np.ndarray:
        return self.slots[i].reset(case, seed, mission, rewards)

    @property
    def valid(self) -> np.ndarray:
        """(num_envs, max_agents): rows that are agents still sailing."""
        return np.stack([s.valid for s in self.slots])

    def step(self, actions: np.ndarray, slots: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                        list[EpisodeResult | None]]:
        """``actions`` (num_envs, max_agents, 2); returns (obs, rewards, terminated,
        truncated) as (num_envs, max_agents, ...) and each slot's result (None while its
        episode goes on). A slot whose episode ended must be reset before it steps again;
        ``slots`` (num_envs,) bool: step only these (the rest return zeros and None)."""
        chosen = range(self.num_envs) if slots is None else np.flatnonzero(slots)
        live = [self.slots[i] for i in chosen]
        for i, s in zip(chosen, live):
            s.order(actions[i])
        sims = [s.sim for s in live]
        if sims:
            h = self.config.simulation.step
            algorithms = [sim.execution.algorithm for sim in sims]
            for k, n in enumerate(sims[0].periods):  # one config: every slot's alike
                for sim in sims:
                    sim.execution.manipulate(None if k == 0 else (sim.control,))
                self._physics.run(algorithms, n, h)
                for sim in sims:
                    sim.execution.stepped(n)
        width = obs_size(self.config)
        A = self.max_agents
        obs = np.zeros((self.num_envs, A, width), np.float32)
        rewards = np.zeros((self.num_envs, A))
        terminated = np.zeros((self.num_envs, A), bool)
        truncated = np.zeros((self.num_envs, A), bool)
        results: list[EpisodeResult | None] = [None] * self.num_envs
        for i, s in zip(chosen, live):
            obs[i], rewards[i], terminated[i], truncated[i], results[i] = s.settle()
        return obs, rewards, terminated, truncated, results

    def close(self) -> None:
        for s in self.slots:
            s.close()


class HarbourSailingVectorEnv(VectorEnv):
    """``num_envs`` episodes of ``case`` for its own ship, as a Gymnasium ``VectorEnv``.

    Spaces, rewards and ends are those of ``ilfas/HarbourSailingRoute-v0`` (``route=True``,
    the problem ``ilfas-cosim train`` solves) or of ``ilfas/HarbourSailing-v0``
    (``route=False``). ``reset(seed=s)`` seeds every slot's episodes from ``s`` and the
    slot's index, so a run is repeated bit for bit by its seed. ``infos`` holds
    ``outcome`` per slot ("" while sailing) and, for an episode that ended, its
    ``episode`` return and length (``_outcome`` / ``_episode`` mark the slots that have
    them, as Gymnasium's vector infos do).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 8, case: str | Path = "inward_2",
                 config: Config | str | Path | None = None, route: bool = True) -> None:
        cfg = config if isinstance(config, Config) else load_config(config)
        self.case = str(case)
        self.batch = SailingBatch(cfg, load_harbour(cfg.world.map), num_envs,
                                  transforms=route_transforms if route else list)
        self.num_envs = self.batch.num_envs
        self.batch.slots[0].traffic_of(self.case)  # a bad case name fails now, in one line
        width = obs_size(cfg)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (width,), np.float32)
        self.single_action_space = spaces.MultiDiscrete([3, 3])
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space,
                                                              self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space,
                                                         self.num_envs)
        self._rngs: list[np.random.Generator] = []
        self._needs_reset = np.zeros(self.num_envs, bool)
        self._obs = np.zeros((self.num_envs, width), np.float32)
        self.helmsman = helmsman_for(cfg, np.ones(self.num_envs))  # steps: each episode's

    def _start(self, i: int) -> np.ndarray:
        seed = int(self._rngs[i].integers(2**31))
        obs = self.batch.reset_slot(i, self.case, seed)[0]
        if self.helmsman is not None:  # back on the track, with this episode's ship
            self.helmsman.reset(i, heading_step=self.batch.slots[i].heading_steps[0])
        return obs

    def reset(self, *, seed: int | list[int] | None = None,
              options: dict | None = None) -> tuple[np.ndarray, dict]:
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % 2**31)
        seeds = seed if isinstance(seed, list | tuple) else [[seed, i]
                                                             for i in range(self.num_envs)]
        if len(seeds) != self.num_envs:
            raise ConfigError(f"reset(seed=[...]) gives {len(seeds)} seeds for "
                              f"{self.num_envs} episodes; give one per episode or one int")
        self._rngs = [np.random.default_rng(s) for s in seeds]
        for i in range(self.num_envs):
            self._obs[i] = self._start(i)
        self._needs_reset[:] = False
        if self.helmsman is not None:
            self.helmsman.observe(self._obs)
        return self._obs.copy(), {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  np.ndarray, dict]:
        if not self._rngs:
            raise gym.error.ResetNeeded("call reset() before step()")
        a = np.asarray(actions).reshape(self.num_envs, 1, 2)
        if self.helmsman is not None:  # course orders -> helm orders (resetting slots' unused)
            a = self.helmsman.orders(a[:, 0], self._obs)[:, None, :]
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, bool)
        truncated = np.zeros(self.num_envs, bool)
        outcome = np.full(self.num_envs, "", object)
        ret, length = np.zeros(self.num_envs), np.zeros(self.num_envs, int)
        resetting = self._needs_reset.copy()
        stepping = ~resetting
        if stepping.any():
            obs, r, term, trunc, results = self.batch.step(a, stepping)
            for i in np.flatnonzero(stepping):
                self._obs[i] = obs[i, 0]
                rewards[i], terminated[i], truncated[i] = r[i, 0], term[i, 0], trunc[i, 0]
                if results[i] is not None:
                    outcome[i] = results[i].outcome
                    ret[i], length[i] = results[i].ret, results[i].steps
        for i in np.flatnonzero(resetting):
            self._obs[i] = self._start(i)
        if self.helmsman is not None:
            self.helmsman.observe(self._obs)
        self._needs_reset = stepping & (terminated | truncated)
        ended = outcome != ""
        infos = {"outcome": outcome, "_outcome": ended,
                 "episode": {"r": ret, "l": length}, "_episode": ended}
        return self._obs.copy(), rewards, terminated, truncated, infos

    def close_extras(self, **kwargs: object) -> None:
        self.batch.close()


def make_vector(num_envs: int = 8, **kwargs: object) -> HarbourSailingVectorEnv:
    """``gym.make_vec``'s entry point for ``ilfas/HarbourSailingRoute-v0``."""
    return HarbourSailingVectorEnv(num_envs, **kwargs)


def make_plain_vector(num_envs: int = 8, **kwargs: object) -> HarbourSailingVectorEnv:
    """``gym.make_vec``'s entry point for ``ilfas/HarbourSailing-v0``."""
    return HarbourSailingVectorEnv(num_envs, route=False, **kwargs)
