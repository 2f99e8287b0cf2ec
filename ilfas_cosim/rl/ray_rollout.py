"""Rollout workers as Ray actors: ``train --ray``.

:class:`RayWorkerPool` is :class:`.WorkerPool` over a Ray cluster. Each actor holds one
:class:`.Collector`, seeded as the local worker of the same index is, so for the same
run seed the batches, and so ``metrics.csv``, are those of the local path. Every
iteration the learner puts the weights into Ray's object store once (``ray.put``); each
actor reads them from there and returns its batches as numpy arrays.

An actor that dies (its process killed, its node lost) is restarted by Ray, which reruns
its constructor, and its rollout is retried (``max_restarts``, ``max_task_retries``). The
restarted collector begins its slots' episodes anew, so that iteration differs from an
uninterrupted run's; the run finishes. Past the restarts, the run stops with one line and
its checkpoint kept, as for a local worker.
"""

from __future__ import annotations

import os
import socket

import numpy as np
import torch

from .. import cluster
from ..config import Config
from ..errors import CosimError
from ..models.networks import SailingNet
from .rollout import RESUME, Batch, Collector

RESTARTS = 3  # per actor, over the run


def check_workers(workers: int) -> None:
    """Rollouts on Ray need at least one actor (``--workers 0`` means this process)."""
    if workers < 1:
        raise CosimError("--ray runs the rollout workers as Ray actors: give --workers 1 "
                         "or more")


class RolloutActor:
    """One Ray actor's collector: what a local ``rollout-N`` process runs."""

    def __init__(self, config: Config, self_play: bool, max_agents: int, seed: int,
                 width: int, hidden: int, control: str | None, num_envs: int) -> None:
        torch.set_num_threads(1)
        torch.manual_seed(seed)  # as the local worker: exploration noise repeats
        self.collector = Collector(config, self_play, max_agents, seed, control, num_envs)
        self.net = SailingNet(width, hidden)

    def where(self) -> tuple[str, int]:
        """(host, pid): where this actor runs."""
        return socket.gethostname(), os.getpid()

    def collect(self, state: dict[str, np.ndarray], steps: int, episodes: list,
                gamma: float) -> list[Batch]:
        self.net.load_state_dict({k: torch.tensor(v) for k, v in state.items()})  # read-only
        return self.collector.collect(self.net, steps, episodes, gamma)

    def close(self) -> None:
        self.collector.close()


class RayWorkerPool:
    """``workers`` rollout actors, one CPU each, on the cluster :func:`.cluster.start`
    joined."""

    def __init__(self, workers: int, config: Config, self_play: bool, max_agents: int,
                 seed: int, width: int, hidden: int, control: str | None = None,
                 num_envs: int = 1, address: str = cluster.LOCAL) -> None:
        check_workers(workers)
        self.ray = cluster.start(address, num_cpus=workers)
        cluster.check_cpus(self.ray, workers, f"--workers {workers}")
        remote = self.ray.remote(num_cpus=1, max_restarts=RESTARTS,
                                 max_task_retries=RESTARTS)(RolloutActor)
        self.actors = [remote.remote(config, self_play, max_agents, seed * 1000 + w, width,
                                     hidden, control, num_envs) for w in range(workers)]
        self.places = self._get([a.where.remote() for a in self.actors], "did not start")

    @property
    def size(self) -> int:
        return len(self.actors)

    def _get(self, refs: list, what: str) -> list:
        """``what``: how the actor failed, when Ray, not our code, reports the failure."""
        try:
            return self.ray.get(refs)
        except self.ray.exceptions.RayError as e:
            err = cluster.actor_error("rollout actor", e)
            ours = isinstance(getattr(e, "cause", None), CosimError)  # bad input met there
            raise CosimError(f"{err}{'' if ours else f' ({what})'}; {RESUME}") from None

    def collect(self, net: SailingNet, steps: int, episodes: list[list],
                gamma: float = 0.99) -> list[Batch]:
        """Every actor's batches, one per vector-env slot, actors in order."""
        state = self.ray.put({k: v.detach().numpy().copy() for k, v in net.state_dict().items()})
        refs = [a.collect.remote(state, steps, eps, gamma)
                for a, eps in zip(self.actors, episodes)]
        return [b for batches in self._get(refs, "died past its restarts") for b in batches]

    def close(self) -> None:
        for a in self.actors:
            try:
                self.ray.get(a.close.remote(), timeout=10)
            except Exception:  # noqa: BLE001 - closing: a dead actor has nothing to close
                pass
            self.ray.kill(a)
        self.actors = []
