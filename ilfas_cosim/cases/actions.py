"""Event actions: what a case's ships do on the way to a waypoint and at it (paper 3.3).

Two kinds. *Parameters* shape the transit towards the event's waypoint: ``Speed`` (target
speed on the way) and ``Random`` (noise on speed and track, for craft that cannot sail
straight). *Scripts* run once the waypoint is reached, in the order listed: ``Stay`` (hold
position for a time, e.g. wait at the dock) and ``Cycle`` (circle the waypoint, e.g.
anglers). Adding an action is one class registered by name::

    @register
    @dataclass(frozen=True)
    class Drift(Script):
        '''Stop the engine and drift for ``duration`` s.'''
        duration: float = 60.0

In a case file an action is a table naming it: ``{ action = "Stay", duration = 120 }``.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, fields
from typing import ClassVar

import numpy as np

ACTIONS: dict[str, type[Action]] = {}


def register(cls: type[Action]) -> type[Action]:
    """Make ``cls`` available to case files under its class name."""
    ACTIONS[cls.__name__] = cls
    return cls


@dataclass(frozen=True)
class Action:
    """Base of every action; fields are its parameters (floats or strings)."""

    kind: ClassVar[str] = "parameter"  # "parameter" (transit) or "script" (at the waypoint)

    def check(self) -> str | None:
        """A problem with the parameter values, or None."""
        return None

    @classmethod
    def from_table(cls, table: dict) -> Action:
        """Build an action from its case-file table; raises ValueError with the fix."""
        name = table.get("action")
        if name not in ACTIONS:
            raise ValueError(f"unknown action {name!r}; known actions: "
                             f"{', '.join(sorted(ACTIONS))}")
        action_cls = ACTIONS[name]
        spec = {f.name: f for f in fields(action_cls)}
        values = {}
        for key, value in table.items():
            if key == "action":
                continue
            if key not in spec:
                raise ValueError(f"{name} has no parameter '{key}'; its parameters: "
                                 f"{', '.join(spec) or 'none'}")
            default = spec[key].default
            if isinstance(default, str):
                if not isinstance(value, str):
                    raise ValueError(f"{name}.{key} must be a string, got {value!r}")
            elif not isinstance(value, (int, float)) or isinstance(value, bool) \
                    or not math.isfinite(value):
                raise ValueError(f"{name}.{key} must be a number, got {value!r}")
            values[key] = value
        missing = [k for k, f in spec.items() if f.default is MISSING and k not in values]
        if missing:
            raise ValueError(f"{name} needs {', '.join(missing)}")
        action = action_cls(**values)
        problem = action.check()
        if problem:
            raise ValueError(f"{name}: {problem}")
        return action


class Script(Action):
    """An action run at the waypoint, after the transit; ends after ``duration`` seconds."""

    kind: ClassVar[str] = "script"
    duration: float


@register
@dataclass(frozen=True)
class Speed(Action):
    """Target speed through the water [m/s] on the way to this event's waypoint (and the
    following ones, until another Speed). With ``up_to``, each episode draws it uniformly
    from [speed, up_to], once for all the case's ships (a column keeps its spacing): a
    training case then shows the ship traffic slower and faster than one speed would."""

    speed: float
    up_to: float | None = None

    def check(self) -> str | None:
        if not 0.0 <= self.speed <= 30.0:
            return "speed must be in [0, 30] m/s"
        if self.up_to is not None and not self.speed <= self.up_to <= 30.0:
            return f"up_to must be in [speed, 30] m/s (speed = {self.speed})"
        return None

    def draw(self, rng: np.random.Generator) -> float:
        """This episode's speed (``rng`` is drawn from only for a range)."""
        return self.speed if self.up_to is None else float(rng.uniform(self.speed, self.up_to))


@register
@dataclass(frozen=True)
class Random(Action):
    """Noise on the transit: Gauss-Markov deviations of speed [m/s std] and track [deg std]
    with correlation time ``period`` [s], seeded per episode and ship."""

    speed_std: float = 0.3
    heading_std_deg: float = 10.0
    period: float = 30.0

    def check(self) -> str | None:
        if self.speed_std < 0 or not 0 <= self.heading_std_deg <= 90:
            return "speed_std must be >= 0 and heading_std_deg in [0, 90]"
        return None if self.period > 0 else "period must be > 0 s"


@register
@dataclass(frozen=True)
class Stay(Script):
    """Stop at the waypoint and hold position for ``duration`` seconds, counted from when
    the ship has stopped; meanwhile it is made fast (the hull's ``mooring`` input: lines at
    a berth, an anchor, an assisting tug), so neither sway nor current moves it."""

    duration: float

    def check(self) -> str | None:
        return None if self.duration > 0 else "duration must be > 0 s"


@register
@dataclass(frozen=True)
class Cycle(Script):
    """Circle the waypoint, staying ``within`` metres of it, at ``speed`` [m/s] for
    ``duration`` seconds, ``direction`` "clockwise" or "anticlockwise" (seen from above).
    The circle sailed has :attr:`radius` = 0.6 ``within``: the rest is room for the tracking
    error of steering in Sailing's heading steps."""

    duration: float
    within: float = 10.0
    speed: float = 1.0
    direction: str = "clockwise"

    def check(self) -> str | None:
        if self.duration <= 0 or self.within <= 0 or self.speed <= 0:
            return "duration, within and speed must be > 0"
        if self.direction not in ("clockwise", "anticlockwise"):
            return f"direction must be 'clockwise' or 'anticlockwise', got {self.direction!r}"
        return None

    @property
    def radius(self) -> float:
        return 0.6 * self.within

    @staticmethod
    def min_within(length: float) -> float:
        """The tightest bound a hull of ``length`` can keep: the presets' tactical diameters
        are 1.6-3.1 L at full rudder, so a circle of one length needs ``within`` >= L / 0.6."""
        return length / 0.6
