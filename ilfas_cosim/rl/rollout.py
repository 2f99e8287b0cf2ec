"""Rollouts: T decision steps of a :class:`.SailingTask` with the current network.

:class:`Collector` does it in this process. :class:`WorkerPool` runs one collector per
worker process (spawned, one torch thread each), so a 2-core machine collects on both cores
while the learner waits. Every iteration, the learner sends the weights and a list of
curriculum episodes to start. Each worker returns its batch and the episodes it finished.
A worker's episode in progress carries on into the next iteration.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.context import SpawnProcess
from pathlib import Path

import numpy as np
import torch

from ..config import Config, load_config
from ..cosim.world import load_harbour
from ..errors import CosimError
from .networks import SailingNet
from .task import EpisodeResult, SailingTask


@dataclass
class Batch:
    obs: np.ndarray  # (T, A, obs)
    actions: np.ndarray  # (T, A, 2)
    logp: np.ndarray  # (T, A)
    values: np.ndarray  # (T, A)
    rewards: np.ndarray  # (T, A)
    dones: np.ndarray  # (T, A)
    valid: np.ndarray  # (T, A)
    last_values: np.ndarray  # (A,)
    anchor: np.ndarray  # (T, A) the weight of the pull to the stage-start policy
    results: list[EpisodeResult] = field(default_factory=list)

    @property
    def agent_steps(self) -> int:
        return int(self.valid.sum())


class Collector:
    """Keeps one task running across iterations."""

    def __init__(self, config: Config, self_play: bool, max_agents: int, seed: int,
                 control: str | None = None) -> None:
        self.task = SailingTask(config, load_harbour(config.world.map), self_play, max_agents,
                                control=control)
        self.seed = seed
        self.episodes = 0
        self.obs: np.ndarray | None = None
        self.tag = None

    def _new_episode(self, queue: list) -> None:
        self.tag = queue.pop(0) if queue else self.tag
        case = self.tag.case if hasattr(self.tag, "case") else str(self.tag)
        self.obs = self.task.reset(case, self.seed * 100_003 + self.episodes,
                                   getattr(self.tag, "mission", None),
                                   getattr(self.tag, "rewards", None))
        self.episodes += 1

    @torch.no_grad()
    def collect(self, net: SailingNet, steps: int, episodes: list) -> Batch:
        queue = list(episodes)
        if self.obs is None:
            self._new_episode(queue)
        A, width = self.task.max_agents, self.obs.shape[1]
        b = Batch(np.zeros((steps, A, width), np.float32), np.zeros((steps, A, 2), np.int64),
                  np.zeros((steps, A), np.float32), np.zeros((steps, A), np.float32),
                  np.zeros((steps, A), np.float32), np.zeros((steps, A), np.float32),
                  np.zeros((steps, A), bool), np.zeros(A, np.float32),
                  np.zeros((steps, A), np.float32))
        for t in range(steps):
            exam = bool(getattr(self.tag, "exam", False))
            valid = self.task.valid & (not exam)  # an exam is not trained on
            obs_t = torch.as_tensor(self.obs)
            action, logp, _, value = net.act(obs_t, greedy=exam)
            b.obs[t], b.valid[t] = self.obs, valid
            b.anchor[t] = getattr(self.tag, "anchor", 0.0)
            b.actions[t], b.logp[t], b.values[t] = action.numpy(), logp.numpy(), value.numpy()
            self.obs, reward, done, result = self.task.step(action.numpy())
            b.rewards[t], b.dones[t] = reward, done
            if result is not None:
                result.tag = self.tag
                b.results.append(result)
                self._new_episode(queue)
        b.last_values[:] = net.value(torch.as_tensor(self.obs)).numpy() * self.task.valid
        return b

    def close(self) -> None:
        self.task.close()


def _worker(conn: Connection, config_path: Path | None, overrides: dict | None, self_play: bool,
            max_agents: int, seed: int, obs_size: int, hidden: int,
            control: str | None) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the learner's to handle
    torch.set_num_threads(1)
    # a spawned process seeds torch from the OS: without this, exploration noise differs
    # from run to run and no training can be repeated
    torch.manual_seed(seed)
    try:
        config = load_config(config_path, overrides)
        collector = Collector(config, self_play, max_agents, seed, control)
    except CosimError as e:
        conn.send(("error", str(e)))
        return
    net = SailingNet(obs_size, hidden)
    conn.send("ready")
    try:
        while True:
            msg = conn.recv()
            if msg[0] == "stop":
                return
            _, state, steps, episodes = msg
            net.load_state_dict({k: torch.from_numpy(v) for k, v in state.items()})
            try:
                batch = collector.collect(net, steps, episodes)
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

    def __init__(self, workers: int, config: Config, overrides: dict | None, self_play: bool,
                 max_agents: int, seed: int, obs_size: int, hidden: int,
                 control: str | None = None) -> None:
        self.local = None
        self.conns = []
        self.procs = []
        if workers == 0:
            self.local = Collector(config, self_play, max_agents, seed, control)
            return
        ctx = mp.get_context("spawn")
        for w in range(workers):
            ours, theirs = ctx.Pipe()
            p = ctx.Process(target=_worker, daemon=True, name=f"rollout-{w}",
                            args=(theirs, config.source, overrides, self_play, max_agents,
                                  seed * 1000 + w, obs_size, hidden, control))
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

    def collect(self, net: SailingNet, steps: int, episodes: list[list]) -> list[Batch]:
        if self.local is not None:
            return [self.local.collect(net, steps, episodes[0])]
        # numpy copies, pickled by value: torch tensors would go as shared-memory file
        # descriptors through multiprocessing's resource sharer, whose thread prints a
        # traceback when a worker dies while fetching one
        state = {k: v.detach().numpy().copy() for k, v in net.state_dict().items()}
        for c, p, eps in zip(self.conns, self.procs, episodes):
            try:
                c.send(("collect", state, steps, eps))
            except (BrokenPipeError, ConnectionResetError):  # it died between batches
                raise _died(p) from None
        return [_receive(c, p) for c, p in zip(self.conns, self.procs)]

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
