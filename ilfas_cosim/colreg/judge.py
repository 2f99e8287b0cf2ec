"""The rules applied: each encounter's window (from the risk's start to the closest
approach), what rules 13-17 ask in it, and every episode's judgement and their aggregate."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from ..config import ColregConfig
from ..cosim.encounters import ENCOUNTERS, STOPPED, encounter
from .hulls import cpa_tcpa, hull_distance
from .records import (
    FAILURES_LISTED,
    NAMES_LISTED,
    RULE_ORDER,
    RULES,
    Encounter,
    Judgement,
    Tracks,
    json_number,
)

# ---------------------------------------------------------------------------- one encounter


@dataclass(frozen=True)
class _Window:
    """One encounter's samples, from its start to its closest approach (inclusive)."""

    time: np.ndarray  # (W,) s
    alteration: np.ndarray  # (W,) deg, + starboard
    speed_change: np.ndarray  # (W,) fraction of the speed at the start
    tcpa: np.ndarray  # (W,) s, predicted
    hull_cpa: np.ndarray  # (W,) m, predicted CPA less both half lengths, floored at 0
    ahead: np.ndarray  # (W or W + 1,) m: own's midship along the target's course ...
    abeam: np.ndarray  # ... and across it (+ starboard); one sample past the CPA if sailing
    target_length: float
    domain: float
    port_side_at_closest: bool  # the target on own's port side at the closest approach


def _crossed_ahead(w: _Window) -> bool:
    """Own's midship crossed the target's course line ahead of the target's bow."""
    y, x = w.abeam, w.ahead
    cross = np.flatnonzero((np.sign(y[:-1]) != np.sign(y[1:])) & (y[:-1] != 0.0))
    f = y[cross] / (y[cross] - y[cross + 1])
    return bool((x[cross] + f * (x[cross + 1] - x[cross]) > 0.5 * w.target_length).any())


def _substantial(w: _Window, c: ColregConfig) -> np.ndarray:
    return (np.abs(w.alteration) >= c.course_alteration) | (np.abs(w.speed_change)
                                                            >= c.speed_alteration)


def _needs_action(w: _Window) -> bool:
    """The meeting as predicted at the start passes inside the domain (hull to hull): the
    rules ask for action. A pass already predicted clear asks only not to spoil it."""
    return bool(w.hull_cpa[0] < w.domain)


def _turned_to_port(w: _Window, c: ColregConfig) -> bool:
    """More than ``port_tolerance`` to port while the ships were at risk (predicted hull CPA
    inside the domain), from the first such sample: a turn the route asks for while the
    pass is predicted clear (leaving a berth, following a channel) is no turn to port."""
    risk = np.flatnonzero(w.hull_cpa < w.domain)
    if not risk.size:
        return False
    span = w.alteration[risk[0]:risk[-1] + 1]
    return bool((span - span[0]).min() < -c.port_tolerance)


def _head_on(w: _Window, c: ColregConfig, outside: bool) -> list[str]:
    out = []
    if _needs_action(w):
        if w.alteration.max() < c.course_alteration:
            out.append("rule 14: no turn to starboard")
        if not (w.port_side_at_closest or outside):
            out.append("rule 14: passed starboard to starboard")
    elif not outside:
        out.append("rule 14: inside the domain")
    if _turned_to_port(w, c):
        out.append("rule 14: turned to port")
    return out


def _give_way(w: _Window, c: ColregConfig, outside: bool, tcpa_at_start: float) -> list[str]:
    out = [] if outside else ["rule 15: inside the domain"]
    if _crossed_ahead(w):
        out.append("rule 15: crossed ahead")
    if _needs_action(w):
        acts = np.flatnonzero(_substantial(w, c))
        if not acts.size:
            out.append("rule 16: no substantial action")
        elif w.time[acts[0]] - w.time[0] > c.early * tcpa_at_start:
            out.append("rule 16: late")
    if _turned_to_port(w, c):
        out.append("rule 16: turned to port")
    return out


def _stand_on(w: _Window, c: ColregConfig, from_port: bool) -> list[str]:
    failed = np.flatnonzero((w.tcpa >= 0.0) & (w.tcpa < c.stand_on_acts)
                            & (w.hull_cpa < w.domain))
    keep = failed[0] + 1 if failed.size else len(w.time)  # own's state at that sample counts
    out = []
    if (np.abs(w.alteration[:keep]) > c.keep_course).any():
        out.append("rule 17: altered course")
    if (np.abs(w.speed_change[:keep]) > c.keep_speed).any():
        out.append("rule 17: changed speed")
    if from_port and (w.alteration[keep:] < -c.port_tolerance).any():
        out.append("rule 17(c): turned to port")
    return out


def _failures(kind: str, w: _Window, c: ColregConfig, outside: bool,
              tcpa_at_start: float) -> list[str]:
    rule = RULES[kind]
    if rule == "14":
        return _head_on(w, c, outside)
    if rule == "15/16":
        return _give_way(w, c, outside, tcpa_at_start)
    if rule == "17":
        return _stand_on(w, c, kind == "crossing from port")
    return [] if outside else [f"rule {rule}: inside the domain"]


# ---------------------------------------------------------------------------- the episode


@dataclass(frozen=True)
class _Geometry:
    """Own against every target (K = N - 1) at every sample."""

    joint: np.ndarray  # (T, K) both sailing
    relative: np.ndarray  # (T, K, 2) target's position less own's
    distance: np.ndarray  # (T, K) m, inf where not both sailing
    hull: np.ndarray  # (T, K) m, the same
    cpa: np.ndarray  # (T, K) m, predicted, centre to centre
    tcpa: np.ndarray  # (T, K) s
    speed: np.ndarray  # (T, N) m/s over ground
    course: np.ndarray  # (T, N) rad over ground (the heading below STOPPED)
    heading: np.ndarray  # (T,) own's, unwrapped sample to sample


def _geometry(tr: Tracks) -> _Geometry:
    pose, vel = np.asarray(tr.pose, float), np.asarray(tr.velocity, float)
    active = np.asarray(tr.active, bool)
    joint = active[:, :1] & active[:, 1:]
    relative = pose[:, 1:, :2] - pose[:, :1, :2]
    cpa, tcpa = cpa_tcpa(relative, vel[:, 1:] - vel[:, :1])
    hull = hull_distance(pose[:, :1], tr.length[0], tr.beam[0], pose[:, 1:], tr.length[1:],
                         tr.beam[1:])
    speed = np.hypot(vel[..., 0], vel[..., 1])
    course = np.where(speed < STOPPED, pose[..., 2], np.arctan2(vel[..., 1], vel[..., 0]))
    return _Geometry(joint, relative, np.where(joint, np.linalg.norm(relative, axis=-1), np.inf),
                     np.where(joint, hull, np.inf), cpa, tcpa, speed, course,
                     np.unwrap(pose[:, 0, 2]))


def _start(g: _Geometry, k: int, c: ColregConfig, collided: bool) -> int | None:
    """The sample the encounter with target ``k`` begins at, or None for no encounter."""
    risk = (g.joint[:, k] & (g.distance[:, k] <= c.detection_range) & (g.cpa[:, k] < c.risk_cpa)
            & (g.tcpa[:, k] >= 0.0) & (g.tcpa[:, k] <= c.risk_tcpa))
    fallbacks = (g.distance[:, k] <= c.risk_cpa, g.joint[:, k]) if collided else ()
    for candidates in (risk, *fallbacks):
        first = np.flatnonzero(candidates)
        if first.size:
            return int(first[0])
    return None


def _window(tr: Tracks, g: _Geometry, k: int, s: int, e: int, domain: float) -> _Window:
    """Target ``k``'s encounter from sample ``s`` to its closest approach at ``e``."""
    j = k + 1
    span = slice(s, e + 1)
    past = slice(s, e + 2 if e + 1 < len(tr.time) and g.joint[e + 1, k] else e + 1)
    own_from_target = -g.relative[past, k]
    bow = np.stack([np.cos(g.course[past, j]), np.sin(g.course[past, j])], -1)
    ahead = (own_from_target * bow).sum(-1)
    abeam = own_from_target[:, 1] * bow[:, 0] - own_from_target[:, 0] * bow[:, 1]
    rel = g.relative[e, k]
    bearing = math.atan2(rel[1], rel[0]) - float(tr.pose[e, 0, 2])
    hull_cpa = np.maximum(g.cpa[span, k] - 0.5 * (tr.length[0] + tr.length[j]), 0.0)
    return _Window(time=np.asarray(tr.time[span], float),
                   alteration=np.degrees(g.heading[span] - g.heading[s]),
                   speed_change=g.speed[span, 0] / max(float(g.speed[s, 0]), STOPPED) - 1.0,
                   tcpa=g.tcpa[span, k], hull_cpa=hull_cpa, ahead=ahead, abeam=abeam,
                   target_length=float(tr.length[j]), domain=domain,
                   port_side_at_closest=math.sin(bearing) < 0.0)


def _encounter(tr: Tracks, g: _Geometry, k: int, s: int, c: ColregConfig) -> Encounter:
    j = k + 1
    pose = tr.pose
    kind = encounter((float(pose[s, 0, 0]), float(pose[s, 0, 1])), float(g.course[s, 0]),
                     float(g.speed[s, 0]), (float(pose[s, j, 0]), float(pose[s, j, 1])),
                     float(g.course[s, j]), float(g.speed[s, j]))
    e = s + int(np.argmin(g.distance[s:, k]))
    collided = tr.collided_with == tr.ids[j]
    closest_hull = 0.0 if collided else float(g.hull[s:, k].min())
    domain = float(tr.length[0]) * (c.domain_channel if tr.in_channel[e] else c.domain_open_water)
    outside = closest_hull >= domain
    tcpa = float(g.tcpa[s, k])
    failures = _failures(kind, _window(tr, g, k, s, e, domain), c, outside, tcpa)
    if collided:
        failures.insert(0, "collision")
    return Encounter(ship=tr.ids[j], kind=kind, rule=RULES[kind], start=float(tr.time[s]),
                     tcpa_at_start=tcpa, cpa_at_start=float(g.cpa[s, k]),
                     closest_centre=float(g.distance[e, k]), closest_hull=closest_hull,
                     time_of_closest=float(tr.time[e]), domain=domain, outside_domain=outside,
                     complied=not failures, failures=tuple(failures))


_DEFAULT = ColregConfig()  # frozen: safe to share as the default


def judge(tracks: Tracks, config: ColregConfig = _DEFAULT) -> Judgement:
    """Own's encounters in one episode, each judged by its rule (see the module's table)."""
    g = _geometry(tracks)
    found = []
    for k in range(len(tracks.ids) - 1):
        s = _start(g, k, config, tracks.collided_with == tracks.ids[k + 1])
        if s is not None:
            found.append(_encounter(tracks, g, k, s, config))
    found.sort(key=lambda e: e.start)
    return Judgement(encounters=tuple(found), closest_centre=float(g.distance.min(initial=np.inf)),
                     closest_hull=0.0 if tracks.collided_with in tracks.ids[1:] else
                     float(g.hull.min(initial=np.inf)))


def aggregate(judgements: list[Judgement]) -> dict:
    """The suite's figures over episodes, JSON-able (None where there is nothing to count):
    encounters and their share outside the domain, per rule how many applied and complied,
    the least closest approach, the mean of the episodes' closest hull approaches, and the
    most frequent failures by (rule, reason) with the ships and episode indices named."""
    encounters = [(i, e) for i, j in enumerate(judgements) for e in j.encounters]
    rules = {}
    for rule in RULE_ORDER:
        judged = [e for _, e in encounters if e.rule == rule]
        complied = sum(e.complied for e in judged)
        rules[rule] = {"applicable": len(judged), "complied": complied,
                       "share": round(complied / len(judged), 4) if judged else None}
    counts: Counter = Counter()
    ships: dict[tuple[str, str], list[str]] = {}
    episodes: dict[tuple[str, str], list[int]] = {}
    for i, e in encounters:
        for reason in e.failures:
            key = (e.rule, reason)
            counts[key] += 1
            named = ships.setdefault(key, [])
            if e.ship not in named and len(named) < NAMES_LISTED:
                named.append(e.ship)
            seen = episodes.setdefault(key, [])
            if i not in seen and len(seen) < NAMES_LISTED:
                seen.append(i)
    kinds = Counter(e.kind for _, e in encounters)
    hulls = [j.closest_hull for j in judgements if math.isfinite(j.closest_hull)]
    return {"episodes": len(judgements), "encounters": len(encounters),
            "outside_domain": round(sum(e.outside_domain for _, e in encounters)
                                    / len(encounters), 4) if encounters else None,
            "kinds": {k: kinds[k] for k in ENCOUNTERS if kinds[k]},
            "rules": rules,
            "closest_centre": json_number(min((j.closest_centre for j in judgements),
                                          default=math.inf)),
            "closest_hull": json_number(min(hulls, default=math.inf)),
            "mean_closest_hull": json_number(sum(hulls) / len(hulls)) if hulls else None,
            "failures": [{"rule": rule, "reason": reason, "count": n,
                          "ships": ships[(rule, reason)], "episodes": episodes[(rule, reason)]}
                         for (rule, reason), n in counts.most_common(FAILURES_LISTED)]}
