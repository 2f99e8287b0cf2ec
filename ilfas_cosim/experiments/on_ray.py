"""``experiment paper --ray`` and ``sweep --ray``: seeds, evaluations and runs as Ray tasks.

The experiment's seeds (ILFAS, then Random with its cap from ILFAS's steps, then ILFAS's
local stage, one task each) and a sweep's runs are tasks that ask for their rollout
workers in CPUs, so they train side by side as far as the cluster has cores. Every
evaluation is a task of one CPU. The tasks' bodies are their modules' own
(:mod:`.paper.training`, :mod:`.sweep`); this module only runs them.

A task whose worker or node dies is retried by Ray (``max_retries``). A retried seed
resumes from its run folders' checkpoints, as a second ``experiment paper`` does, so the
output folder must be on storage every node sees (docs/scaling.md). For the same seeds the
runs and figures are those of the local path: each run depends only on its seed.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

from .. import cluster

RETRIES = 3


def _as_they_finish(ray: object, refs: list, say: Callable[[int, object], None]) -> list:
    """Every ref's result in the refs' order; ``say(i, result)`` as each one finishes."""
    results: dict[int, object] = {}
    index = {ref: i for i, ref in enumerate(refs)}
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                results[index[ref]] = ray.get(ref)
                say(index[ref], results[index[ref]])
    except BaseException:
        for ref in pending:  # nothing left running for a command that has stopped
            ray.cancel(ref, force=True)
        raise
    return [results[i] for i in range(len(refs))]


def run_tasks(address: str, task: Callable, calls: list[tuple], cpus: int, what: str,
              say: Callable[[int, object], None], needs: str) -> list:
    """``task(*call)`` for every call, each a Ray task of ``cpus`` CPUs (the cluster must
    have a node with that many: ``needs`` says for what), as many side by side as the
    cluster holds; the results in the calls' order, ``say(i, result)`` as each finishes.
    A lost worker or node is one line naming ``what``."""
    ray = cluster.start(address, num_cpus=cpus)
    cluster.check_cpus(ray, cpus, needs)
    remote = ray.remote(num_cpus=cpus, max_retries=RETRIES)(task)
    refs = [remote.remote(*call) for call in calls]
    try:
        return _as_they_finish(ray, refs, say)
    except ray.exceptions.RayError as e:
        raise cluster.actor_error(what, e) from None


def in_order(address: str, task: Callable, calls: list[tuple], what: str) -> Iterator:
    """``task(*call)`` for every call, as Ray tasks of one CPU, yielded in the calls'
    order (so a caller can keep each result as it comes)."""
    ray = cluster.start(address)
    remote = ray.remote(num_cpus=1, max_retries=RETRIES)(task)
    refs = [remote.remote(*call) for call in calls]
    try:
        for ref in refs:
            yield ray.get(ref)
    except ray.exceptions.RayError as e:
        raise cluster.actor_error(what, e) from None
