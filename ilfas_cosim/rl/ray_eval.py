"""Evaluation episodes as Ray tasks: ``eval --ray``.

Each task sails one job of ``num_envs`` episodes on a :class:`.Fleet`, and at most
``workers`` tasks are in flight. A Ray worker process keeps the last fleet it built (its
case, policy and Control), so a case's later jobs on that process reuse it, as the local
worker processes do; between tasks the process holds no CPU, so training or other tasks
on the same cluster are never kept waiting by idle evaluators.

Every episode depends only on its seed, so the rows, and every figure made of them, are
those of the local path, whatever the number of workers or hosts. A task whose process or
node dies is retried by Ray (``max_retries``): its episodes are sailed again from their
seeds, so the figures do not change.
"""

from __future__ import annotations

import hashlib
import pickle
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from .. import cluster
from ..config import Config

if TYPE_CHECKING:
    from ..envs.episode import EpisodeResult

RETRIES = 3
_FLEET: tuple[tuple, object] | None = None  # a Ray worker process's (key, Fleet)


def sail_job(config: Config, digest: str, case: str, policy: str, control: str | None,
             num_envs: int, render: Path | None,
             jobs: list[tuple[int, int]]) -> list[tuple[int, EpisodeResult]]:
    """One job's (episode, record) pairs, on this process's fleet (rebuilt if it is for
    another case, policy, Control or config)."""
    import torch

    from .fleet import Fleet

    global _FLEET
    key = (digest, case, policy, control, num_envs, render)
    if _FLEET is None or _FLEET[0] != key:
        if _FLEET is not None:
            _FLEET[1].close()
        torch.set_num_threads(1)  # one core per task: the tasks fill the machine
        _FLEET = (key, Fleet(config, case, policy, control, num_envs, render))
    return _FLEET[1].sail(jobs)


def sail(config: Config, case: str, policy: str, control: str | None, num_envs: int,
         render: Path | None, jobs: list[list[tuple[int, int]]], workers: int,
         address: str) -> Iterator[tuple[int, EpisodeResult]]:
    """(episode, record) for every episode of ``jobs``, as the tasks finish them."""
    ray = cluster.start(address, num_cpus=workers)
    task = ray.remote(num_cpus=1, max_retries=RETRIES)(sail_job)
    # one copy of the config in the object store, and its digest to key the fleets
    config_ref = ray.put(config)
    digest = hashlib.sha256(pickle.dumps(config)).hexdigest()
    todo, pending = list(jobs), []
    try:
        while todo or pending:
            while todo and len(pending) < workers:
                pending.append(task.remote(config_ref, digest, case, policy, control,
                                            num_envs, render, todo.pop(0)))
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                yield from ray.get(ref)
    except ray.exceptions.RayError as e:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise cluster.actor_error(f"eval --ray, {case}", e) from None
