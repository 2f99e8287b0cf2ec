"""The experiment's runs: each seed's training (4.2 and the local stage), the evaluations
of every run's weights (4.1, 4.3-4.5), and ``run_paper``, which does both and writes the
tables."""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from multiprocessing import get_context
from pathlib import Path

from ...cache import file_hash
from ...config import Config, load_config
from ...policies import SHIPPED
from ..runs import train_or_resume
from .design import (
    ARMS,
    EVAL_SEED,
    ILFAS,
    LOCAL,
    PAPER,
    SCHEMA_VERSION,
    SECTIONS,
    SHIPPED_RUN,
    TARGETS,
    UNSEEN,
    Arm,
    Budget,
    local_run_name,
    policy_runs,
    run_name,
)
from .tables import aggregate, check_targets, over_training, plot_paper_curves, tables_markdown


# -- 4.2: training ---------------------------------------------------------------------------
def _train(config: Config, curriculum: str, folder: Path, seed: int, steps: int,
           budget: Budget, progress: bool, log: Callable[[str], None],
           until: str | None = None, from_stage: str | None = None,
           init_sailing: Path | None = None, keep_every: int = 0) -> dict:
    """One ``train`` run, resumed if its folder holds a checkpoint; its summary. ``log``
    gets the run's stage events (finals sat and failed, promotions), as ``train`` prints
    them: a run of an hour or more should say how it is doing."""
    from ...rl.ppo import PPOConfig
    from ...rl.train import TrainConfig, Trainer

    # the wall-time cap grows with the step cap (Random's can be several times ILFAS's)
    minutes = budget.minutes * max(1.0, steps / budget.steps)
    tc = TrainConfig(curriculum=curriculum, out=folder, seed=seed, workers=budget.workers,
                     max_env_steps=steps, max_minutes=minutes, until=until,
                     from_stage=from_stage, keep_every=keep_every,
                     init_sailing=None if init_sailing is None else str(init_sailing),
                     ppo=PPOConfig(rollout_steps=budget.rollout))
    command = (f"ilfas-cosim train --curriculum {curriculum} --out {folder} --seed {seed} "
               f"--steps {steps} --minutes {minutes:g} --workers {budget.workers}"
               f" --rollout {budget.rollout}" + (f" --until {until}" if until else "")
               + (f" --from-stage {from_stage}" if from_stage else "")
               + (f" --reuse sailing={init_sailing}" if init_sailing else "")
               + (f" --keep-every {keep_every}" if keep_every else ""))
    return train_or_resume(Trainer(config, tc, command, log=lambda msg: log(f"  {msg}")),
                           progress)


def train_arm(config: Config, arm: Arm, seed: int, budget: Budget, out: Path,
              progress: bool, log: Callable[[str], None], steps: int) -> dict:
    """Section 4.2's run of one arm and seed, at most ``steps`` env steps."""
    until = arm.target_stage if arm.curriculum == "ilfas" else None
    return _train(config, arm.curriculum, out / run_name(arm, seed), seed, steps,
                  budget, progress, log, until=until)


def arm_steps(arm: Arm, budget: Budget, ilfas: dict | None) -> int:
    """The env-step cap of ``arm``'s 4.2 run, given ``ilfas``, the same seed's ILFAS cost:
    Random's is ``random_factor`` times ILFAS's steps to pass (the target ratio, so an
    unpassed Random run still decides it), never below the budget's ``steps``."""
    if arm is ILFAS or ilfas is None or not ilfas["reached"]:
        return budget.steps
    return max(budget.steps, math.ceil(budget.random_factor * ilfas["env_steps_to_pass"]))


def train_local(config: Config, seed: int, budget: Budget, out: Path, progress: bool,
                log: Callable[[str], None]) -> dict:
    """ILFAS's local stage, from the weights its 4.2 run ended with."""
    stage = ILFAS.local_stage
    return _train(config, ILFAS.curriculum, out / local_run_name(seed), seed,
                  budget.local_steps, budget, progress, log, until=stage, from_stage=stage,
                  init_sailing=out / run_name(ILFAS, seed) / "sailing.pt",
                  keep_every=budget.local_keep)


def kept_weights(out: Path, seed: int, final_steps: int) -> list[tuple[int, str, Path]]:
    """The local stage's kept weights of ``seed``, as (env steps, evaluation name, file),
    oldest first. Weights kept at the run's last step are its ``sailing.pt``: they take the
    run's own evaluation instead of sailing the same episodes again."""
    from ...models.checkpoint import kept_weights as kept

    return [(steps, local_run_name(seed) if steps == final_steps
             else f"{local_run_name(seed)}-at{steps}", f)
            for steps, f in kept(out / local_run_name(seed) / "weights")]


def local_cost(seed: int, summary: dict, global_passed: bool, out: Path) -> dict:
    """Whether the local stage promoted (100/100 exams), and at how many env steps and
    seconds; ``global_passed``: whether the weights it started from had passed 4.2."""
    steps = summary["promotion_env_steps"][0] if summary["promotion_env_steps"] else None
    metrics = out / local_run_name(seed) / "metrics.csv"
    return {"seed": seed, "stage": ILFAS.local_stage, "from_passed_global": global_passed,
            "reached": steps is not None,
            "env_steps_to_pass": steps, "env_steps_spent": summary["env_steps"],
            "wall_time_to_pass_s": _wall_time_at(metrics, steps) if steps else None,
            "wall_time_s": summary["wall_time_s"], "stop": summary["stop"],
            "final_success_window": summary["success_rate"]}


def _wall_time_at(metrics: Path, env_steps: int) -> float | None:
    with open(metrics) as fh:
        for row in csv.DictReader(fh):
            if int(row["env_steps"]) >= env_steps:
                return float(row["wall_time"])
    return None


def learning_cost(arm: Arm, seed: int, summary: dict, out: Path) -> dict:
    """Section 4.2's figures for one run: when its target stage (and the route stage)
    promoted, in env steps and wall time, or how far it got."""
    from ...cases.curriculum import load_curriculum

    stages = [s.name for s in load_curriculum(arm.curriculum).stages]
    promoted = summary["promotion_env_steps"]
    k = stages.index(arm.target_stage)
    steps = promoted[k] if len(promoted) > k else None
    metrics = out / run_name(arm, seed) / "metrics.csv"
    return {"seed": seed, "reached": steps is not None, "env_steps_to_pass": steps,
            "wall_time_to_pass_s": _wall_time_at(metrics, steps) if steps else None,
            "route_stage_env_steps": promoted[0] if arm.curriculum == "ilfas" and promoted
            else None,
            "env_steps_cap": summary["max_env_steps"],
            "env_steps_spent": summary["env_steps"], "wall_time_s": summary["wall_time_s"],
            "stages_passed": summary["stages_passed"], "stop": summary["stop"],
            "final_stage": summary["current_stage"],
            "final_success_window": summary["success_rate"]}


# -- 4.1, 4.3-4.5: evaluation ----------------------------------------------------------------
def evaluate_job(config_path: str | None, case: str, policy: str, episodes: int) -> dict:
    """One evaluation of the experiment, in a process (or Ray task) of its own."""
    import torch

    from ...rl.evaluate import evaluate

    torch.set_num_threads(1)
    return evaluate(load_config(config_path), case, policy, episodes, EVAL_SEED)


def evaluate_all(config_path: str | None, jobs: list[tuple[str, str, Path]], episodes: int,
                 workers: int, out: Path, log: Callable[[str], None],
                 ray: str | None = None) -> dict[tuple, dict]:
    """``(run, case, weights)`` evaluations, ``workers`` processes at a time (or as Ray
    tasks), each cached in ``out/eval`` while its weights and episode count stay the same."""
    folder = out / "eval"
    folder.mkdir(parents=True, exist_ok=True)
    results, todo = {}, []
    hashes = {weights: file_hash(weights) for _, _, weights in jobs}  # once per file
    for run, case, weights in jobs:
        sha = hashes[weights]
        cache = folder / f"{run}-{case}.json"
        if cache.exists():
            r = json.loads(cache.read_text())
            if (r.get("sailing_sha256") == sha and r.get("episodes") == episodes
                    and "collisions_by" in r):  # older evaluations did not say how
                results[run, case] = r
                continue
        todo.append((run, case, weights, sha, cache))
    if not todo:
        return results
    calls = [(config_path, case, str(weights), episodes) for _, case, weights, _, _ in todo]
    # each evaluation is cached as it comes in: an interruption keeps those done
    if ray is None:
        with ProcessPoolExecutor(max_workers=max(1, min(len(todo), workers)),
                                 mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(evaluate_job, *c) for c in calls]
            _cache_all((f.result() for f in futures), todo, results, log)
    else:
        from ..on_ray import in_order

        _cache_all(in_order(ray, evaluate_job, calls, "experiment paper --ray, evaluation"),
                   todo, results, log)
    return results


def _cache_all(answers: Iterable[dict], todo: list[tuple], results: dict,
               log: Callable[[str], None]) -> None:
    for r, (run, case, _, sha, cache) in zip(answers, todo):
        r = r | {"sailing_sha256": sha}
        cache.write_text(json.dumps(r, indent=1))
        results[run, case] = r
        log(f"  eval {run} on {case}: success {r['success']:.0%}, collisions "
            f"{r['collisions']:.0%}")


def machine() -> dict:
    import fmpy
    import torch

    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpus": os.cpu_count(), "cpu": cpu, "python": platform.python_version(),
            "torch": torch.__version__, "fmpy": fmpy.__version__, "system": platform.system()}


# -- the experiment --------------------------------------------------------------------------
def train_seed(config: Config, seed: int, budget: Budget, out: Path, progress: bool,
               log: Callable[[str], None]) -> dict[str, dict]:
    """One seed's training: both arms for 4.2 (Random's cap from ILFAS's steps), then
    ILFAS's local stage. Returns each run's cost, by arm (and :data:`LOCAL`)."""
    costs: dict[str, dict] = {}
    for arm in ARMS:
        steps = arm_steps(arm, budget, costs.get("ILFAS") if arm is not ILFAS else None)
        log(f"4.2 training {arm.name} ({arm.curriculum}), seed {seed}, at most "
            f"{steps:,} env steps")
        summary = train_arm(config, arm, seed, budget, out, progress, log, steps)
        cost = costs[arm.name] = learning_cost(arm, seed, summary, out)
        got = (f"reached 100/100 at {cost['env_steps_to_pass']:,} steps"
               if cost["reached"] else "not reached")
        log(f"  {got}; {cost['env_steps_spent']:,} steps spent, {cost['stop']}")
    log(f"ILFAS local stage ({ILFAS.local_stage}) from 4.2's weights, seed {seed}")
    cost = costs[LOCAL] = local_cost(seed, train_local(config, seed, budget, out, progress,
                                                        log),
                                     global_passed=costs["ILFAS"]["reached"], out=out)
    log(f"  {'passed' if cost['reached'] else 'not passed'}; "
        f"{cost['env_steps_spent']:,} steps spent, {cost['stop']}")
    return costs


def _train_seed_task(config: Config, seed: int, budget: Budget, out: Path) -> dict[str, dict]:
    """:func:`train_seed` as a Ray task: its log goes to the task's own log (Ray's session
    logs); the driver reports each seed's end."""
    return train_seed(config, seed, budget, out, progress=False,
                      log=lambda msg: print(f"seed {seed}: {msg}", file=sys.stderr, flush=True))


def _train_seeds_on_ray(config: Config, budget: Budget, out: Path, address: str,
                        log: Callable[[str], None]) -> list[dict[str, dict]]:
    """Every seed's costs (``train_seed``'s) as Ray tasks, in the order of ``budget.seeds``."""
    from ... import cluster
    from ..on_ray import run_tasks

    cluster.start(address, num_cpus=budget.workers)  # run_tasks joins the same cluster
    log(f"4.2 and the local stage: {len(budget.seeds)} seeds as Ray tasks of "
        f"{budget.workers} CPUs each, on {', '.join(cluster.nodes())}")

    def say(i: int, costs: dict) -> None:
        ilfas = costs["ILFAS"]
        log(f"  seed {budget.seeds[i]} trained: ILFAS "
            + (f"passed at {ilfas['env_steps_to_pass']:,} env steps" if ilfas["reached"]
               else "not passed") + f" ({out}/*-seed{budget.seeds[i]}*/ have its runs)")

    return run_tasks(address, _train_seed_task,
                     [(config, seed, budget, out) for seed in budget.seeds], budget.workers,
                     "experiment paper --ray, training", say,
                     f"a seed of the {budget.name} budget")


def run_paper(config: Config, config_path: str | None, budget: Budget, out: Path,
              progress: bool = True, log: Callable[[str], None] | None = None,
              ray: str | None = None) -> dict:
    """Trains both arms for every seed, evaluates every run's weights on every section's
    case, writes ``paper.json``, ``tables.md`` and ``curves.png`` in ``out``. ``ray``
    (``local`` or a cluster's address): the seeds train side by side as Ray tasks, and the
    evaluations run as Ray tasks, with the local path's figures."""
    from ... import __version__

    log = log or (lambda msg: print(msg, file=sys.stderr))
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    costs: dict[str, list[dict]] = {arm.name: [] for arm in ARMS} | {LOCAL: []}
    if ray is None:
        per_seed = [train_seed(config, seed, budget, out, progress, log)
                    for seed in budget.seeds]
    else:
        per_seed = _train_seeds_on_ray(config, budget, out, ray, log)
    for seed_costs in per_seed:
        for name, cost in seed_costs.items():
            costs[name].append(cost)
    runs = policy_runs(budget.seeds)
    jobs = [(name, sec.case, out / name / "sailing.pt")
            for names in runs.values() for name in names for sec in SECTIONS]
    jobs += [(SHIPPED_RUN, sec.case, SHIPPED) for sec in SECTIONS]
    kept = {c["seed"]: kept_weights(out, c["seed"], c["env_steps_spent"])
            for c in costs[LOCAL]}
    jobs += [(name, sec.case, weights) for rows in kept.values() for _, name, weights in rows
             if name not in runs[LOCAL] for sec in SECTIONS if sec.number in UNSEEN]
    runs[SHIPPED_RUN] = [SHIPPED_RUN]
    log(f"4.1, 4.3-4.5: {len(jobs)} evaluations of {budget.episodes} episodes")
    evals = evaluate_all(config_path, jobs, budget.episodes, os.cpu_count() or 1, out, log,
                         ray=ray)
    result = {"schema_version": SCHEMA_VERSION, "experiment": "paper",
              "budget": asdict(budget), "version": __version__, "machine": machine(),
              "eval_seed": EVAL_SEED, **aggregate(costs, evals, runs),
              "over_training": over_training(evals, kept), "paper": PAPER, "targets": TARGETS}
    result["met"] = check_targets(result)
    result["wall_time_s"] = round(time.perf_counter() - started, 1)
    (out / "paper.json").write_text(json.dumps(result, indent=1))
    (out / "tables.md").write_text(tables_markdown(result))
    plot_paper_curves([(arm.name, seed, out / run_name(arm, seed) / "metrics.csv")
                 for arm in ARMS for seed in budget.seeds], out / "curves.png")
    return result
