"""The case model (paper Formulas 6-9); case files (read by :mod:`.files`) hold it.

A **case** is a human-written behaviour of a group of neighbouring ships:
``Case = {index, name, events = [Event...], goal_position}`` with
``Event = {index, name, goal_waypoint, actions}``, plus the vessel type, how many ships run
it, where and when they start. A **case file** (``cases/<name>.toml``) is one traffic
situation: the autonomous ship's mission (``[own]``) and one or more cases
(``[[cases]]``); ``neighbours`` ships are allocated to them, at most as many as they define.

```toml
name = "inward_2"
neighbours = 2
[own]
preset = "autonomous_ship"
start = [1000.0, -300.0, 180.0]        # north, east [m], heading [deg]
goal = "offshore_south"                # a destination or berth of the map, or [north, east]
[[cases]]
index = 1
name = "inbound_pair"
vessel = "ferry"
ships = 2
start = [-1500.0, 75.0, 0.0]           # the first ship; the others follow in a column
spacing = 400.0                         # m between ships of the column
goal = "berth_2"                        # goal_position: where the case ends
[[cases.events]]
index = 1
name = "channel"
waypoint = [300.0, 75.0]
actions = [{ action = "Speed", speed = 4.0 }]
```

``start = "random"`` / ``goal = "random"`` draw open-water positions per episode inside
``area`` (a map area name, default the whole map): the paper's Random traffic.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..cosim.world import Harbour
from ..fmi.presets import Vessel
from .actions import Action, Script
from .encounter import Target

RANDOM = "random"
MAX_SHIPS = 64  # per case: a harbour's traffic, and what the simulator sails at its pace


@dataclass(frozen=True)
class Event:
    """Go to ``waypoint`` (Formula 8's goal_waypoint) under the transit parameters, then run
    the scripts in order."""

    index: int
    name: str
    waypoint: np.ndarray  # (north, east)
    actions: tuple[Action, ...] = ()

    @property
    def scripts(self) -> tuple[Script, ...]:
        return tuple(a for a in self.actions if a.kind == "script")

    def parameter(self, cls: type[Action]) -> Action | None:
        found = [a for a in self.actions if isinstance(a, cls)]
        return found[-1] if found else None


@dataclass(frozen=True)
class Case:
    index: int
    name: str
    vessel: Vessel
    vessel_name: str
    ships: int
    start: tuple[float, float, float] | str  # (north, east, heading rad) or "random"
    goal: np.ndarray | str  # goal_position (north, east) or "random"
    events: tuple[Event, ...] = ()
    speed: float | None = None  # initial speed [m/s]; default: the first Speed, else service
    start_time: float = 0.0
    interval: float = 0.0  # s between the ships' start times
    spacing: float = 0.0  # m between the ships of a column, behind the first
    area: str | None = None  # where random starts and goals are drawn
    keep_clear: bool = False  # give way as the collision regulations ask (cases.follower)


@dataclass(frozen=True)
class Mission:
    """The autonomous ship's part: what it sails from where to where."""

    preset: str
    vessel: Vessel
    start: tuple[float, float, float]
    goal: np.ndarray
    speed: float
    # other (start, goal, speed) missions; each episode draws one of all of them, so the
    # route stage teaches Sailing every way in and out rather than one track
    alternatives: tuple[tuple[tuple[float, float, float], np.ndarray, float], ...] = ()

    @property
    def choices(self) -> tuple[tuple[tuple[float, float, float], np.ndarray, float], ...]:
        """Every (start, goal, speed) an episode may draw: the main one first."""
        return ((self.start, self.goal, self.speed), *self.alternatives)

    def draw(self, rng: np.random.Generator) -> tuple[tuple[float, float, float], np.ndarray,
                                                      float]:
        if not self.alternatives:
            return self.start, self.goal, self.speed
        return self.choices[int(rng.integers(len(self.choices)))]


@dataclass(frozen=True)
class CaseFile:
    name: str
    description: str
    own: Mission
    cases: tuple[Case, ...]
    neighbours: int
    source: Path | None = None
    text: str = field(default="", repr=False)
    harbour: Harbour | None = field(default=None, repr=False)  # the map it sails on
    targets: tuple[Target, ...] = ()  # encounter targets (cases.encounter), after the cases

    @property
    def defined_ships(self) -> int:
        return sum(c.ships for c in self.cases)

    @property
    def ship_count(self) -> int:
        """Ships an episode sails: own, the allocated neighbours, the targets."""
        return 1 + self.neighbours + len(self.targets)
