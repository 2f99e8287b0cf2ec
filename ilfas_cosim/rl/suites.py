"""``eval --suite``: every case of a suite sailed on its fixed seeds, the figures combined.

A suite's figures are over all its episodes, not a mean of its cases' means: Imazu's 22
situations weigh alike because each sails 5 episodes, and the encounter suite's cases weigh
by how many episodes the suite gives them. The COLREG figures (``ilfas_cosim.colreg``)
come from each episode's judged encounters, so they combine exactly.
"""

from __future__ import annotations

import math
import statistics
from collections import Counter
from collections.abc import Callable
from pathlib import Path

from ..cases.suite import Suite
from ..colreg import RULE_ORDER
from ..config import Config
from .evaluate import evaluate

RULE_NAMES = {"13": "13 overtaking", "14": "14 head-on", "15/16": "15/16 give way",
              "17": "17 stand on", "2": "2 stopped ship"}


def evaluate_suite(config: Config, suite: Suite, policy: str,
                   progress: Callable[[str, int], object] | None = None,
                   control: str | None = None, workers: int = 1,
                   render: Path | None = None, ray: str | None = None) -> dict:
    """Every case of ``suite`` with ``policy``; ``progress(case, episode)`` per episode."""
    cases = []
    for c in suite.cases:
        cases.append(evaluate(config, c.case, policy, c.episodes, c.seed,
                              progress=(lambda ep, row, case=c.case: progress(case, ep))
                              if progress else None,
                              control=control, workers=workers, render=render, ray=ray))
    return {"suite": suite.name, "policy": policy, "control": cases[0]["control"],
            "summary": combine(cases), "cases": cases}


def combine(cases: list[dict]) -> dict:
    """The suite's figures from its cases' (``evaluate``'s) figures."""
    episodes = [(c["case"], e) for c in cases for e in c["per_episode"]]
    n = len(episodes)
    encounters = [x for _, e in episodes for x in e["detail"]]
    rules = {}
    for rule in RULE_ORDER:
        judged = [x for x in encounters if x["rule"] == rule]
        ok = sum(x["complied"] for x in judged)
        rules[rule] = {"applicable": len(judged), "complied": ok,
                       "share": ok / len(judged) if judged else None}
    hulls = [e["closest_hull"] for _, e in episodes if e["closest_hull"] is not None]
    centres = [e["closest_centre"] for _, e in episodes if e["closest_centre"] is not None]
    failures: Counter = Counter()
    where: dict[tuple[str, str], list[str]] = {}
    for case, e in episodes:
        for x in e["detail"]:
            for reason in x["failures"]:
                key = (x["rule"], reason)
                failures[key] += 1
                named = where.setdefault(key, [])
                tag = f"{Path(case).stem} {x['ship']}"
                if tag not in named and len(named) < 6:
                    named.append(tag)

    def weighted(key: str) -> float:
        vals = [(c[key], c["episodes"]) for c in cases if math.isfinite(c[key])]
        total = sum(w for _, w in vals)
        return sum(v * w for v, w in vals) / total if total else math.nan

    arrivals = [(c["path_ratio"], c["success"] * c["episodes"]) for c in cases
                if math.isfinite(c["path_ratio"]) and c["success"] > 0]
    weight = sum(w for _, w in arrivals)
    return {
        "episodes": n,
        "success": sum(c["success"] * c["episodes"] for c in cases) / n,
        "collision_free": sum(e["outcome"] not in ("collision", "grounding")
                              for _, e in episodes) / n,
        "complied_episodes": sum(e["complied"] == e["encounters"] for _, e in episodes) / n,
        "encounters": len(encounters),
        "outside_domain": (sum(x["outside_domain"] for x in encounters) / len(encounters)
                           if encounters else None),
        "rules": rules,
        "closest_centre": min(centres, default=None),
        "closest_hull": min(hulls, default=None),
        "median_closest_hull": statistics.median(hulls) if hulls else None,
        "reversals_per_minute": weighted("reversals_per_minute"),
        "steering_actions": weighted("steering_actions"),
        "speed_actions": weighted("speed_actions"),
        "path_ratio": sum(v * w for v, w in arrivals) / weight if weight else math.nan,
        "failures": [{"rule": r, "reason": why, "count": k, "where": where[(r, why)]}
                     for (r, why), k in failures.most_common(12)],
    }


def _share(x: float | None) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.0%}"


def _metres(x: float | None) -> str:
    return "-" if x is None else f"{x:.0f} m"


def summary_lines(r: dict) -> list[str]:
    """A suite's figures in words, for the terminal."""
    s = r["summary"]
    rules = ", ".join(f"{RULE_NAMES[k]} {v['complied']}/{v['applicable']}"
                      for k, v in s["rules"].items() if v["applicable"])
    lines = [f"suite {r['suite']} with policy {r['policy']} on {r['control']}, "
             f"{s['episodes']} episodes:",
             f"  collision-free {_share(s['collision_free'])}, success "
             f"{_share(s['success'])}, every rule kept in {_share(s['complied_episodes'])} "
             "of episodes",
             f"  {s['encounters']} encounters, {_share(s['outside_domain'])} outside the ship "
             f"domain; closest approach {_metres(s['closest_centre'])} centre to centre, "
             f"{_metres(s['closest_hull'])} hull to hull (median per episode "
             f"{_metres(s['median_closest_hull'])})",
             f"  rules complied: {rules or 'no encounters'}",
             f"  helm: {s['reversals_per_minute']:.2f} reversals per minute, "
             f"{s['steering_actions']:.1f} steering and {s['speed_actions']:.1f} speed orders "
             "per episode; path " + ("- (no arrival)" if math.isnan(s["path_ratio"]) else
                                      f"{s['path_ratio']:.2f} x the no-traffic route")]
    for f in s["failures"][:6]:
        why = f["reason"] if f["reason"].startswith("rule") else \
            f"rule {f['rule']}: {f['reason']}"
        lines.append(f"  failed {f['count']}x {why} ({', '.join(f['where'])})")
    return lines


def suite_table(results: list[tuple[str, dict]]) -> str:
    """Policies (rows) by suite figures, one block per suite: the comparison table."""
    head = ["collision-free", "success", "outside domain", *(f"R{k}" for k in RULE_ORDER[:4]),
            "closest hull", "median hull", "reversals/min", "steering", "path"]
    out = []
    for suite in dict.fromkeys(r["suite"] for _, r in results):
        rows = [(label, r["summary"]) for label, r in results if r["suite"] == suite]
        width = max(len(label) for label, _ in rows + [("policy", None)])
        out.append(f"suite {suite} ({rows[0][1]['episodes']} episodes):")
        cols = [max(len(h), 6) for h in head]
        out.append("  " + "policy".ljust(width) + "".join(f"  {h:>{w}}"
                                                          for h, w in zip(head, cols)))
        for label, s in rows:
            cells = [_share(s["collision_free"]), _share(s["success"]),
                     _share(s["outside_domain"]),
                     *(_share(s["rules"][k]["share"]) for k in RULE_ORDER[:4]),
                     _metres(s["closest_hull"]), _metres(s["median_closest_hull"]),
                     f"{s['reversals_per_minute']:.2f}", f"{s['steering_actions']:.1f}",
                     "-" if math.isnan(s["path_ratio"]) else f"{s['path_ratio']:.2f}"]
            out.append("  " + label.ljust(width) + "".join(f"  {c:>{w}}"
                                                           for c, w in zip(cells, cols)))
    return "\n".join(out)
