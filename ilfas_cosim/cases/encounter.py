"""Encounter targets: ships placed by how they meet the own ship, not by where they start.

A collision-avoidance benchmark (Imazu 1987, and every random-encounter test since) says
"a ship crossing from starboard, closest approach 200 m, 10 minutes from now", not
"a ship at (1200, -340) heading 290". A ``[[targets]]`` table of a case file says the
former; each episode turns it into a start that gives exactly that meeting if both ships
hold course and speed (the own ship on its start heading and ``[own] speed``, or those of
the mission the episode drew):

```toml
[[targets]]
name = "crosser"                 # the ship's id
vessel = "ferry"
type = "crossing from starboard" # or a list, drawn from per episode; checks the placement
course = [240.0, 300.0]          # deg, the target's course relative to own's; or
# bearing = 45.0                 # deg, its relative bearing from own's bow at the start
speed_ratio = 1.0                # its speed over own's (or speed = m/s)
cpa = 0.0                        # m, centre to centre; + it passes on own's starboard side
tcpa = 600.0                     # s from the start
avoid = false                    # stand-on: neither gives way nor stops (default true)
collide_with_targets = false     # passes through other targets (own-ship contact counts)
```

Any number may be a range ``[low, high]``, drawn uniformly per episode from the episode's
seed. Without ``course`` or ``bearing`` the type's own range of courses is drawn (table
below); without ``speed``/``speed_ratio``, its range of ratios (1 with no type).

| type | course (deg) | speed ratio |
| --- | --- | --- |
| ``head-on`` | 175 to 185 | 0.7 to 1.3 |
| ``crossing from starboard`` | 225 to 320 | 0.6 to 1.4 |
| ``crossing from port`` | 40 to 135 | 0.6 to 1.4 |
| ``overtaking`` (own overtakes) | -15 to 15 | 0.3 to 0.6 |
| ``overtaken`` | -15 to 15 | 1.5 to 2.0 |

The geometry: own at the CPA time is at P = start + v_own T along its course; the target is
then ``cpa`` metres from P at right angles to the ships' relative velocity, and started
v_target T behind that point on its course. A target sails straight on (to where its line
leaves the map), driven by the case follower (``avoid``: with ``keep_clear``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ..cosim.encounters import STOPPED, encounter
from ..errors import ConfigError
from ..fmi.presets import Vessel

if TYPE_CHECKING:
    from ..cosim.world import Harbour


class OwnRoute(NamedTuple):
    """The own ship's mission an episode drew: what a target is placed against."""

    start: tuple[float, float, float]  # north, east, heading [rad]
    goal: np.ndarray
    speed: float

TYPES = {  # course range [deg], speed-ratio range
    "head-on": ((175.0, 185.0), (0.7, 1.3)),
    "crossing from starboard": ((225.0, 320.0), (0.6, 1.4)),
    "crossing from port": ((40.0, 135.0), (0.6, 1.4)),
    "overtaking": ((-15.0, 15.0), (0.3, 0.6)),
    "overtaken": ((-15.0, 15.0), (1.5, 2.0)),
}
HEADING_TOLERANCE = 45.0  # deg: an own start heading this far off the goal's bearing is a slip
TRIES = 200  # draws per episode before a ranged target is called impossible to place
Range = tuple[float, float]
_FIELDS = {"name", "vessel", "type", "course", "bearing", "speed_ratio", "speed", "cpa", "tcpa",
           "avoid", "collide_with_targets"}


@dataclass(frozen=True)
class Target:
    """One ``[[targets]]`` table: each number a (low, high) range, equal ends when fixed."""

    name: str
    vessel: Vessel
    vessel_name: str
    types: tuple[str, ...]  # () for no type check
    course: Range | None  # deg relative to own's course
    bearing: Range | None  # deg relative bearing from own's bow at the start
    speed_ratio: Range | None
    speed: Range | None  # m/s
    cpa: Range
    tcpa: Range
    avoid: bool = True
    collide_with_targets: bool = True


@dataclass(frozen=True)
class Placement:
    """Where one episode's target starts and what meeting it was placed for."""

    start: tuple[float, float, float]  # north, east, course [rad]
    speed: float  # m/s
    goal: np.ndarray  # where its straight line leaves the map
    kind: str  # the encounter, as classified at the start
    cpa: float
    tcpa: float
    course: float  # deg relative to own's


def _unit(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _range(r: Any, row: dict, key: str, where: str, low: float | None = None
           ) -> Range | None:
    """A number or [low, high] under ``key`` (None when absent)."""
    if key not in row:
        return None
    v = row[key]
    nums = v if isinstance(v, list) else [v]
    if not (1 <= len(nums) <= 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                        and math.isfinite(x) for x in nums)):
        r.fail(f"{where}.{key}", f"must be a number or [low, high], got {v!r}")
    lo, hi = float(nums[0]), float(nums[-1])
    if hi < lo:
        r.fail(f"{where}.{key}", f"range [{lo:g}, {hi:g}] runs backwards; give [low, high]")
    if low is not None and lo < low:
        r.fail(f"{where}.{key}", f"must be >= {low:g}, got {lo:g}")
    return lo, hi


def read_target(r: Any, row: Any, where: str, missions: Sequence[OwnRoute]) -> Target:
    """One ``[[targets]]`` table, checked by placing it against each of the own ship's
    ``missions`` (``r``: the case file's reader)."""
    if not isinstance(row, dict):
        r.fail(where, "must be a table with name, vessel, cpa, tcpa and a type, course or "
                      "bearing")
    unknown = set(row) - _FIELDS
    if unknown:
        r.fail(where, f"unknown field(s) {', '.join(sorted(unknown))}; a target has "
                      f"{', '.join(sorted(_FIELDS))}")
    name = r.get(row, "name", where, str)
    where = f"{where} ('{name}')"
    vessel_name = r.get(row, "vessel", where, str, "autonomous_ship")
    vessel = r.vessel(vessel_name, f"{where}.vessel")
    raw = row.get("type", [])
    types = tuple(t.replace("_", " ") for t in (raw if isinstance(raw, list) else [raw]))
    bad = [t for t in types if t not in TYPES] if all(isinstance(t, str) for t in types) \
        else [repr(raw)]
    if bad:
        r.fail(f"{where}.type", f"no encounter type {', '.join(bad)}; use one or a list of: "
                                f"{', '.join(TYPES)}")
    course, bearing = _range(r, row, "course", where), _range(r, row, "bearing", where)
    if course and bearing:
        r.fail(where, "give course or bearing, not both (the other follows from the CPA)")
    if not (types or course or bearing):
        r.fail(where, "give a type, a course or a bearing: how the target meets the own ship")
    ratio = _range(r, row, "speed_ratio", where, low=0.0)
    speed = _range(r, row, "speed", where, low=0.0)
    if ratio and speed:
        r.fail(where, "give speed or speed_ratio, not both")
    for key in ("cpa", "tcpa"):
        if key not in row:
            r.fail(f"{where}.{key}", f"missing field '{key}'")
    target = Target(name, vessel, vessel_name, types, course, bearing, ratio, speed,
                    _range(r, row, "cpa", where), _range(r, row, "tcpa", where, low=1.0),
                    r.get(row, "avoid", where, bool, True),
                    r.get(row, "collide_with_targets", where, bool, True))
    for k, mission in enumerate(missions):
        try:  # one clear line now, before any episode: a target that cannot be placed
            place(target, mission, r.harbour, np.random.default_rng(0))
        except ConfigError as e:
            which = f" against own mission {k} (an [[own.alternatives]])" if k else ""
            r.fail(where, f"cannot be placed{which}: {e}")
    return target


def place(target: Target, own: OwnRoute, harbour: Harbour,
          rng: np.random.Generator) -> Placement:
    """This episode's start of ``target``: its ranges drawn from ``rng`` until the meeting
    can be placed (ConfigError, saying why, when it cannot)."""
    ranges = (target.course, target.bearing, target.speed_ratio, target.speed, target.cpa,
              target.tcpa)
    fixed = (all(lo == hi for lo, hi in filter(None, ranges)) and len(target.types) <= 1
             and (target.course or target.bearing) is not None)
    n0, e0, own_course = own.start
    to_goal = math.atan2(own.goal[1] - e0, own.goal[0] - n0)
    if abs(_wrap(to_goal - own_course)) > math.radians(HEADING_TOLERANCE):
        raise ConfigError(f"the own ship starts heading {math.degrees(own_course) % 360:.0f} "
                          f"deg but its goal lies at bearing {math.degrees(to_goal) % 360:.0f} "
                          "deg; targets are placed against the own ship holding its start "
                          "heading, so set that heading towards the goal")
    why = ""
    for _ in range(1 if fixed else TRIES):
        try:
            return _place_once(target, own, harbour, rng)
        except ConfigError as e:
            why = str(e)
    raise ConfigError(why if fixed else f"no draw of its ranges in {TRIES} could be placed; "
                                        f"the last: {why}")


def _draw(r: Range | None, rng: np.random.Generator) -> float | None:
    if r is None:
        return None
    return r[0] if r[0] == r[1] else float(rng.uniform(*r))


def _place_once(target: Target, own: OwnRoute, harbour: Harbour,
                rng: np.random.Generator) -> Placement:
    kind = target.types[int(rng.integers(len(target.types)))] if target.types else None
    cpa, tcpa = _draw(target.cpa, rng), _draw(target.tcpa, rng)
    n0, e0, own_course = own.start
    v_own = own.speed
    if target.speed is not None:
        v = _draw(target.speed, rng)
    else:
        v = _draw(target.speed_ratio or (TYPES[kind][1] if kind else (1.0, 1.0)), rng) * v_own
    if v < STOPPED:
        raise ConfigError(f"speed {v:.2f} m/s is below {STOPPED} m/s; a target under way "
                          "must make way")
    if v > target.vessel.max_speed:
        raise ConfigError(f"speed {v:.2f} m/s is more than a {target.vessel_name} makes "
                          f"({target.vessel.max_speed:.2f} m/s); it cannot reach the CPA in "
                          f"{tcpa:g} s; lower speed_ratio or choose a faster vessel")
    route = float(np.hypot(*(own.goal - np.array([n0, e0]))))
    if v_own * tcpa > route:
        raise ConfigError(f"tcpa {tcpa:g} s is after the own ship reaches its goal "
                          f"({route / max(v_own, 1e-9):.0f} s at {v_own:g} m/s); lower tcpa "
                          "or move the goal")
    if target.bearing is not None:
        course = _course_for_bearing(math.radians(_draw(target.bearing, rng)), kind, cpa,
                                     tcpa, v, own)
    else:
        course = math.radians(_draw(target.course or TYPES[kind][0], rng))
    start, goal = _start(course, cpa, tcpa, v, own, harbour)
    heading = own_course + course
    got = encounter((n0, e0), own_course, v_own, (start[0], start[1]), heading, v)
    if kind is not None and got != kind:
        raise ConfigError(f"course {math.degrees(course):.0f} deg at {v:.2f} m/s meets the "
                          f"own ship {got}, not {kind}; change course, bearing or speed")
    return Placement((float(start[0]), float(start[1]), _wrap(heading) % (2 * math.pi)), v,
                     goal, got, cpa, tcpa, math.degrees(_wrap(course)))


def _meeting(course: float, cpa: float, tcpa: float, v: float,
             own: OwnRoute) -> tuple[np.ndarray, np.ndarray, float]:
    """(where the target is at the TCPA, where it starts, the ships' relative speed) for a
    target on ``course`` (relative, rad) at ``v``; meaningless at a relative speed of 0."""
    n0, e0, own_course = own.start
    u_own, u = _unit(own_course), _unit(own_course + course)
    relative = v * u - own.speed * u_own
    closing = float(np.hypot(*relative))
    across = np.array([-relative[1], relative[0]]) / max(closing, 1e-12)
    side = math.sin(math.atan2(across[1], across[0]) - own_course)
    if side < -1e-9 or (abs(side) <= 1e-9 and np.dot(across, u_own) < 0):
        across = -across  # + is to own's starboard (or ahead, when it crosses square)
    meet = np.array([n0, e0]) + own.speed * tcpa * u_own + cpa * across
    return meet, meet - v * tcpa * u, closing


def _start(course: float, cpa: float, tcpa: float, v: float, own: OwnRoute,
           harbour: Harbour) -> tuple[np.ndarray, np.ndarray]:
    """(start, goal) of a target on ``course`` (relative, rad) for that CPA and TCPA."""
    meet, start, closing = _meeting(course, cpa, tcpa, v, own)
    if closing < 1e-3:
        raise ConfigError("the target would sail with the own ship (same course and speed): "
                          "it never comes closer; change course or speed")
    u = _unit(own.start[2] + course)
    line = start + np.outer(np.linspace(0.0, 1.0, 41), meet - start)
    _in_water(harbour, start[None], "starts")
    _in_water(harbour, line, "meets the own ship across")
    beyond = meet + np.outer(np.arange(1, 401) * 25.0, u)  # on along its course, 10 km
    inside = harbour.inside_bounds(beyond[:, 0], beyond[:, 1]) & \
        ~harbour.on_obstacle(beyond[:, 0], beyond[:, 1])
    k = int(np.argmin(inside)) if not inside.all() else len(inside)
    goal = beyond[max(k - 4, 0)] if k > 0 else meet  # 100 m short of the edge or the land
    return start, goal


def _in_water(harbour: Harbour, points: np.ndarray, what: str) -> None:
    n, e = points[:, 0], points[:, 1]
    off = ~harbour.inside_bounds(n, e)
    land = harbour.on_obstacle(n, e)
    for bad, where in ((off, "off the map"), (land, "on land or a structure")):
        if bad.any():
            p = points[int(np.argmax(bad))]
            raise ConfigError(f"it {what} {where} at ({p[0]:.0f}, {p[1]:.0f}); shorten tcpa, "
                              f"change its course or use a larger map ({harbour.source})")


def _course_for_bearing(bearing: float, kind: str | None, cpa: float, tcpa: float, v: float,
                        own: OwnRoute) -> float:
    """The relative course that puts the target on ``bearing`` from own's bow at the start
    (of the roots, the one of ``kind``, then the nearest start)."""
    n0, e0, own_course = own.start
    origin = np.array([n0, e0])
    grid = np.radians(np.arange(0.0, 360.0, 0.5))

    def miss(c: float) -> float:
        _, start, closing = _meeting(c, cpa, tcpa, v, own)
        if closing < 1e-6:
            return math.nan
        d = start - origin
        return _wrap(math.atan2(d[1], d[0]) - own_course - bearing)

    f = np.array([miss(c) for c in grid])
    roots = []
    for k in range(len(grid)):
        a, b = f[k], f[(k + 1) % len(grid)]
        if math.isnan(a) or math.isnan(b) or a * b > 0 or abs(a - b) > math.pi:
            continue
        lo, hi = grid[k], grid[k] + math.radians(0.5)
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if miss(lo) * miss(mid) <= 0:
                hi = mid
            else:
                lo = mid
        roots.append(0.5 * (lo + hi))
    if not roots:
        raise ConfigError(f"no course at {v:.2f} m/s puts it on bearing "
                          f"{math.degrees(bearing):.0f} deg with cpa {cpa:g} m at tcpa "
                          f"{tcpa:g} s; change the bearing or the speed")

    def rank(c: float) -> tuple[bool, float]:
        u = _unit(own_course + c)
        start = origin + own.speed * tcpa * _unit(own_course) - v * tcpa * u
        got = encounter((n0, e0), own_course, own.speed, tuple(start), own_course + c, v)
        return (kind is not None and got != kind, float(np.hypot(*(start - origin))))

    return min(roots, key=rank)
