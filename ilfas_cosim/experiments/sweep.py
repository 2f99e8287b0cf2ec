"""``ilfas-cosim sweep FILE.toml``: training settings compared over seeds, on validation.

A sweep file names the settings every run shares (``[train]``, as ``train``'s options), the
settings that vary (``[settings]``: a list of values each, or for a random search a range),
and the seeds. Each setting and seed is an ordinary ``train`` run folder under ``--out``
(resumed, or skipped once done), so a sweep can be stopped and run again. The table ranks
the settings by the best validation score of their runs (``train --validate``), mean ± sd
over seeds: never by a test suite, so a sweep is a decision a test has not seen.

::

    name = "entropy_and_risk"
    seeds = [0, 1, 2]
    search = "grid"            # every combination; "random": `samples` draws (`seed`)

    [train]                    # every run: train's options, with `reuse_sailing` for --reuse
    curriculum = "ilfas_taught"
    from_stage = "keep_clear_at_sea"
    until = "keep_clear_at_sea"
    reuse_sailing = "learned"
    steps = 800000
    keep_every = 200000
    validate = "validation"

    [settings]                 # what varies: ppo.FIELD, a config key SECTION.KEY, or a train
    "ppo.entropy_coef" = [0.001, 0.003]          # option (curriculum, steps, rollout, envs)
    "rewards.close_quarters" = [-0.5, -1.0]      # random search: { low, high, log = true }

Runs go one after the other here, or side by side as Ray tasks with ``--ray``.
"""

from __future__ import annotations

import itertools
import json
import math
import re
import statistics
import sys
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from ..config import Config, load_config
from ..errors import ConfigError, CosimError
from ..tomlcompat import read_toml

TRAIN_KEYS = {"curriculum": str, "from_stage": str, "until": str, "reuse_sailing": str,
              "steps": int, "minutes": float, "workers": int, "rollout": int, "envs": int,
              "keep_every": int, "validate": str, "control": str}
VARYING_TRAIN_KEYS = ("curriculum", "steps", "rollout", "envs")
MEASURES = ("score", "collision_free", "success", "rules_kept", "reversals_per_minute")


@dataclass(frozen=True)
class Sweep:
    name: str
    source: Path
    seeds: tuple[int, ...]
    train: dict
    points: tuple[dict, ...]  # one per setting: {name: value}


def load_sweep(path: str | Path, config: Config) -> Sweep:
    """Read and check a sweep file: one :class:`.ConfigError` line for anything wrong."""
    from ..rl.ppo import PPOConfig

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"sweep file {path} does not exist; give a .toml file (see "
                          "docs/scaling.md)")
    raw = read_toml(path, "sweep file")
    where = str(path)
    unknown = set(raw) - {"name", "description", "seeds", "search", "samples", "seed",
                          "train", "settings"}
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}; known: "
                          "name, description, seeds, search, samples, seed, [train], "
                          "[settings]")
    seeds = raw.get("seeds", [0])
    if not (isinstance(seeds, list) and seeds and all(isinstance(s, int) for s in seeds)):
        raise ConfigError(f"{where}: seeds must be a list of integers, e.g. [0, 1, 2]")
    train = dict(raw.get("train", {}))
    for key, value in train.items():
        kind = TRAIN_KEYS.get(key)
        if kind is None:
            raise ConfigError(f"{where}: [train] unknown setting '{key}'; known: "
                              f"{', '.join(sorted(TRAIN_KEYS))}")
        if not isinstance(value, kind) and not (kind is float and isinstance(value, int)):
            raise ConfigError(f"{where}: [train] {key} must be a {kind.__name__}, got "
                              f"{value!r}")
    if not train.get("validate") or not train.get("keep_every"):
        raise ConfigError(f"{where}: [train] needs validate (a validation suite) and "
                          "keep_every (env steps between the sets it sails): a sweep ranks "
                          "settings by validation")
    from ..rl.validation import check_validation_suite

    check_validation_suite(train["validate"])
    settings = raw.get("settings", {})
    if not settings:
        raise ConfigError(f"{where}: [settings] is empty; name at least one setting to vary")
    ppo_fields = {f.name for f in fields(PPOConfig)}
    for name in settings:
        _check_setting(name, ppo_fields, where)
    search = raw.get("search", "grid")
    if search == "grid":
        for name, values in settings.items():
            if not isinstance(values, list) or not values:
                raise ConfigError(f"{where}: [settings] {name} must be a list of values for a "
                                  "grid search")
        names = list(settings)
        points = [dict(zip(names, combo))
                  for combo in itertools.product(*(settings[n] for n in names))]
    elif search == "random":
        samples = raw.get("samples")
        if not isinstance(samples, int) or samples < 1:
            raise ConfigError(f"{where}: a random search needs samples = N (N >= 1)")
        rng = np.random.default_rng(raw.get("seed", 0))
        points = [{n: _draw(v, rng, f"{where}: [settings] {n}") for n, v in settings.items()}
                  for _ in range(samples)]
    else:
        raise ConfigError(f"{where}: search = {search!r}; use \"grid\" or \"random\"")
    for point in points:  # every value checked now, not an hour into the sweep
        _apply(config, train, point, where)
        _check_not_overridden(train, point, where)
    return Sweep(str(raw.get("name", path.stem)), path, tuple(seeds), train, tuple(points))


def _check_setting(name: str, ppo_fields: set[str], where: str) -> None:
    from ..config import _SECTIONS

    head, _, key = name.partition(".")
    if not key:
        if name not in VARYING_TRAIN_KEYS:
            raise ConfigError(f"{where}: [settings] unknown setting '{name}'; vary "
                              f"{', '.join(VARYING_TRAIN_KEYS)}, ppo.FIELD or SECTION.KEY")
        return
    if head == "ppo":
        if key not in ppo_fields:
            raise ConfigError(f"{where}: [settings] unknown setting '{name}'; ppo fields: "
                              f"{', '.join(sorted(ppo_fields))}")
    elif head not in _SECTIONS:
        raise ConfigError(f"{where}: [settings] unknown setting '{name}'; a config key is "
                          f"SECTION.KEY with SECTION one of {', '.join(sorted(_SECTIONS))}")


def _check_not_overridden(train: dict, point: dict, where: str) -> None:
    """A ``rewards.KEY`` setting that a stage the run trains sets itself would change
    nothing (a stage's rewards win over the config's): one line, not a sweep of equals."""
    from ..cases.curriculum import load_curriculum

    keys = [n.partition(".")[2] for n in point if n.startswith("rewards.")]
    if not keys:
        return
    curriculum = load_curriculum(point.get("curriculum", train.get("curriculum", "ilfas")),
                                 check_cases=False)
    names = [st.name for st in curriculum.stages]
    first = names.index(train["from_stage"]) if train.get("from_stage") in names else 0
    last = names.index(train["until"]) if train.get("until") in names else len(names) - 1
    for stage in curriculum.stages[first:last + 1]:
        for key in keys:
            if key in stage.rewards:
                raise ConfigError(f"{where}: [settings] rewards.{key}: stage {stage.name} of "
                                  f"{curriculum.name} sets {key} = {stage.rewards[key]:g} "
                                  "itself, which wins over the config's; vary it through "
                                  "curriculum files (curriculum = [...]) instead")


def _draw(spec: object, rng: np.random.Generator, where: str) -> object:
    if isinstance(spec, list) and spec:
        return spec[int(rng.integers(len(spec)))]
    if isinstance(spec, dict) and {"low", "high"} <= set(spec) <= {"low", "high", "log"}:
        low, high = float(spec["low"]), float(spec["high"])
        if not low < high or (spec.get("log") and low <= 0):
            raise ConfigError(f"{where}: needs low < high (and low > 0 with log = true)")
        if spec.get("log"):
            return float(math.exp(rng.uniform(math.log(low), math.log(high))))
        return float(rng.uniform(low, high))
    raise ConfigError(f"{where}: give a list of values or {{ low, high, log }} for a random "
                      "search")


def _apply(config: Config, train: dict, point: dict, where: str) -> tuple[Config, dict, dict]:
    """(config, train options, ppo fields) of one setting; a bad value is one line."""
    from ..rl.ppo import PPOConfig

    options, ppo, overrides = dict(train), {}, {}
    for name, value in point.items():
        head, _, key = name.partition(".")
        if not key:
            options[name] = value
        elif head == "ppo":
            ppo[key] = value
        else:
            overrides.setdefault(head, {})[key] = value
    try:
        made = load_config(config.source, overrides) if overrides else config
        replace(PPOConfig(), **ppo)
    except (ConfigError, TypeError) as e:
        raise ConfigError(f"{where}: [settings] {point}: {e}") from None
    return made, options, ppo


def label(point: dict) -> str:
    """A setting as a folder name: ``entropy_coef=0.003,close_quarters=-1``."""
    text = ",".join(f"{k.rpartition('.')[2]}={v}" for k, v in point.items())
    return re.sub(r"[^A-Za-z0-9=,._-]", "_", text)


def run_one(config: Config, sweep: Sweep, point: dict, seed: int, out: Path,
            progress: bool = False, log: Callable[[str], None] | None = None) -> dict:
    """One setting and seed, trained (or resumed) in ``out/<label>/seed<k>``; the best row
    of its validation."""
    from ..rl.ppo import PPOConfig
    from ..rl.train import TrainConfig, Trainer
    from ..rl.validation import best
    from .runs import train_or_resume

    made, o, ppo = _apply(config, sweep.train, point, str(sweep.source))
    folder = out / label(point) / f"seed{seed}"
    tc = TrainConfig(curriculum=o.get("curriculum", "ilfas"), out=folder, seed=seed,
                     workers=o.get("workers", 2), max_env_steps=o.get("steps", 1_000_000),
                     max_minutes=o.get("minutes", 600.0), until=o.get("until"),
                     from_stage=o.get("from_stage"), keep_every=o["keep_every"],
                     validate=o["validate"], control=o.get("control"),
                     init_sailing=_sailing(o.get("reuse_sailing")),
                     ppo=replace(PPOConfig(rollout_steps=o.get("rollout", 512),
                                           num_envs=o.get("envs", 8)), **ppo))
    command = f"ilfas-cosim sweep {sweep.source} (setting {label(point)}, seed {seed})"
    log = log or (lambda msg: print(msg, file=sys.stderr))
    summary = train_or_resume(Trainer(made, tc, command, log=log), progress)
    row = best(folder / "validation.csv")
    if row is None:
        raise CosimError(f"{folder}: the run kept no weights to validate ({summary['stop']} "
                         f"at {summary['env_steps']:,} env steps); lower keep_every below "
                         "steps")
    return {"setting": point, "seed": seed, "folder": str(folder),
            **{k: float(row[k]) for k in MEASURES}, "env_steps": int(row["env_steps"])}


def _sailing(path: str | None) -> str | None:
    """``reuse_sailing``: a checkpoint's path, or ``learned``, resolved as every command
    resolves it (one line if the shipped file is missing)."""
    if path != "learned":
        return path
    from ..policies import check_policy

    return check_policy(path)


def _sweep_task(config: Config, sweep: Sweep, point: dict, seed: int, out: Path) -> dict:
    """:func:`run_one` as a Ray task, its log in the task's own."""
    name = f"{label(point)}, seed {seed}"
    return run_one(config, sweep, point, seed, out,
                   log=lambda msg: print(f"{name}: {msg}", file=sys.stderr, flush=True))


def _runs_on_ray(config: Config, sweep: Sweep, jobs: list[tuple[dict, int]], out: Path,
                 address: str, log: Callable[[str], None]) -> list[dict]:
    """``run_one`` for every (setting, seed), as Ray tasks of the runs' worker count in
    CPUs, in the order of ``jobs``."""
    from .on_ray import run_tasks

    workers = max(1, int(sweep.train.get("workers", 2)))

    def say(i: int, run: dict) -> None:
        log(f"  {label(jobs[i][0])}, seed {jobs[i][1]}: best validation score "
            f"{run['score']:.3f} at {run['env_steps']:,} env steps")

    return run_tasks(address, _sweep_task,
                     [(config, sweep, point, seed, out) for point, seed in jobs], workers,
                     f"sweep {sweep.name} --ray", say,
                     f"a run of the sweep ([train] workers = {workers})")


def run_sweep(config: Config, sweep: Sweep, out: Path, ray: str | None = None,
              progress: bool = True, log: Callable[[str], None] | None = None) -> dict:
    """Every setting and seed; ``out/sweep.json`` and ``out/sweep.md``."""
    log = log or (lambda msg: print(msg, file=sys.stderr))
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(p, s) for p in sweep.points for s in sweep.seeds]
    log(f"sweep {sweep.name}: {len(sweep.points)} settings x {len(sweep.seeds)} seeds = "
        f"{len(jobs)} runs" + (" as Ray tasks" if ray else ", one after the other"))
    if ray is None:
        runs = []
        for p, s in jobs:
            log(f"{label(p)}, seed {s}")
            runs.append(run_one(config, sweep, p, s, out, progress, log=lambda m: log(f"  {m}")))
    else:
        runs = _runs_on_ray(config, sweep, jobs, out, ray, log)
    result = {"sweep": sweep.name, "file": str(sweep.source), "seeds": list(sweep.seeds),
              "train": sweep.train, "runs": runs, "table": table(sweep, runs)}
    (out / "sweep.json").write_text(json.dumps(result, indent=1))
    (out / "sweep.md").write_text(markdown(result))
    return result


def table(sweep: Sweep, runs: list[dict]) -> list[dict]:
    """Per setting: each measure's mean and sd over its seeds, best score first."""
    rows = []
    for point in sweep.points:
        mine = [r for r in runs if r["setting"] == point]
        row = {"setting": point, "label": label(point), "seeds": len(mine)}
        for k in MEASURES:
            v = [r[k] for r in mine]
            row[k] = {"mean": statistics.fmean(v),
                      "std": statistics.stdev(v) if len(v) > 1 else 0.0}
        rows.append(row)
    return sorted(rows, key=lambda r: -r["score"]["mean"])


def markdown(result: dict) -> str:
    head = ("| setting | seeds | validation score | collision-free | arrivals | every rule "
            "kept | helm reversals a minute |\n| --- | ---: | ---: | ---: | ---: | ---: | "
            "---: |\n")
    lines = [f"# Sweep {result['sweep']} ({result['file']}), on the validation suite "
             f"{result['train']['validate']}\n",
             "Best validation row of each run, mean ± sd over seeds "
             f"{', '.join(map(str, result['seeds']))}. No test suite took part.\n", head]
    for r in result["table"]:
        cells = [f"{r['score']['mean']:.3f} ± {r['score']['std']:.3f}"]
        cells += [f"{r[k]['mean']:.0%} ± {r[k]['std']:.0%}" for k in MEASURES[1:4]]
        cells.append(f"{r[MEASURES[4]]['mean']:.2f} ± {r[MEASURES[4]]['std']:.2f}")
        lines.append(f"| {r['label']} | {r['seeds']} | " + " | ".join(cells) + " |\n")
    return "".join(lines[:2]) + "\n" + "".join(lines[2:])
