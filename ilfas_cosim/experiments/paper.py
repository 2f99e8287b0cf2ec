"""``ilfas-cosim experiment paper``: the paper's section 4, run on this platform.

| section | the paper's question | what runs here |
| --- | --- | --- |
| 4.1 | baseline path finding: a route, no traffic | route-stage steps; ``route_only`` |
| 4.2 | ILFAS curriculum vs Random traffic | ``train`` per arm and seed until 100/100 exams |
| 4.3 | Simple Traffic 1: inward ships on the right path | ``eval`` on ``inward_2`` |
| 4.4 | Simple Traffic 2: outward column, a gap, no extra training | ``eval`` on ``outward_4`` |
| 4.5 | Complex Traffic: inward and outward, eight ships | ``eval`` on ``complex_8`` |

Section 4.2's finish line is 100 arrivals in 100 exams among traffic: ILFAS's stage
``dynamic_obstacles`` (inward ships), Random's ``random_4``. It reports env steps, wall
time and the learning curves (return, episode length, critic V(s)).

The ILFAS curriculum then goes on from global to local stages, as the paper's does: a
second run folder starts from 4.2's weights at ``pass_in_waterway`` (trained on ``column_3v``
and ``crossing_6``; ``stand_by_at_dock`` is skipped, its case only replayed) with its own
step cap. Both ILFAS ships are evaluated: after the global stages and after the local one;
the targets are judged on the latter, the curriculum's product. The local stage also
keeps its weights every ``local_keep`` env steps, and the unseen-traffic sections (4.4,
4.5) sail each of them too: one run's last weights can make 43% where those 250 k steps
earlier made 5%, and the table should say how much the figure swings.
``outward_4`` and ``complex_8`` are in no stage of ``ilfas``, so 4.4 and 4.5 test traffic
the ship has not trained on (the paper's "no extra training").

Section 4.2's target is a ratio, Random's steps over ILFAS's, of ten or more. So each seed's
ILFAS run trains first, and the same seed's Random run may then spend ``random_factor``
(10) times the steps ILFAS took to pass, never fewer than ``steps``: a Random run that has
not passed by then shows the tenfold as a bound, one that passes gives the exact ratio. Its
learning rate anneals over that longer cap (kinder to Random than a short schedule would
be); ``curves.png`` shows those runs, not the local ones.
Evaluations sail greedily on held-out seeds (10000 on) with the PID autopilot, and report
success, collisions, speed and steering control actions, lane compliance, recreation-zone
time and minimum distance; figures are means over the training seeds with their spread.

Everything lands in ``out`` and an interrupted experiment resumes where it stopped:
``<curriculum>-seed<k>/`` and ``ilfas-seed<k>-local/`` are ordinary ``train`` run folders
(resumed, or skipped once done), ``eval/*.json`` the evaluations (kept while the weights'
SHA-256 and the episode count match), then ``paper.json`` (every figure), ``tables.md``
and ``curves.png``.
"""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path

from ..config import Config, load_config
from ..errors import CosimError
from ..policies import SHIPPED
from ..recording.recorder import file_hash
from .runs import train_or_resume

SCHEMA_VERSION = 4  # 2: ILFAS's local stage (training[LOCAL], sections[..][LOCAL]);
# 3: over_training, the unseen-traffic sections on the local stage's kept weights;
# 4: Random's cap from ILFAS's steps (budget.random_factor, each run's env_steps_cap)
EVAL_SEED = 10_000  # held out: training episodes use seeds below 100_003 * workers


@dataclass(frozen=True)
class Budget:
    name: str
    seeds: tuple[int, ...]
    steps: int  # env-step cap of ILFAS's 4.2 runs; Random's is at least this
    random_factor: float  # Random's cap: this many times the seed's ILFAS steps to pass
    local_steps: int  # env-step cap of ILFAS's local stage, after 4.2
    local_keep: int  # env steps between the local stage's kept weights (judged over training)
    minutes: float  # wall-time cap of a run of ``steps``; a longer one's grows in proportion
    workers: int  # rollout processes per training run (evaluations use every core)
    rollout: int  # decisions per worker per PPO update
    episodes: int  # evaluation episodes per case and trained policy


BUDGETS = {
    "small": Budget("small", seeds=(0, 1), steps=2_048, random_factor=10.0, local_steps=2_048,
                    local_keep=1_024, minutes=5.0,
                    workers=2, rollout=256, episodes=4),
    "full": Budget("full", seeds=(0, 1, 2), steps=2_000_000, random_factor=10.0,
                   local_steps=1_500_000,
                   local_keep=250_000, minutes=600.0, workers=2, rollout=512, episodes=100),
}


@dataclass(frozen=True)
class Arm:
    """One side of the comparison: a curriculum and the stage that means "learnt"."""

    name: str  # as the paper names it
    curriculum: str
    target_stage: str  # 100 arrivals in 100 exams here is section 4.2's finish line
    local_stage: str | None = None  # trained after 4.2, from its weights


ILFAS = Arm("ILFAS", "ilfas", "dynamic_obstacles", local_stage="pass_in_waterway")
ARMS = (ILFAS, Arm("Random", "random", "random_traffic"))


@dataclass(frozen=True)
class Section:
    number: str
    title: str
    case: str


SECTIONS = (Section("4.1", "Baseline path finding", "route_only"),
            Section("4.3", "Simple Traffic 1", "inward_2"),
            Section("4.4", "Simple Traffic 2", "outward_4"),
            Section("4.5", "Complex Traffic", "complex_8"))
UNSEEN = ("4.4", "4.5")  # traffic the local stage never trains on: judged over training too

# Kim, Park & Cho (2022), section 4, as issue 8 quotes them.
PAPER = {"steps_to_pass": {"ILFAS": [3e6, 5e6], "Random": [25e6, 50e6]},
         "success": {"4.3": {"ILFAS": 0.95, "Random": 0.90},
                     "4.4": {"ILFAS": 0.70, "Random": 0.60},
                     "4.5": {"ILFAS": 0.53, "Random": 0.30}}}
TARGETS = {"steps_ratio": 10.0, "success": {"4.3": 0.99, "4.4": 0.95, "4.5": 0.90}}
MEASURES = ("success", "collisions", "timeouts", "left_map", "speed_actions", "steering_actions",
            "lane_compliance", "recreation_zone_time", "min_distance", "steps")


# The weights shipped in the package, made by the ILFAS curriculum (data/sailing.json says
# how): evaluated beside the experiment's own runs, whatever its budget.
SHIPPED_RUN = "shipped"
LOCAL = "ILFAS_local"  # ILFAS after its local stage: the policy the targets judge
PAPER_POLICY = {LOCAL: "ILFAS", "Random": "Random"}  # whose figure the paper's column shows
POLICY_LABEL = {"ILFAS": "ILFAS, global stages", LOCAL: "ILFAS, + local stage",
                "Random": "Random", SHIPPED_RUN: "ILFAS, shipped weights"}


def run_name(arm: Arm, seed: int) -> str:
    return f"{arm.curriculum}-seed{seed}"


def local_run_name(seed: int) -> str:
    return f"{run_name(ILFAS, seed)}-local"


def policy_runs(seeds: tuple[int, ...]) -> dict[str, list[str]]:
    """The run folders whose weights each evaluated policy stands for, one per seed."""
    runs = {arm.name: [run_name(arm, s) for s in seeds] for arm in ARMS}
    runs[LOCAL] = [local_run_name(s) for s in seeds]
    return runs


# -- 4.2: training ---------------------------------------------------------------------------
def _train(config: Config, curriculum: str, folder: Path, seed: int, steps: int,
           budget: Budget, progress: bool, log: Callable[[str], None],
           until: str | None = None, from_stage: str | None = None,
           init_sailing: Path | None = None, keep_every: int = 0) -> dict:
    """One ``train`` run, resumed if its folder holds a checkpoint; its summary. ``log``
    gets the run's stage events (finals sat and failed, promotions), as ``train`` prints
    them: a run of an hour or more should say how it is doing."""
    from ..rl.ppo import PPOConfig
    from ..rl.train import TrainConfig, Trainer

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
    from ..models.checkpoint import kept_weights as kept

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
    from ..cases.curriculum import load_curriculum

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

    from ..rl.evaluate import evaluate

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
        from .on_ray import evaluate_jobs

        _cache_all(evaluate_jobs(calls, ray), todo, results, log)
    return results


def _cache_all(answers: Iterable[dict], todo: list[tuple], results: dict,
               log: Callable[[str], None]) -> None:
    for r, (run, case, _, sha, cache) in zip(answers, todo):
        r = r | {"sailing_sha256": sha}
        cache.write_text(json.dumps(r, indent=1))
        results[run, case] = r
        log(f"  eval {run} on {case}: success {r['success']:.0%}, collisions "
            f"{r['collisions']:.0%}")


# -- aggregation -----------------------------------------------------------------------------
def spread(values: list[float]) -> dict:
    """Mean, sample standard deviation, min and max over seeds (finite values only)."""
    v = [float(x) for x in values if x is not None and math.isfinite(x)]
    if not v:
        return {"mean": None, "std": None, "min": None, "max": None, "n": 0}
    return {"mean": statistics.fmean(v), "std": statistics.stdev(v) if len(v) > 1 else 0.0,
            "min": min(v), "max": max(v), "n": len(v)}


def _random_steps(run: dict) -> int:
    """A Random run's steps to pass, or, unpassed, the steps it spent (a lower bound)."""
    return run["env_steps_to_pass"] if run["reached"] else run["env_steps_spent"]


def steps_ratio(ilfas: list[dict], random: list[dict]) -> dict:
    """Random's env steps to pass over ILFAS's, mean over mean, and ``per_seed`` (each
    Random run over the same seed's ILFAS run, as its cap was set). A Random run that did
    not pass counts with the steps it spent, so the ratio is then a lower bound; it is
    undefined while an ILFAS run has not passed."""
    passed = {r["seed"]: r["env_steps_to_pass"] for r in ilfas if r["reached"] and "seed" in r}
    per_seed = [{"seed": r["seed"], "value": _random_steps(r) / passed[r["seed"]],
                 "bound": "exact" if r["reached"] else "at least"}
                for r in random if "seed" in r and r["seed"] in passed]
    if not ilfas or not all(r["reached"] for r in ilfas):
        return {"value": None, "bound": "undefined", "per_seed": per_seed,
                "why": "an ILFAS run did not reach 100/100 within the budget"}
    ours = statistics.fmean(r["env_steps_to_pass"] for r in ilfas)
    theirs = [_random_steps(r) for r in random]
    exact = all(r["reached"] for r in random)
    return {"value": statistics.fmean(theirs) / ours if theirs else None,
            "bound": "exact" if exact else "at least", "per_seed": per_seed,
            "why": "" if exact else "a Random run did not reach 100/100 within the budget; "
                                    "its steps spent count"}


def aggregate(costs: dict[str, list[dict]], evals: dict[tuple, dict],
              runs: dict[str, list[str]]) -> dict:
    """``costs``: training figures per policy; ``runs``: the run names behind each policy
    (``SHIPPED_RUN`` included), whose evaluations in ``evals`` are averaged per section."""
    training = {}
    for name, rows in costs.items():
        training[name] = {"runs": rows, "reached": sum(r["reached"] for r in rows),
                          "env_steps_to_pass": spread([r["env_steps_to_pass"] for r in rows]),
                          "wall_time_to_pass_s": spread([r["wall_time_to_pass_s"]
                                                         for r in rows])}
    training["ratio_random_over_ilfas"] = steps_ratio(costs.get("ILFAS", []),
                                                      costs.get("Random", []))
    sections = {}
    for sec in SECTIONS:
        per_policy = {}
        for policy, names in runs.items():
            rows = [evals[n, sec.case] for n in names if (n, sec.case) in evals]
            if not rows:
                continue
            per_policy[policy] = {m: spread([r[m] for r in rows]) for m in MEASURES}
            per_policy[policy]["episodes"] = sum(r["episodes"] for r in rows)
            per_policy[policy]["collisions_by"] = collision_totals(rows)
        sections[sec.number] = {"title": sec.title, "case": sec.case, **per_policy}
    return {"training": training, "sections": sections}


def over_training(evals: dict[tuple, dict],
                  kept: dict[int, list[tuple[int, str, Path]]]) -> dict:
    """Per unseen-traffic section: each seed's success on the local stage's kept weights,
    in training order, and the spread over all of them."""
    out = {}
    for sec in SECTIONS:
        if sec.number not in UNSEEN:
            continue
        seeds = {str(seed): [{"env_steps": steps, "success": evals[name, sec.case]["success"]}
                             for steps, name, _ in rows]
                 for seed, rows in kept.items()}
        out[sec.number] = {"case": sec.case, "seeds": seeds,
                           "success": spread([x["success"] for rows in seeds.values()
                                              for x in rows])}
    return out


def check_targets(result: dict) -> dict:
    """True or False per target; None where this run cannot tell (a ratio undefined, or a
    lower bound short of the target)."""
    ratio = result["training"]["ratio_random_over_ilfas"]
    value, exact = ratio["value"], ratio["bound"] == "exact"
    target = TARGETS["steps_ratio"]
    met = {"steps_ratio": None if value is None or (not exact and value < target)
           else value >= target}
    for number, target in TARGETS["success"].items():
        judged = result["sections"][number].get(LOCAL)
        mean = None if judged is None else judged["success"]["mean"]
        met[f"success_{number}"] = None if mean is None else mean >= target
    return met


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


def run_paper(config: Config, config_path: str | None, budget: Budget, out: Path,
              progress: bool = True, log: Callable[[str], None] | None = None,
              ray: str | None = None) -> dict:
    """Trains both arms for every seed, evaluates every run's weights on every section's
    case, writes ``paper.json``, ``tables.md`` and ``curves.png`` in ``out``. ``ray``
    (``local`` or a cluster's address): the seeds train side by side as Ray tasks, and the
    evaluations run as Ray tasks, with the local path's figures."""
    from .. import __version__

    log = log or (lambda msg: print(msg, file=sys.stderr))
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    costs: dict[str, list[dict]] = {arm.name: [] for arm in ARMS} | {LOCAL: []}
    if ray is None:
        per_seed = [train_seed(config, seed, budget, out, progress, log)
                    for seed in budget.seeds]
    else:
        from .on_ray import train_seeds

        per_seed = train_seeds(config, budget, out, ray, log)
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


def load_budget(name: str, seeds: str | None = None) -> Budget:
    if name not in BUDGETS:
        raise CosimError(f"unknown --budget '{name}'; use {' or '.join(BUDGETS)}")
    budget = BUDGETS[name]
    if seeds:
        try:
            picked = tuple(int(s) for s in seeds.split(","))
        except ValueError:
            raise CosimError(f"--seeds {seeds}: write seeds as integers separated by "
                             "commas, e.g. --seeds 0,1") from None
        budget = Budget(**(asdict(budget) | {"seeds": picked}))
    return budget


# -- presentation ----------------------------------------------------------------------------
def _num(s: dict, fmt: str = "{:.0f}", pct: bool = False) -> str:
    if s["mean"] is None:
        return "-"
    scale = 100.0 if pct else 1.0
    text = fmt.format(s["mean"] * scale) + ("%" if pct else "")
    if s["n"] > 1:
        text += " ± " + fmt.format(s["std"] * scale) + ("%" if pct else "")
    return text


def _steps(v: float | None) -> str:
    if v is None:
        return "-"
    return f"{v / 1e6:.2f} M".replace(".00 M", " M") if v >= 1e6 else f"{v / 1e3:.0f} k"


def _ratio(ratio: dict) -> str:
    return ("≥ " if ratio["bound"] == "at least" else "") + f"{ratio['value']:.1f}×"


def collision_totals(rows: list[dict]) -> dict[str, int]:
    """Ship-ship collisions by COLREG encounter, summed over the runs' evaluations, most
    first."""
    total: dict[str, int] = {}
    for r in rows:
        for kind, e in r["collisions_by"].items():
            total[kind] = total.get(kind, 0) + e["episodes"]
    return dict(sorted(total.items(), key=lambda kv: (-kv[1], kv[0])))


def tables_markdown(result: dict) -> str:
    t, sec = result["training"], result["sections"]
    seeds = len(result["budget"]["seeds"])
    ratio = t["ratio_random_over_ilfas"]
    r = "-" if ratio["value"] is None else _ratio(ratio)
    b = result["budget"]
    caps = ", ".join(_steps(x["env_steps_cap"]) for x in t["Random"]["runs"])
    lines = [f"Budget `{b['name']}`: {seeds} seed(s); 4.2's ILFAS runs at most "
             f"{_steps(b['steps'])} env steps, Random's {b['random_factor']:g}× the same "
             f"seed's ILFAS steps to pass, at least {_steps(b['steps'])} ({caps}); "
             f"{b['episodes']} evaluation episodes per case and run.", "",
             "**4.2 Dynamic-obstacle training: env steps until 100 arrivals in 100 exams**", "",
             "| | ILFAS (ours) | Random (ours) | ILFAS (paper) | Random (paper) |",
             "| --- | ---: | ---: | ---: | ---: |"]
    for key, label, show in (("env_steps_to_pass", "env steps to pass", _steps),
                             ("wall_time_to_pass_s", "wall time to pass [s]",
                              lambda v: f"{v:.0f}")):
        ours = []
        for arm in ("ILFAS", "Random"):
            fig = t[arm][key]
            text = "-" if fig["mean"] is None else show(fig["mean"])
            ours.append(text + (f" ± {show(fig['std'])}" if fig["n"] > 1 else ""))
        paper = ([f"{_steps(a)}–{_steps(b)}" for a, b in result["paper"]["steps_to_pass"].values()]
                 if key == "env_steps_to_pass" else ["-", "-"])
        lines.append(f"| {label} | {ours[0]} | {ours[1]} | {paper[0]} | {paper[1]} |")
    lines.append(f"| runs that passed | {t['ILFAS']['reached']}/{len(t['ILFAS']['runs'])} | "
                 f"{t['Random']['reached']}/{len(t['Random']['runs'])} | | |")
    (lo_i, hi_i), (lo_r, hi_r) = (result["paper"]["steps_to_pass"][a] for a in ("ILFAS",
                                                                               "Random"))
    per_seed = ", ".join(f"seed {x['seed']} {_ratio(x)}" for x in ratio.get("per_seed", []))
    lines.append(f"| Random / ILFAS steps | {r}" + (f" ({per_seed})" if per_seed else "")
                 + f" | | {lo_r / hi_i:.0f}–{hi_r / lo_i:.0f}× | |")
    route = [x["route_stage_env_steps"] for x in t["ILFAS"]["runs"]]
    if LOCAL in t:
        local = t[LOCAL]["runs"]
        lines += ["", f"ILFAS's local stage ({ILFAS.local_stage}, from 4.2's weights, at most "
                  f"{_steps(result['budget']['local_steps'])} env steps): passed "
                  f"{t[LOCAL]['reached']}/{len(local)}; "
                  + ", ".join(f"seed {x['seed']}: " + (f"passed at {_steps(x['env_steps_to_pass'])}"
                                                      if x["reached"] else
                                                      f"{x['final_success_window']:.0%} of "
                                                      f"exams at {_steps(x['env_steps_spent'])}")
                              for x in local) + "."]
    lines += ["", "**4.1, 4.3–4.5: greedy evaluation of every run's weights** (mean ± standard "
              "deviation over seeds)", "",
              "| section | case | policy | success | paper | collisions | timeouts / left map "
              "| speed / steering actions | lane compliance | recreation zone [s] "
              "| min. distance [m] |",
              "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for number, s in sec.items():
        for arm in ("ILFAS", LOCAL, "Random", SHIPPED_RUN):
            if arm not in s:
                continue
            a = s[arm]
            paper = result["paper"]["success"].get(number, {}).get(PAPER_POLICY.get(arm))
            lines.append(
                f"| {number} {s['title']} | `{s['case']}` | {POLICY_LABEL[arm]} | "
                f"{_num(a['success'], pct=True)} | {'-' if paper is None else f'{paper:.0%}'} | "
                f"{_num(a['collisions'], pct=True)} | {_num(a['timeouts'], pct=True)} / "
                f"{_num(a['left_map'], pct=True)} | {_num(a['speed_actions'])} / "
                f"{_num(a['steering_actions'])} | {_num(a['lane_compliance'], pct=True)} | "
                f"{_num(a['recreation_zone_time'])} | {_num(a['min_distance'])} |")
    over = result.get("over_training", {})
    if any(o["success"]["n"] for o in over.values()):
        keep = _steps(result["budget"]["local_keep"])
        lines += ["", f"The unseen traffic on the local stage's weights kept every {keep} "
                  "env steps (success, in training order):", ""]
        lines += [f"- {number} `{o['case']}`: " + "; ".join(
                      f"seed {seed} " + ", ".join(f"{x['success']:.0%}" for x in rows)
                      for seed, rows in o["seeds"].items())
                  + f" (all kept: {_num(o['success'], pct=True)}, from "
                    f"{o['success']['min']:.0%} to {o['success']['max']:.0%})"
                  for number, o in over.items() if o["success"]["n"]]
    how = [f"- `{s['case']}`, {POLICY_LABEL[arm]}: " + ", ".join(
               f"{kind} {n}" for kind, n in s[arm]["collisions_by"].items())
           + f" (of {s[arm]['episodes']} episodes)"
           for s in sec.values() for arm in ("ILFAS", LOCAL, "Random", SHIPPED_RUN)
           if s.get(arm, {}).get("collisions_by")]
    if how:
        lines += ["", "How the ships collided (with ships, by COLREG encounter, summed over "
                  "seeds; the collision column also counts groundings):", "", *how]
    met = result["met"]
    lines += ["", "Route stage (4.1) promoted at: "
              + (", ".join(_steps(x) for x in route) or "-") + " env steps.",
              "Targets: " + "; ".join(
                  f"{k} {'met' if v else 'not met' if v is False else 'not measurable'}"
                  for k, v in met.items()), ""]
    return "\n".join(lines)


def plot_paper_curves(runs: list[tuple[str, int, Path]], png: Path) -> None:
    """Return, episode length, critic V(s) and the success window against env steps, every
    run of both arms on one figure (``train``'s curves, one colour per arm)."""
    from ..rl.train import plot_runs

    colours = {"ILFAS": "tab:blue", "Random": "tab:orange"}
    plot_runs([(f"{arm} seed {seed}", colours.get(arm), metrics)
               for arm, seed, metrics in runs], png,
              "Section 4.2: ILFAS curriculum vs Random traffic")
