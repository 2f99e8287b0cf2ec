"""The experiment's figures from its runs: spreads over seeds, Random's steps over ILFAS's,
the targets met, and ``tables.md`` and ``curves.png``."""

from __future__ import annotations

import math
import statistics
from pathlib import Path

from .design import (
    ILFAS,
    LOCAL,
    MEASURES,
    PAPER_POLICY,
    POLICY_LABEL,
    SECTIONS,
    SHIPPED_RUN,
    TARGETS,
    UNSEEN,
)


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


def _training_table(result: dict) -> list[str]:
    """4.2: env steps to pass, ILFAS against Random, ours and the paper's; the local stage."""
    t = result["training"]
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
    return lines


def _evaluation_table(result: dict) -> list[str]:
    """4.1, 4.3-4.5: every arm's greedy figures per section, beside the paper's."""
    sec = result["sections"]
    lines = ["", "**4.1, 4.3–4.5: greedy evaluation of every run's weights** (mean ± standard "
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
    return lines


def _notes(result: dict) -> list[str]:
    """What the tables do not hold: the kept weights over training, how ships collided,
    where the route stage promoted, which targets were met."""
    sec, lines = result["sections"], []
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
    route = [x["route_stage_env_steps"] for x in result["training"]["ILFAS"]["runs"]]
    lines += ["", "Route stage (4.1) promoted at: "
              + (", ".join(_steps(x) for x in route) or "-") + " env steps.",
              "Targets: " + "; ".join(
                  f"{k} {'met' if v else 'not met' if v is False else 'not measurable'}"
                  for k, v in met.items()), ""]
    return lines




def tables_markdown(result: dict) -> str:
    return "\n".join(_training_table(result) + _evaluation_table(result) + _notes(result))


def plot_paper_curves(runs: list[tuple[str, int, Path]], png: Path) -> None:
    """Return, episode length, critic V(s) and the success window against env steps, every
    run of both arms on one figure (``train``'s curves, one colour per arm)."""
    from ...rl.curves import plot_runs

    colours = {"ILFAS": "tab:blue", "Random": "tab:orange"}
    plot_runs([(f"{arm} seed {seed}", colours.get(arm), metrics)
               for arm, seed, metrics in runs], png,
              "Section 4.2: ILFAS curriculum vs Random traffic")
