"""``ilfas-cosim eval``: a policy over many episodes of a case, with the paper's measures.

Episodes run through the product's own episode loop (:func:`.run_episode`, in one process,
no recording), so they are what ``ilfas-cosim run`` would do. The report gives success
(arrivals), collisions (with ships or structures; groundings count), timeouts, lane
compliance, recreation-zone time, minimum distance to other ships, and the speed and
steering control actions per episode (paper Tables 3-5). Collisions with ships are counted
by COLREG encounter (overtaking, head-on, crossing, ...: ``cosim.encounters``) and by the
ship struck, which says what the policy has not learnt. A case whose own ship has several
missions (``[[own.alternatives]]``) is also broken down by mission, so a weak way in or out
shows by name rather than hiding in the mean.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable
from pathlib import Path

from ..cases.model import load_case_file
from ..cases.traffic import CaseTraffic
from ..config import Config
from ..cosim.world import load_harbour
from ..episodes import EpisodeSummary, LocalAgents, run_episode
from ..errors import ConfigError
from .control import control_layer


def evaluate(config: Config, case: str, policy: str, episodes: int, seed: int = 10_000,
             progress: Callable[[int, EpisodeSummary], object] | None = None,
             control: str | None = None, workers: int = 1) -> dict:
    """``control``: a learned Control checkpoint for every ship instead of the PID.
    ``workers`` > 1 sails the episodes in that many processes; each episode depends only on
    its seed, so the figures are the same as in one process."""
    rows: list[dict | None] = [None] * episodes
    if workers > 1 and episodes > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(min(workers, episodes), mp.get_context("spawn"),
                                 initializer=_start_sailor,
                                 initargs=(config, case, policy, control)) as pool:
            jobs = {pool.submit(_sail_one, ep, seed + ep): ep for ep in range(episodes)}
            for job in as_completed(jobs):
                rows[jobs[job]], summary = job.result()
                if progress is not None:
                    progress(jobs[job], summary)
    else:
        sailor = _Sailor(config, case, policy, control)
        try:
            for ep in range(episodes):
                rows[ep], summary = sailor.sail(ep, seed + ep)
                if progress is not None:
                    progress(ep, summary)
        finally:
            sailor.close()
    return _figures(rows, case, policy, control, seed)


class _Sailor:
    """One case's traffic and agents, reused episode after episode."""

    def __init__(self, config: Config, case: str, policy: str, control: str | None) -> None:
        harbour = load_harbour(config.world.map)
        self.traffic = CaseTraffic(load_case_file(case, harbour), config, harbour,
                                   control=control_layer(control, config) if control else None)
        self.agents = LocalAgents(self.traffic, policy)

    def sail(self, episode: int, seed: int):
        s = run_episode(self.traffic, self.agents, episode, seed)
        m = self.traffic.sim.metrics.summary(0)
        return {"mission": self.traffic.mission_name, "outcome": s.outcome, "steps": s.steps,
                "lane": s.lane_compliance, "recreation": m["recreation_zone_time"],
                "min_distance": s.min_distance, "speed_actions": s.speed_actions,
                "steering_actions": s.steering_actions, "helm_reversals": m["helm_reversals"],
                "contact": s.contact}, s

    def close(self) -> None:
        self.traffic.sim.close()


_SAILOR: _Sailor | None = None  # a worker process's own


def _start_sailor(config: Config, case: str, policy: str, control: str | None) -> None:
    import atexit

    import torch

    global _SAILOR
    torch.set_num_threads(1)  # one core per worker: the workers fill the machine
    _SAILOR = _Sailor(config, case, policy, control)
    atexit.register(_SAILOR.close)


def _sail_one(episode: int, seed: int):
    return _SAILOR.sail(episode, seed)


def _figures(rows: list[dict], case: str, policy: str, control: str | None,
             seed: int) -> dict:
    n = len(rows)
    outcomes = [r["outcome"] for r in rows]

    def mean(key: str) -> float:
        vals = [r[key] for r in rows if math.isfinite(r[key])]
        return statistics.fmean(vals) if vals else math.nan

    return {"case": case, "policy": policy, "control": control or "PID autopilot",
            "episodes": n, "seed": seed,
            "success": outcomes.count("arrival") / n,
            "collisions": sum(o in ("collision", "grounding") for o in outcomes) / n,
            "timeouts": outcomes.count("timeout") / n,
            "left_map": outcomes.count("left_map") / n,
            "lane_compliance": mean("lane"), "recreation_zone_time": mean("recreation"),
            "min_distance": min((r["min_distance"] for r in rows), default=math.inf),
            "speed_actions": mean("speed_actions"),
            "steering_actions": mean("steering_actions"),
            "helm_reversals": mean("helm_reversals"), "steps": mean("steps"),
            "by_mission": by_mission(rows), "collisions_by": collisions_by(rows)}


def collisions_by(rows: list[dict]) -> dict[str, dict]:
    """The ship-ship collisions by COLREG encounter (``cosim.encounters``), most first: how
    many, and with which ships."""
    out: dict[str, dict] = {}
    for r in rows:
        c = r.get("contact")
        if c is None:
            continue
        e = out.setdefault(c["encounter"], {"episodes": 0, "with": {}})
        e["episodes"] += 1
        e["with"][c["with"]] = e["with"].get(c["with"], 0) + 1
    return dict(sorted(out.items(), key=lambda kv: (-kv[1]["episodes"], kv[0])))


def by_mission(rows: list[dict]) -> dict[str, dict]:
    """Episodes, success and the failures' outcomes per mission ({} for a one-mission case)."""
    out: dict[str, dict] = {}
    for r in rows:
        if not r["mission"]:
            continue
        m = out.setdefault(r["mission"], {"episodes": 0, "arrivals": 0, "failures": {}})
        m["episodes"] += 1
        if r["outcome"] == "arrival":
            m["arrivals"] += 1
        else:
            m["failures"][r["outcome"]] = m["failures"].get(r["outcome"], 0) + 1
    for m in out.values():
        m["success"] = m["arrivals"] / m["episodes"]
    return dict(sorted(out.items()))


def policies_in(folder: Path) -> list[tuple[str, Path]]:
    """Every set of weights a training run left, as (label, file), oldest first: those kept
    with ``train --keep-every`` (``folder`` is the run, its ``weights/``, or any folder of
    kept weights), then the run's ``sailing.pt`` unless it is the last one kept. So one
    ``eval`` judges a run over its weights, not over its last ones alone."""
    from .checkpoint import kept_weights, load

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


def case_label(case: str) -> str:
    """A case as a table names it: a case file by its file name, not its whole path."""
    return Path(case).stem if case.endswith(".toml") else case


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
        + f"; {r['steps']:.0f} decisions",
        *(f"  {name}: {m['arrivals']}/{m['episodes']} arrived"
          + "".join(f", {k} {v}" for k, v in sorted(m["failures"].items()))
          for name, m in r.get("by_mission", {}).items()),
        *(f"  collisions {kind}: {e['episodes']} ("
          + ", ".join(f"{ship} {n}" for ship, n in sorted(e["with"].items(),
                                                           key=lambda kv: (-kv[1], kv[0])))
          + ")" for kind, e in r.get("collisions_by", {}).items())])
