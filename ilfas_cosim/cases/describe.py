"""A case file or a curriculum in words, as ``ilfas-cosim cases show`` prints it."""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np

from .actions import Action
from .curriculum import Curriculum
from .encounter import Target
from .model import Case, CaseFile


def _where(p: np.ndarray | str) -> str:
    if isinstance(p, str):
        return p
    return f"({p[0]:.0f}, {p[1]:.0f})"


def _action(a: Action) -> str:
    args = ", ".join(f"{f.name}={getattr(a, f.name)}" for f in fields(a))
    return f"{type(a).__name__}({args})"


def _case(c: Case) -> list[str]:
    start = c.start if isinstance(c.start, str) else \
        f"({c.start[0]:.0f}, {c.start[1]:.0f}) heading {math.degrees(c.start[2]):.0f} deg"
    lines = [f"  case {c.index} '{c.name}': {c.ships} x {c.vessel_name}, start {start}"
             + (f", column spacing {c.spacing:g} m" if c.spacing else "")
             + (f", every {c.interval:g} s" if c.interval else "")
             + (f", from t = {c.start_time:g} s" if c.start_time else "")
             + f", goal {_where(c.goal)}"]
    for ev in c.events:
        acts = ", ".join(_action(a) for a in ev.actions) or "no actions"
        lines.append(f"    event {ev.index} '{ev.name}' -> {_where(ev.waypoint)}: {acts}")
    return lines


def describe_case_file(cf: CaseFile) -> str:
    o = cf.own
    lines = [f"{cf.name}: {cf.description}", f"  source: {cf.source}",
             f"  own ship: {o.preset} from ({o.start[0]:.0f}, {o.start[1]:.0f}) heading "
             f"{math.degrees(o.start[2]):.0f} deg to {_where(o.goal)}",
             f"  neighbours: {cf.neighbours} allocated of {cf.defined_ships} the cases define"
             + (f", and {len(cf.targets)} encounter target(s)" if cf.targets else "")]
    if cf.harbour is not None:
        lines.insert(2, f"  map: {cf.harbour.source}")
    for c in cf.cases:
        lines += _case(c)
    for t in cf.targets:
        lines.append(_target(t))
    return "\n".join(lines)


def _span(r: tuple[float, float] | None, unit: str) -> str | None:
    if r is None:
        return None
    return f"{r[0]:g}{unit}" if r[0] == r[1] else f"{r[0]:g} to {r[1]:g}{unit}"


def _target(t: Target) -> str:
    """One encounter target: how it is placed, and how it behaves."""
    parts = [("type", " or ".join(t.types) or None), ("course", _span(t.course, " deg")),
             ("bearing", _span(t.bearing, " deg")),
             ("speed ratio", _span(t.speed_ratio, "")), ("speed", _span(t.speed, " m/s")),
             ("cpa", _span(t.cpa, " m")), ("tcpa", _span(t.tcpa, " s"))]
    placed = ", ".join(f"{k} {v}" for k, v in parts if v)
    return (f"  target '{t.name}': {t.vessel_name}, {placed}; "
            + ("gives way as the rules ask" if t.avoid else "stands on (avoid = false)")
            + ("" if t.collide_with_targets else ", passes through other targets"))


def describe_curriculum(cur: Curriculum) -> str:
    """A curriculum's stages in training order: what each trains on, how it promotes, what
    it replays and which rewards it changes."""
    lines = [f"curriculum {cur.name}: {cur.description}"]
    for k, s in enumerate(cur.stages, 1):
        cases = ", ".join(f"{c} x{w:g}" for c, w in s.cases.items())
        lines.append(f"  {k}. {s.name} ({s.kind}): {cases}")
        rule = f"promotes at {s.threshold:.0%} of the last {s.window} exams"
        if s.final_exam_after:
            rule += f", then a final of {s.window} after {s.final_exam_after} passed in a row"
        if s.max_episodes:
            rule += f", or after {s.max_episodes} episodes"
        lines.append(f"     {rule}")
        if s.replay:
            lines.append(f"     replays earlier stages' cases in {s.replay:.0%} of its episodes"
                         f" (by {s.replay_by})" + (f", anchored ({s.anchor:g})" if s.anchor
                                                   else ""))
        if s.rewards:
            lines.append("     rewards: " + ", ".join(f"{key} = {value:g}"
                                                     for key, value in s.rewards.items()))
    return "\n".join(lines)
