"""``ilfas-cosim eval``: a policy over many episodes of a case, with the paper's measures.

Episodes sail on the vector environment (:class:`.SailingBatch`, ``num_envs`` at once per
process, their physics in one C call), each driven exactly as ``ilfas-cosim run`` drives
it: the own ship by its pilot (:func:`.make_pilot`, the learned one reading its goal
through the Mission layer's :class:`.MissionGoal`), the neighbours by the case's follower,
no stall limit. Each episode depends only on its seed, so the figures are those of ``run``
and the same for any ``workers`` and ``num_envs`` (a test holds them to the per-episode
loop, float for float). The report gives success (arrivals), collisions (with ships or
structures; groundings count), timeouts, lane compliance, recreation-zone time, minimum
distance to other ships, and the speed and steering control actions per episode (paper
Tables 3-5). Collisions with ships are counted by COLREG encounter (overtaking, head-on,
crossing, ...: ``cosim.encounters``) and by the ship struck, which says what the policy has
not learnt. A case whose own ship has several missions (``[[own.alternatives]]``) is also
broken down by mission, so a weak way in or out shows by name rather than hiding in the
mean.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable
from pathlib import Path

from ..colreg import aggregate
from ..config import Config
from ..envs.episode import EpisodeResult
from ..errors import ConfigError
from ..policies import check_policy
from . import NUM_ENVS
from .fleet import Fleet, case_label


def evaluate(config: Config, case: str, policy: str, episodes: int, seed: int = 10_000,
             progress: Callable[[int, dict], object] | None = None,
             control: str | None = None, workers: int = 1, num_envs: int = NUM_ENVS,
             render: Path | None = None, ray: str | None = None) -> dict:
    """``control``: a learned Control checkpoint for every ship instead of the PID.
    ``workers`` > 1 sails the episodes in that many processes, each ``num_envs`` at a time;
    ``ray`` (``local`` or a cluster's address): that many Ray tasks at a time instead. Each
    episode depends only on its seed, so the figures depend on none of these.
    ``render``: a folder to draw the case's first episode in (its tracks and encounters)."""
    rows: list[EpisodeResult | None] = [None] * episodes
    jobs = [[(ep, seed + ep) for ep in range(start, min(start + num_envs, episodes))]
            for start in range(0, episodes, num_envs)]
    if ray is not None:
        from .ray_eval import sail

        check_policy(policy, config)  # one clear line here, not from inside an actor
        for ep, row in sail(config, case, policy, control, num_envs, render, jobs,
                            max(1, workers), ray):
            rows[ep] = row
            if progress is not None:
                progress(ep, row)
    elif workers > 1 and len(jobs) > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(min(workers, len(jobs)), mp.get_context("spawn"),
                                 initializer=_start_fleet,
                                 initargs=(config, case, policy, control, num_envs,
                                           render)) as pool:
            for job in as_completed([pool.submit(_sail_many, j) for j in jobs]):
                for ep, row in job.result():
                    rows[ep] = row
                    if progress is not None:
                        progress(ep, row)
    else:
        fleet = Fleet(config, case, policy, control, num_envs, render)
        try:
            for j in jobs:
                for ep, row in fleet.sail(j):
                    rows[ep] = row
                    if progress is not None:
                        progress(ep, row)
        finally:
            fleet.close()
    return _figures(rows, case, policy, control, seed)


_FLEET: Fleet | None = None  # a worker process's own


def _start_fleet(config: Config, case: str, policy: str, control: str | None,
                 num_envs: int, render: Path | None) -> None:
    import atexit

    import torch

    global _FLEET
    torch.set_num_threads(1)  # one core per worker: the workers fill the machine
    _FLEET = Fleet(config, case, policy, control, num_envs, render)
    atexit.register(_FLEET.close)


def _sail_many(jobs: list[tuple[int, int]]) -> list[tuple[int, EpisodeResult]]:
    return _FLEET.sail(jobs)


def _figures(rows: list[EpisodeResult], case: str, policy: str, control: str | None,
             seed: int) -> dict:
    n = len(rows)
    outcomes = [r.outcome for r in rows]

    def mean(key: str) -> float:
        vals = [getattr(r, key) for r in rows if math.isfinite(getattr(r, key))]
        return statistics.fmean(vals) if vals else math.nan

    return {"case": case, "policy": policy, "control": control or "PID autopilot",
            "episodes": n, "seed": seed,
            "success": outcomes.count("arrival") / n,
            "collisions": sum(o in ("collision", "grounding") for o in outcomes) / n,
            "timeouts": outcomes.count("timeout") / n,
            "left_map": outcomes.count("left_map") / n,
            "lane_compliance": mean("lane_compliance"),
            "recreation_zone_time": mean("recreation_time"),
            "min_distance": min((r.min_distance for r in rows), default=math.inf),
            "speed_actions": mean("speed_actions"),
            "steering_actions": mean("steering_actions"),
            "helm_reversals": mean("helm_reversals"), "helm_held": mean("helm_held"),
            "steps": mean("steps"),
            "reversals_per_minute": mean("reversals_per_minute"),
            "path_ratio": mean("path_ratio"),
            "by_mission": by_mission(rows), "collisions_by": collisions_by(rows),
            "colreg": aggregate([r.judgement for r in rows]),
            "per_episode": [{"seed": seed + ep, "outcome": r.outcome,
                             "steering_actions": r.steering_actions,
                             "speed_actions": r.speed_actions,
                             **r.judgement.row()} for ep, r in enumerate(rows)]}


def collisions_by(rows: list[EpisodeResult]) -> dict[str, dict]:
    """The ship-ship collisions by COLREG encounter (``cosim.encounters``), most first: how
    many, and with which ships."""
    out: dict[str, dict] = {}
    for r in rows:
        c = r.contact
        if c is None:
            continue
        e = out.setdefault(c["encounter"], {"episodes": 0, "with": {}})
        e["episodes"] += 1
        e["with"][c["with"]] = e["with"].get(c["with"], 0) + 1
    return dict(sorted(out.items(), key=lambda kv: (-kv[1]["episodes"], kv[0])))


def by_mission(rows: list[EpisodeResult]) -> dict[str, dict]:
    """Episodes, success and the failures' outcomes per mission ({} for a one-mission case)."""
    out: dict[str, dict] = {}
    for r in rows:
        if not r.mission_name:
            continue
        m = out.setdefault(r.mission_name, {"episodes": 0, "arrivals": 0, "failures": {}})
        m["episodes"] += 1
        if r.outcome == "arrival":
            m["arrivals"] += 1
        else:
            m["failures"][r.outcome] = m["failures"].get(r.outcome, 0) + 1
    for m in out.values():
        m["success"] = m["arrivals"] / m["episodes"]
    return dict(sorted(out.items()))


def policies_in(folder: Path) -> list[tuple[str, Path]]:
    """Every set of weights a training run left, as (label, file), oldest first: those kept
    with ``train --keep-every`` (``folder`` is the run, its ``weights/``, or any folder of
    kept weights), then the run's ``sailing.pt`` unless it is the last one kept. So one
    ``eval`` judges a run over its weights, not over its last ones alone."""
    from ..models.checkpoint import kept_weights, load

    folder = Path(folder).resolve()  # "." inside weights/ is weights/
    kept = kept_weights(folder)
    run = folder.parent if kept and folder.name == "weights" else folder
    if not kept:
        kept = kept_weights(run / "weights")
    out = [(f"{steps:,} steps", f) for steps, f in kept]
    final = run / "sailing.pt"
    if final.is_file():
        steps = load(final).get("train", {}).get("env_steps")
        if not kept or steps != kept[-1][0]:
            out.append((f"sailing.pt, {steps:,} steps" if isinstance(steps, int)
                        else "sailing.pt", final))
    if not out:
        raise ConfigError(f"{folder} holds no Sailing weights; give a checkpoint (.pt), or a "
                          "run folder whose run kept its weights (train --keep-every STEPS)")
    return out


def table(rows: list[tuple[str, dict]]) -> str:
    """Success and collisions of each policy (row) on each case (column), as sailed."""
    policies = list(dict.fromkeys(label for label, _ in rows))
    cases = list(dict.fromkeys(case_label(r["case"]) for _, r in rows))
    cell = {(label, case_label(r["case"])): f"{r['success']:.0%} / {r['collisions']:.0%}"
            for label, r in rows}
    width = max(len(p) for p in policies + ["weights"])
    cols = [max(len(c), 11) for c in cases]
    n = rows[0][1]
    lines = [f"success / collisions, {_episodes(n['episodes'])} each (seeds {n['seed']}.."
             f"{n['seed'] + n['episodes'] - 1}):",
             "  " + "weights".ljust(width) + "".join(f"  {c:>{w}}" for c, w in zip(cases, cols))]
    for p in policies:
        lines.append("  " + p.ljust(width) + "".join(
            f"  {cell.get((p, c), '-'):>{w}}" for c, w in zip(cases, cols)))
    return "\n".join(lines)


def _episodes(n: int) -> str:
    return f"{n} episode" + ("" if n == 1 else "s")


def report(r: dict) -> str:
    d = "-" if math.isinf(r["min_distance"]) else f"{r['min_distance']:.0f} m"
    return "\n".join([
        f"{r['case']} with policy {r['policy']} on {r['control']}, {_episodes(r['episodes'])} "
        f"(seeds "
        f"{r['seed']}..{r['seed'] + r['episodes'] - 1}):",
        f"  success {r['success']:.0%}, collisions {r['collisions']:.0%}, timeouts "
        f"{r['timeouts']:.0%}, left the map {r['left_map']:.0%}",
        f"  lane compliance {r['lane_compliance']:.0%}, recreation-zone time "
        f"{r['recreation_zone_time']:.0f} s, minimum distance {d}",
        f"  control actions per episode: {r['speed_actions']:.1f} speed, "
        f"{r['steering_actions']:.1f} steering"
        + (f" ({r['helm_reversals']:.1f} of them the other way from the last)"
           if "helm_reversals" in r else "")  # an evaluation saved before they were counted
        + (f"; {r['helm_held']:.1f} orders the other way not obeyed (the helm's hold)"
           if r.get("helm_held") else "")
        + f"; {r['steps']:.0f} decisions",
        *(f"  {name}: {m['arrivals']}/{m['episodes']} arrived"
          + "".join(f", {k} {v}" for k, v in sorted(m["failures"].items()))
          for name, m in r.get("by_mission", {}).items()),
        *_colreg_lines(r),
        *(f"  collisions {kind}: {e['episodes']} ("
          + ", ".join(f"{ship} {n}" for ship, n in sorted(e["with"].items(),
                                                           key=lambda kv: (-kv[1], kv[0])))
          + ")" for kind, e in r.get("collisions_by", {}).items())])


def _colreg_lines(r: dict) -> list[str]:
    """The judged encounters in words (``docs/colreg.md``); none for an evaluation saved
    before they were judged, or one without encounters."""
    c = r.get("colreg")
    if not c or not c["encounters"]:
        return []
    rules = ", ".join(f"{k} {v['complied']}/{v['applicable']}" for k, v in c["rules"].items()
                      if v["applicable"])
    hull = "-" if c["closest_hull"] is None else f"{c['closest_hull']:.0f} m"
    path = r.get("path_ratio", math.nan)
    return [f"  {c['encounters']} encounters, {c['outside_domain']:.0%} outside the ship "
            f"domain, closest {hull} hull to hull; rules kept: {rules}",
            f"  helm: {r['reversals_per_minute']:.2f} reversals per minute; path "
            + ("-" if math.isnan(path) else f"{path:.2f} x the no-traffic route")]
