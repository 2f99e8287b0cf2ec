"""From a case file to one episode: concrete ships (a Scenario) and each neighbour's plan.

Neighbours are allocated case by case, ship by ship, up to the file's ``neighbours``.
A column (``spacing``) lines its ships up behind the first along the start heading;
``interval`` staggers their start times (a ship waits, stopped, until its start time).
Random starts and goals are drawn per episode, in open water, from the episode's generator,
and so are the ranges of encounter targets (``[[targets]]``, :mod:`.encounter`), which sail
after the cases' ships.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..cosim.scenario import Scenario, ShipSpec
from ..cosim.world import Harbour
from ..errors import ConfigError
from .actions import Random, Script, Speed
from .encounter import OwnRoute, place
from .model import RANDOM, Case, CaseFile, Event

OWN = "own"


@dataclass(frozen=True)
class Leg:
    """Sail to ``waypoint`` at ``speed`` (with optional ``noise``), then run ``scripts``."""

    waypoint: np.ndarray
    speed: float
    event: Event | None  # None: the last leg, to the case's goal_position
    scripts: tuple[Script, ...] = ()
    noise: Random | None = None
    final: bool = False


@dataclass(frozen=True)
class ShipPlan:
    ship: str
    case: Case
    number: int  # which ship of its case, from 0
    start_time: float
    legs: tuple[Leg, ...]


def _speeds(case: Case, rng: np.random.Generator) -> tuple[float, list[float | None]]:
    """This episode's initial speed of the case's ships and each event's ``Speed`` (None:
    the one before goes on). Ranges are drawn once per case, not per ship."""
    speeds = [None if (s := ev.parameter(Speed)) is None else s.draw(rng)
              for ev in case.events]
    if case.speed is not None:
        return case.speed, speeds
    return next((v for v in speeds if v is not None), case.vessel.service_speed), speeds


def _legs(case: Case, goal: np.ndarray, speed: float,
          speeds: list[float | None]) -> tuple[Leg, ...]:
    legs = []
    for ev, s in zip(case.events, speeds):
        speed = s if s is not None else speed
        legs.append(Leg(ev.waypoint, speed, ev, ev.scripts, ev.parameter(Random)))
    if not legs or np.hypot(*(legs[-1].waypoint - goal)) > 1.0:
        legs.append(Leg(goal, speed, None, (), legs[-1].noise if legs else None))
    legs[-1] = Leg(legs[-1].waypoint, legs[-1].speed, legs[-1].event, legs[-1].scripts,
                   legs[-1].noise, final=True)
    return tuple(legs)


def _open_water(harbour: Harbour, rng: np.random.Generator, area: str | None,
                avoid: list[np.ndarray], clearance: float) -> np.ndarray:
    """A uniformly drawn point of open water (inside ``area`` if named), ``clearance`` metres
    from every point in ``avoid``."""
    if area is None:
        n0, n1, e0, e1 = harbour.bounds
        region = None
    else:
        region = next(a for a in harbour.areas if a.name == area)
        n0, e0 = region.vertices.min(0)
        n1, e1 = region.vertices.max(0)
    margin = 100.0 if region is None else 0.0
    for _ in range(10_000):
        p = np.array([rng.uniform(n0 + margin, n1 - margin), rng.uniform(e0 + margin, e1 - margin)])
        n, e = p[:1], p[1:]
        if harbour.on_obstacle(n, e)[0] or (region is not None and not region.contains(n, e)[0]):
            continue
        if all(np.hypot(*(p - q)) >= clearance for q in avoid):
            return p
    raise ConfigError(f"no open water found for a random position in {area or 'the map'}")


def realise(case_file: CaseFile, rng: np.random.Generator,
            mission: int | None = None) -> tuple[Scenario, list[ShipPlan]]:
    """The ships of one episode (own ship first) and the neighbours' plans, on the case
    file's map; ``mission`` names the own ship's mission (an index into
    ``Mission.choices``) instead of drawing."""
    own, harbour = case_file.own, case_file.harbour
    if mission is None:
        start, goal, speed = own.draw(rng)
    elif 0 <= mission < len(own.choices):
        start, goal, speed = own.choices[mission]
    else:
        raise ConfigError(f"case {case_file.name} has {len(own.choices)} own mission(s), "
                          f"not a mission {mission}")
    route = OwnRoute(start, goal, speed)  # what targets are placed against
    ships = [ShipSpec(OWN, own.vessel, start, speed, goal)]
    taken = [np.array(start[:2])]
    plans: list[ShipPlan] = []
    left = case_file.neighbours
    for case in case_file.cases:
        initial, speeds = _speeds(case, rng)
        for j in range(min(case.ships, left)):
            if case.start == RANDOM:
                p = _open_water(harbour, rng, case.area, taken, 150.0)
                start = (float(p[0]), float(p[1]), float(rng.uniform(0, 2 * math.pi)))
            else:
                n, e, h = case.start
                back = j * case.spacing
                start = (n - back * math.cos(h), e - back * math.sin(h), h)
            goal = (_open_water(harbour, rng, case.area, [np.array(start[:2])], 600.0)
                    if isinstance(case.goal, str) else case.goal)
            t0 = case.start_time + j * case.interval
            sid = f"{case.name}_{j + 1}"
            ships.append(ShipSpec(sid, case.vessel, start, 0.0 if t0 > 0 else initial, goal))
            taken.append(np.array(start[:2]))
            plans.append(ShipPlan(sid, case, j, t0, _legs(case, goal, initial, speeds)))
        left -= min(case.ships, left)
    for k, target in enumerate(case_file.targets):
        p = place(target, route, harbour, rng)
        case = Case(len(case_file.cases) + k + 1, target.name, target.vessel,
                    target.vessel_name, 1, p.start, p.goal, speed=p.speed,
                    keep_clear=target.avoid)
        ships.append(ShipSpec(target.name, target.vessel, p.start, p.speed, p.goal,
                              target.collide_with_targets))
        plans.append(ShipPlan(target.name, case, 0, 0.0, _legs(case, p.goal, p.speed, [])))
    return Scenario(case_file.name, tuple(ships), case_file.source), plans
