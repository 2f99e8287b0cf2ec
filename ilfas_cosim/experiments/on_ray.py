"""``experiment paper --ray`` and ``sweep --ray``: seeds, evaluations and runs as Ray tasks.

Each seed's training (ILFAS, then Random with its cap from ILFAS's steps, then ILFAS's local
stage) is one task that asks for the budget's rollout workers in CPUs, so the seeds train
side by side as far as the cluster has cores. Every evaluation is a task of one CPU.

A task whose worker or node dies is retried by Ray (``max_retries``). A retried seed
resumes from its run folders' checkpoints, as a second ``experiment paper`` does, so the
output folder must be on storage every node sees (docs/scaling.md). For the same seeds the
runs and figures are those of the local path: each run depends only on its seed.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from pathlib import Path

from .. import cluster
from ..config import Config
from .paper import Budget, evaluate_job, train_seed
from .sweep import Sweep, label, run_one

RETRIES = 3


def _train_seed_task(config: Config, seed: int, budget: Budget, out: Path) -> dict[str, dict]:
    # its log goes to the task's own log (Ray's session logs); the driver reports the end
    return train_seed(config, seed, budget, out, progress=False,
                      log=lambda msg: print(f"seed {seed}: {msg}", file=sys.stderr, flush=True))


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


def train_seeds(config: Config, budget: Budget, out: Path, address: str,
                log: Callable[[str], None]) -> list[dict[str, dict]]:
    """Every seed's costs (``train_seed``'s), in the order of ``budget.seeds``."""
    ray = cluster.start(address, num_cpus=budget.workers)
    cluster.check_cpus(ray, budget.workers, f"a seed of the {budget.name} budget")
    task = ray.remote(num_cpus=budget.workers, max_retries=RETRIES)(_train_seed_task)
    log(f"4.2 and the local stage: {len(budget.seeds)} seeds as Ray tasks of "
        f"{budget.workers} CPUs each, on {', '.join(cluster.nodes())}")
    refs = [task.remote(config, seed, budget, out) for seed in budget.seeds]

    def say(i: int, costs: dict) -> None:
        ilfas = costs["ILFAS"]
        log(f"  seed {budget.seeds[i]} trained: ILFAS "
            + (f"passed at {ilfas['env_steps_to_pass']:,} env steps" if ilfas["reached"]
               else "not passed") + f" ({out}/*-seed{budget.seeds[i]}*/ have its runs)")

    try:
        return _as_they_finish(ray, refs, say)
    except ray.exceptions.RayError as e:
        raise cluster.actor_error("experiment paper --ray, training", e) from None


def evaluate_jobs(calls: list[tuple], address: str) -> Iterator[dict]:
    """``evaluate_job(*call)`` for every call, as Ray tasks, yielded in the calls' order."""
    ray = cluster.start(address)
    task = ray.remote(num_cpus=1, max_retries=RETRIES)(evaluate_job)
    refs = [task.remote(*call) for call in calls]
    try:
        for ref in refs:
            yield ray.get(ref)
    except ray.exceptions.RayError as e:
        raise cluster.actor_error("experiment paper --ray, evaluation", e) from None


def _sweep_task(config: Config, sweep: Sweep, point: dict, seed: int, out: Path) -> dict:
    name = f"{label(point)}, seed {seed}"
    return run_one(config, sweep, point, seed, out,
                   log=lambda msg: print(f"{name}: {msg}", file=sys.stderr, flush=True))


def sweep_runs(config: Config, sweep: Sweep, jobs: list[tuple[dict, int]], out: Path,
               address: str, log: Callable[[str], None]) -> list[dict]:
    """``run_one`` for every (setting, seed), as Ray tasks of the runs' worker count in
    CPUs, in the order of ``jobs``."""
    workers = max(1, int(sweep.train.get("workers", 2)))
    ray = cluster.start(address, num_cpus=workers)
    cluster.check_cpus(ray, workers, f"a run of the sweep ([train] workers = {workers})")
    task = ray.remote(num_cpus=workers, max_retries=RETRIES)(_sweep_task)
    refs = [task.remote(config, sweep, point, seed, out) for point, seed in jobs]

    def say(i: int, run: dict) -> None:
        log(f"  {label(jobs[i][0])}, seed {jobs[i][1]}: best validation score "
            f"{run['score']:.3f} at {run['env_steps']:,} env steps")

    try:
        return _as_they_finish(ray, refs, say)
    except ray.exceptions.RayError as e:
        raise cluster.actor_error(f"sweep {sweep.name} --ray", e) from None
