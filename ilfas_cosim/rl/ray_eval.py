"""Evaluation episodes as Ray actor tasks: ``eval --ray`` (and ``train --ray``'s validation).

Each :class:`SailorActor` holds one :class:`.Fleet` (the last case and policy it sailed)
and sails jobs of ``num_envs`` episodes handed out as actors come free. Every episode
depends only on its seed, so the rows, and every figure made of them, are those of the
local path, whatever the number of actors or hosts.

An actor that dies is restarted by Ray and its job retried (``max_restarts``,
``max_task_retries``): a job's episodes are sailed again from their seeds, so the figures
do not change. The actors live as long as the process, so a suite's cases and a list of
policies reuse them instead of starting a process per case.
"""

from __future__ import annotations

import hashlib
import pickle
from collections.abc import Iterator
from pathlib import Path

from .. import cluster
from ..config import Config

RESTARTS = 3
_SAILORS: dict[tuple[str, int], list] = {}  # (address, actors) -> this process's actors


class SailorActor:
    """One Ray actor's fleet, rebuilt when the case, policy or Control changes."""

    def __init__(self) -> None:
        import torch

        torch.set_num_threads(1)
        self.key: tuple | None = None
        self.fleet = None

    def sail(self, config: Config, digest: str, case: str, policy: str, control: str | None,
             num_envs: int, render: Path | None,
             jobs: list[tuple[int, int]]) -> list[tuple[int, dict]]:
        from .evaluate import Fleet

        key = (digest, case, policy, control, num_envs, render)
        if key != self.key:
            if self.fleet is not None:
                self.fleet.close()
            self.fleet = Fleet(config, case, policy, control, num_envs, render)
            self.key = key
        return self.fleet.sail(jobs)


def sailors(workers: int, address: str) -> list:
    """``workers`` actors on the cluster at ``address``, started once per process."""
    key = (address, workers)
    if key not in _SAILORS:
        ray = cluster.start(address, num_cpus=workers)
        cluster.check_cpus(ray, workers, f"--workers {workers}")
        remote = ray.remote(num_cpus=1, max_restarts=RESTARTS,
                            max_task_retries=RESTARTS)(SailorActor)
        _SAILORS[key] = [remote.remote() for _ in range(workers)]
    return _SAILORS[key]


def sail(config: Config, case: str, policy: str, control: str | None, num_envs: int,
         render: Path | None, jobs: list[list[tuple[int, int]]], workers: int,
         address: str) -> Iterator[tuple[int, dict]]:
    """(episode, row) for every episode of ``jobs``, as the actors finish them."""
    ray = cluster.start(address, num_cpus=workers)
    actors = sailors(max(1, min(workers, len(jobs))), address)
    # one copy of the config in the object store, and its digest to key the actors' fleets
    blob = pickle.dumps(config)
    config_ref, digest = ray.put(config), hashlib.sha256(blob).hexdigest()
    free, pending = list(actors), {}
    todo = list(jobs)
    try:
        while todo or pending:
            while todo and free:
                actor = free.pop(0)
                ref = actor.sail.remote(config_ref, digest, case, policy, control, num_envs, render,
                                        todo.pop(0))
                pending[ref] = actor
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                free.append(pending.pop(ref))
                yield from ray.get(ref)
    except ray.exceptions.RayError as e:
        raise cluster.actor_error(f"eval --ray, {case}", e) from None


def close_all() -> None:
    """Stop this process's evaluation actors (their fleets' FMU instances go with them)."""
    if not _SAILORS:
        return
    ray = cluster.ray_module()
    for actors in _SAILORS.values():
        for a in actors:
            ray.kill(a)
    _SAILORS.clear()

