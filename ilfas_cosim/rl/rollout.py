"""Rollouts: T decisions of a vector environment (:class:`.SailingBatch`) with the current
network.

:class:`Collector` does it in this process: ``num_envs`` episodes at once, one batched
forward pass per decision for all their agent rows. :class:`WorkerPool` runs one collector
per worker process (spawned, one torch thread each), so a 2-core machine collects on both
cores while the learner waits. Every iteration, the learner sends the weights and a list of
curriculum episodes to start. Each worker returns one batch per slot and the episodes it
finished. A slot's episode in progress carries on into the next iteration.

An episode cut short (a timeout, or a neighbour still sailing when the own ship's episode
ended) is *truncated*, not terminated: its last reward gets γ V(last observation) added,
so the return is bootstrapped there instead of treated as the end of the world.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.context import SpawnProcess

import numpy as np
import torch

from ..config import Config
from ..cosim.world import load_harbour
from ..envs.episode import EpisodeResult, SailingEpisode
from ..envs.helmsman import helmsman_for
from ..envs.observation import obs_size
from ..envs.vector import SailingBatch
from ..errors import CosimError
from ..models.networks import SailingNet
from ..policies import make_pilot
from .control_layer import control_layer


@dataclass
class Batch:
    """One slot's T decisions (A agent rows each)."""

    obs: np.ndarray  # (T, A, obs)
    actions: np.ndarray  # (T, A, 2)
    logp: np.ndarray  # (T, A)
    values: np.ndarray  # (T, A)
    rewards: np.ndarray  # (T, A), with γ V(last obs) added where truncated
    dones: np.ndarray  # (T, A): the row's episode ended (terminated or truncated)
    valid: np.ndarray  # (T, A)
    last_values: np.ndarray  # (A,)
    anchor: np.ndarray  # (T, A) the weight of the pull to the stage-start policy
    truncated: np.ndarray | None = None  # (T, A)
    results: list[EpisodeResult] = field(default_factory=list)
    teacher: np.ndarray | None = None  # (T, A, 2) the teacher's orders (own row, taught
    imitation: np.ndarray | None = None  # episodes) and (T, A) the weight of imitating them

    @property
    def agent_steps(self) -> int:
        return int(self.valid.sum())


class Collector:
    """Keeps ``num_envs`` episodes running across iterations."""

    def __init__(self, config: Config, self_play: bool, max_agents: int, seed: int,
                 control: str | None = None, num_envs: int = 1,
                 live: tuple[str, int] | None = None) -> None:
        self.batch = SailingBatch(config, load_harbour(config.world.map), num_envs,
                                  self_play, max_agents, control=control_layer(control, config))
        self.feed = None  # train --live: slot 0's episodes, served to Foxglove
        if live is not None:
            from ..recording.live import LiveFeed

            try:
                self.feed = LiveFeed(*live, "ilfas-cosim train")
            except Exception as e:  # noqa: BLE001 - the SDK's error: the port taken, say
                raise CosimError(f"--live {live[0]}:{live[1]}: the live view cannot start "
                                 f"({e})") from None
        self.seed = seed
        self.episodes = 0
        self.obs: np.ndarray | None = None  # (E, A, obs)
        self.tags: list = [None] * num_envs
        self.teachers: list = [None] * num_envs  # a slot's scripted teacher, if any
        # with course orders, the (E * A) rows' helmsman: the net chooses courses, the
        # batch is given the helm orders that steer for them
        self.helmsman = helmsman_for(config, np.ones(num_envs * self.batch.max_agents))

    @property
    def task(self) -> SailingEpisode:
        """The first slot (for a look inside)."""
        return self.batch.slots[0]

    def _new_episode(self, i: int, queue: list) -> None:
        """Slot ``i`` starts the next of ``queue`` (or its last episode's tag again)."""
        if self.obs is None:
            vec = self.batch
            self.obs = np.zeros((vec.num_envs, vec.max_agents, obs_size(vec.config)),
                                np.float32)
        tag = self.tags[i] = queue.pop(0) if queue else self.tags[i]
        case = tag.case if hasattr(tag, "case") else str(tag)
        self.obs[i] = self.batch.reset_slot(i, case, self.seed * 100_003 + self.episodes,
                                            getattr(tag, "mission", None),
                                            getattr(tag, "rewards", None))
        if i == 0 and self.feed is not None:
            self.feed.start(self.batch.slots[0].sim)
        if self.helmsman is not None:
            A = self.batch.max_agents
            self.helmsman.reset(slice(i * A, (i + 1) * A), self.batch.slots[i].heading_steps)
        self.teachers[i] = None
        if getattr(tag, "teacher", None):
            slot = self.batch.slots[i]
            self.teachers[i] = make_pilot(tag.teacher, slot.sim.harbour, slot.sim.scenario,
                                          slot.traffic.case_file.own.vessel.service_speed,
                                          slot.sim.config)
        self.episodes += 1

    @torch.no_grad()
    def collect(self, net: SailingNet, steps: int, episodes: list,
                gamma: float = 0.99) -> list[Batch]:
        """About ``steps`` decisions in all: ``steps // num_envs`` per slot (at least 1),
        one :class:`Batch` per slot."""
        queue = list(episodes)
        vec = self.batch
        E, A = vec.num_envs, vec.max_agents
        if self.obs is None:
            for i in range(E):
                self._new_episode(i, queue)
        T = max(1, steps // E)
        width = self.obs.shape[2]
        obs_b = np.zeros((T, E, A, width), np.float32)
        actions_b = np.zeros((T, E, A, 2), np.int64)
        logp_b, values_b, rewards_b, anchor_b = (np.zeros((T, E, A), np.float32)
                                                 for _ in range(4))
        dones_b, valid_b, trunc_b = (np.zeros((T, E, A), bool) for _ in range(3))
        teacher_b = np.zeros((T, E, A, 2), np.int64)
        imitation_b = np.zeros((T, E, A), np.float32)
        results: list[list[EpisodeResult]] = [[] for _ in range(E)]
        for t in range(T):
            exam = np.array([bool(getattr(tag, "exam", False)) for tag in self.tags])
            valid = vec.valid & ~exam[:, None]  # an exam is not trained on
            self._observe_courses()
            flat = torch.as_tensor(self.obs.reshape(E * A, width))
            action, logp, _, value = net.act(flat)
            if exam.any():  # exams sail greedily
                greedy = net.log_pmf(flat).argmax(-1)
                rows = torch.as_tensor(np.repeat(exam, A))
                action = torch.where(rows[:, None], greedy, action)
            act = action.numpy().reshape(E, A, 2)
            obs_b[t], valid_b[t] = self.obs, valid
            anchor_b[t] = np.array([getattr(tag, "anchor", 0.0) for tag in self.tags])[:, None]
            actions_b[t] = act
            for i, pilot in enumerate(self.teachers):  # the own ship's row (0) is taught
                if pilot is not None:
                    ex = vec.slots[i].sim.execution
                    teacher_b[t, i, 0] = pilot.act(self.obs[i], ex.states, ex.targets)
                    imitation_b[t, i, 0] = self.tags[i].imitation
            orders = act
            if self.helmsman is not None:  # the teacher's helm orders as course choices
                taught_rows = np.zeros((E, A, 1), bool)  # the own rows a teacher orders
                taught_rows[:, 0] = np.array([p is not None for p in self.teachers])[:, None]
                flat_obs = self.obs.reshape(E * A, width)
                taught = self.helmsman.taught(teacher_b[t].reshape(E * A, 2), flat_obs)
                teacher_b[t] = np.where(taught_rows, taught.reshape(E, A, 2), 0)  # untaught: 0
                orders = self.helmsman.orders(act.reshape(E * A, 2), flat_obs).reshape(E, A, 2)
            logp_b[t], values_b[t] = logp.numpy().reshape(E, A), value.numpy().reshape(E, A)
            self.obs, reward, terminated, truncated, done_results = vec.step(orders)
            if self.feed is not None:
                self.feed.step(vec.slots[0].sim)
            if truncated.any():  # bootstrap where the episode was cut, not ended
                self._observe_courses()
                v = net.value(torch.as_tensor(self.obs.reshape(E * A, width))).numpy()
                reward = reward + gamma * v.reshape(E, A) * truncated
            rewards_b[t], dones_b[t], trunc_b[t] = reward, terminated | truncated, truncated
            for i, result in enumerate(done_results):
                if result is not None:
                    result.tag = self.tags[i]
                    results[i].append(result)
                    self._new_episode(i, queue)
        self._observe_courses()
        last = net.value(torch.as_tensor(self.obs.reshape(E * A, width))).numpy()
        last = last.reshape(E, A) * vec.valid
        return [Batch(obs_b[:, i], actions_b[:, i], logp_b[:, i], values_b[:, i],
                      rewards_b[:, i], dones_b[:, i].astype(np.float32), valid_b[:, i],
                      last[i].astype(np.float32), anchor_b[:, i], trunc_b[:, i], results[i],
                      teacher_b[:, i], imitation_b[:, i])
                for i in range(E)]

    def _observe_courses(self) -> None:
        """With course orders, each row's course offset into its observation."""
        if self.helmsman is not None:
            flat = np.ascontiguousarray(self.obs, np.float32).reshape(-1, self.obs.shape[2])
            self.helmsman.observe(flat)
            self.obs = flat.reshape(self.obs.shape)

    def close(self) -> None:
        if self.feed is not None:
            self.feed.close()
        self.batch.close()


def _worker(conn: Connection, config: Config, self_play: bool, max_agents: int, seed: int,
            width: int, hidden: int,
            control: str | None, num_envs: int, live: tuple[str, int] | None = None) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the learner's to handle
    torch.set_num_threads(1)
    # a spawned process seeds torch from the OS: without this, exploration noise differs
    # from run to run and no training can be repeated
    torch.manual_seed(seed)
    try:
        collector = Collector(config, self_play, max_agents, seed, control, num_envs, live)
    except CosimError as e:
        conn.send(("error", str(e)))
        return
    net = SailingNet(width, hidden)
    conn.send("ready")
    try:
        while True:
            msg = conn.recv()
            if msg[0] == "stop":
                return
            _, state, steps, episodes, gamma = msg
            net.load_state_dict({k: torch.from_numpy(v) for k, v in state.items()})
            try:
                batch = collector.collect(net, steps, episodes, gamma)
            except CosimError as e:  # bad input met mid-run (an FMU's error, say): one line
                conn.send(("error", str(e)))
                return
            conn.send(batch)
    except (EOFError, BrokenPipeError, KeyboardInterrupt):
        return  # the learner is gone or stopping: nothing to report
    finally:
        collector.close()


RESUME = "the checkpoint is kept: run the same command to resume"


def _lost(proc: SpawnProcess, what: str) -> CosimError:
    code = "" if proc.exitcode is None else f" (exit code {proc.exitcode})"
    return CosimError(f"rollout worker {proc.name} {what}{code}; {RESUME}")


def _died(proc: SpawnProcess) -> CosimError:
    """The line for a worker found dead, reaped first so that it gives its exit code."""
    proc.join(5.0)
    return _lost(proc, "died")


def _receive(conn: Connection, proc: SpawnProcess, timeout: float = 600.0) -> Batch | str:
    """``proc``'s next message; its ``("error", message)`` becomes a :class:`CosimError`."""
    await_answer(conn, proc, timeout)
    try:
        answer = conn.recv()
    except (EOFError, ConnectionResetError):  # a worker killed mid-send resets the pipe
        raise _died(proc) from None
    if isinstance(answer, tuple) and answer[0] == "error":
        raise CosimError(f"rollout worker {proc.name}: {answer[1]}")
    return answer


def await_answer(conn: Connection, proc: SpawnProcess, timeout: float = 600.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
    """Wait for ``proc``'s next message on ``conn``. A worker that died is reported at once;
    one that is alive but silent, after ``timeout`` seconds of waiting. Time the learner
    spent suspended (Ctrl-Z, a paused VM, a laptop asleep) does not count: the workers were
    stopped too, and they answer once resumed."""
    waited, last = 0.0, clock()
    while not conn.poll(1.0):
        now = clock()
        if now - last < 5.0:  # a one-second slice that took far longer was a suspension
            waited += now - last
        last = now
        if not proc.is_alive():  # is_alive() has reaped it: its exit code is known
            raise _lost(proc, "died")
        if waited >= timeout:
            raise _lost(proc, f"did not answer in {timeout:.0f} s")


class WorkerPool:
    """``workers`` collector processes, or this process when ``workers`` is 0."""

    def __init__(self, workers: int, config: Config, self_play: bool, max_agents: int,
                 seed: int, width: int, hidden: int,
                 control: str | None = None, num_envs: int = 1,
                 live: tuple[str, int] | None = None) -> None:
        self.local = None
        self.conns = []
        self.procs = []
        if workers == 0:
            self.local = Collector(config, self_play, max_agents, seed, control, num_envs, live)
            return
        ctx = mp.get_context("spawn")
        for w in range(workers):
            ours, theirs = ctx.Pipe()
            p = ctx.Process(target=_worker, daemon=True, name=f"rollout-{w}",
                            # the Config itself, not its file: a config made with
                            # overrides (a sweep's settings) reaches the workers whole
                            args=(theirs, config, self_play, max_agents,
                                  seed * 1000 + w, width, hidden, control, num_envs,
                                  live if w == 0 else None))
            p.start()
            theirs.close()
            self.conns.append(ours)
            self.procs.append(p)
        for c, p in zip(self.conns, self.procs):
            if _receive(c, p, timeout=120.0) != "ready":
                raise _lost(p, "did not start")

    @property
    def size(self) -> int:
        return max(1, len(self.conns))

    def collect(self, net: SailingNet, steps: int, episodes: list[list],
                gamma: float = 0.99) -> list[Batch]:
        """Every worker's batches, one per vector-env slot, workers in order."""
        if self.local is not None:
            return self.local.collect(net, steps, episodes[0], gamma)
        # numpy copies, pickled by value: torch tensors would go as shared-memory file
        # descriptors through multiprocessing's resource sharer, whose thread prints a
        # traceback when a worker dies while fetching one
        state = {k: v.detach().numpy().copy() for k, v in net.state_dict().items()}
        for c, p, eps in zip(self.conns, self.procs, episodes):
            try:
                c.send(("collect", state, steps, eps, gamma))
            except (BrokenPipeError, ConnectionResetError):  # it died between batches
                raise _died(p) from None
        return [b for c, p in zip(self.conns, self.procs) for b in _receive(c, p)]

    def close(self) -> None:
        if self.local is not None:
            self.local.close()
        for c in self.conns:
            try:
                c.send(("stop",))
            except (OSError, BrokenPipeError):
                pass
        for p in self.procs:
            p.join(10)
            if p.is_alive():
                p.kill()
