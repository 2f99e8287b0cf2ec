"""What the judge reads and writes: an episode's tracks, each encounter's findings, and the
episode's judgement, with the rule each encounter kind falls under."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..cosim.encounters import ENCOUNTERS

RULES = {"overtaking": "13", "head-on": "14", "crossing from starboard": "15/16",
         "crossing from port": "17", "overtaken": "17", "other stopped": "2",
         "own stopped": "2"}
RULE_ORDER = ("13", "14", "15/16", "17", "2")
assert set(RULES) == set(ENCOUNTERS)
FAILURES_LISTED = 20  # aggregate: the most frequent (rule, reason) pairs kept
NAMES_LISTED = 10  # aggregate: ships and episodes named per failure


@dataclass(frozen=True)
class Tracks:
    """Every ship of one episode sampled at each decision (T samples, N ships, own first)."""

    ids: tuple[str, ...]  # N
    time: np.ndarray  # (T,) s
    pose: np.ndarray  # (T, N, 3) north, east [m], heading [rad]
    velocity: np.ndarray  # (T, N, 2) velocity over ground north, east [m/s]
    length: np.ndarray  # (N,) m
    beam: np.ndarray  # (N,) m
    active: np.ndarray  # (T, N) bool: the ship is still sailing (after it ends, ignore it)
    in_channel: np.ndarray  # (T,) bool: own's midship point lies in a channel lane
    collided_with: str | None = None  # the id own collided with, if it ended so


@dataclass(frozen=True)
class Encounter:
    """Own's encounter with one ship and how the rule that applies judged it."""

    ship: str
    kind: str  # one of ENCOUNTERS
    rule: str  # "13", "14", "15/16", "17", "2"
    start: float  # s, when it began (and was classified)
    tcpa_at_start: float  # s, predicted at the start
    cpa_at_start: float  # m, centre to centre, predicted at the start
    closest_centre: float  # m, from the start to the end of the episode
    closest_hull: float  # m, hull to hull, the same span (0 for a collision)
    time_of_closest: float  # s, of the closest centre-to-centre approach: the window's end
    domain: float  # m, the hull-to-hull distance it had to keep
    outside_domain: bool
    complied: bool
    failures: tuple[str, ...]

    def row(self) -> dict:
        """JSON-able, distances and times to 0.1."""
        row = asdict(self)
        for key, value in row.items():
            if isinstance(value, float):
                row[key] = json_number(value)
        row["failures"] = list(self.failures)
        return row


@dataclass(frozen=True)
class Judgement:
    """One episode: its encounters and own's closest approach to any ship."""

    encounters: tuple[Encounter, ...]
    closest_centre: float  # m, over every target and the whole episode; inf with none
    closest_hull: float  # m, the same, hull to hull

    @property
    def complied(self) -> bool:
        return all(e.complied for e in self.encounters)

    def row(self) -> dict:
        """JSON-able: counts, closest approaches (None with no targets), the failures as
        ``"ship (encounter): reason"`` and every encounter's :meth:`Encounter.row`."""
        return {"encounters": len(self.encounters),
                "complied": sum(e.complied for e in self.encounters),
                "outside_domain": sum(e.outside_domain for e in self.encounters),
                "closest_centre": json_number(self.closest_centre),
                "closest_hull": json_number(self.closest_hull),
                "failures": [f"{e.ship} ({e.kind}): {r}" for e in self.encounters
                             for r in e.failures],
                "detail": [e.row() for e in self.encounters]}


def json_number(value: float) -> float | None:
    """A distance as a report shows it: to a decimetre, None when infinite (no encounter)."""
    return round(float(value), 1) if math.isfinite(value) else None
