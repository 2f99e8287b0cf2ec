"""The Mission layer: a mission becomes a route of destinations for Sailing.

A mission is what a skipper is told: depart to an offshore destination, enter to a berth, or
visit survey points in order. :class:`RoutePlanner` plans the way there with A* over the
harbour's navigable grid. Cells closer to a structure than the clearance are blocked.
Sailing against a channel lane's direction costs ``wrong_lane_cost`` times more, so routes
keep to the starboard lane. The recreation zone costs ``recreation_cost`` times more. The
path is thinned to waypoints about ``spacing`` apart. :class:`MissionLayer` hands Sailing the
next waypoint as its goal once the ship is within ``reach`` of the current one, or has gone
by it wide (it lies beyond the waypoint along the next leg). It rewrites
the goal part of the ship's observation (Formula 1), and it scores Sailing's progress along
the route.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from ..cosim.geometry import wrap_pi
from ..cosim.world import Harbour

GOAL_SLICE = slice(19, 22)  # goal distance / 1000, sin / cos relative bearing (Formula 1)
_MOVES = [(dn, de) for dn in (-1, 0, 1) for de in (-1, 0, 1) if dn or de]


@dataclass(frozen=True)
class Mission:
    """``depart`` / ``enter``: one destination; ``survey``: several points in order."""

    kind: str
    destinations: tuple[str | tuple[float, float], ...]

    def points(self, harbour: Harbour) -> list[np.ndarray]:
        return [harbour.point(d) if isinstance(d, str) else np.asarray(d, float)
                for d in self.destinations]


class RoutePlanner:
    """A* over a grid of ``cell`` metres that prefers the correct lane."""

    def __init__(self, harbour: Harbour, cell: float = 25.0, clearance: float = 45.0,
                 wrong_lane_cost: float = 8.0, recreation_cost: float = 4.0,
                 spacing: float = 200.0) -> None:
        self.harbour, self.cell, self.spacing = harbour, cell, spacing
        n0, n1, e0, e1 = harbour.bounds
        self.n = np.arange(n0 + cell / 2, n1, cell)
        self.e = np.arange(e0 + cell / 2, e1, cell)
        gn, ge = np.meshgrid(self.n, self.e, indexing="ij")
        self.blocked = np.zeros(gn.shape, bool)
        # a cell is blocked if an obstacle lies within the clearance: test a ring of offsets
        for r in (0.0, clearance / 2, clearance):
            for a in np.linspace(0, 2 * math.pi, 1 if r == 0 else 12, endpoint=False):
                self.blocked |= harbour.on_obstacle(gn + r * math.cos(a),
                                                    ge + r * math.sin(a))
        inside = harbour.locate(gn, ge)
        kinds = [a.kind for a in harbour.areas]
        self.lane_heading = np.full(gn.shape, np.nan)
        for j, area in enumerate(harbour.areas):
            if area.kind == "channel_lane":
                h = math.radians(float(area.properties.get("heading_deg", 0.0)))
                self.lane_heading[inside[..., j]] = h
        self.recreation = inside[..., [k == "recreation_zone" for k in kinds]].any(-1)
        self.wrong_lane_cost, self.recreation_cost = wrong_lane_cost, recreation_cost
        # the half of a lane next to the opposite lane costs more: keep to the lane's middle
        lane = np.nan_to_num(self.lane_heading, nan=-1.0)
        reach = max(1, int(round(60.0 / cell)))
        self.divider = np.zeros(gn.shape, bool)
        for shift in range(1, reach + 1):
            for axis in (0, 1):
                for sign in (-1, 1):
                    other = np.roll(lane, sign * shift, axis=axis)
                    self.divider |= (lane >= 0) & (other >= 0) & (other != lane)

    def _cell(self, p: np.ndarray) -> tuple[int, int]:
        i = int(np.clip(np.searchsorted(self.n, p[0]) - 1, 0, len(self.n) - 1))
        j = int(np.clip(np.searchsorted(self.e, p[1]) - 1, 0, len(self.e) - 1))
        return i, j

    def _free_near(self, c: tuple[int, int]) -> tuple[int, int]:
        """The nearest unblocked cell (a berth lies next to its quay)."""
        if not self.blocked[c]:
            return c
        free = np.argwhere(~self.blocked)
        k = np.argmin(np.hypot(free[:, 0] - c[0], free[:, 1] - c[1]))
        return tuple(int(x) for x in free[k])

    def path(self, start: np.ndarray, goal: np.ndarray) -> list[np.ndarray]:
        """Cell centres from start to goal (the end points included), or [] if none."""
        s, g = self._free_near(self._cell(start)), self._free_near(self._cell(goal))
        shape = self.blocked.shape
        cost = np.full(shape, np.inf)
        came: dict[tuple[int, int], tuple[int, int]] = {}
        cost[s] = 0.0
        frontier = [(0.0, s)]
        while frontier:
            _, c = heapq.heappop(frontier)
            if c == g:
                break
            for dn, de in _MOVES:
                nb = (c[0] + dn, c[1] + de)
                if not (0 <= nb[0] < shape[0] and 0 <= nb[1] < shape[1]) or self.blocked[nb]:
                    continue
                step = math.hypot(dn, de)
                lane = self.lane_heading[nb]
                if not math.isnan(lane) and abs(wrap_pi(math.atan2(de, dn) - lane)) > math.pi / 2:
                    step *= self.wrong_lane_cost
                elif self.divider[nb]:
                    step *= 1.5
                if self.recreation[nb]:
                    step *= self.recreation_cost
                new = cost[c] + step
                if new < cost[nb]:
                    cost[nb] = new
                    came[nb] = c
                    h = math.hypot(g[0] - nb[0], g[1] - nb[1])
                    heapq.heappush(frontier, (new + h, nb))
        if not math.isfinite(cost[g]):
            return []
        cells = [g]
        while cells[-1] != s:
            cells.append(came[cells[-1]])
        cells.reverse()
        pts = [np.array([self.n[i], self.e[j]]) for i, j in cells]
        return [np.asarray(start[:2], float), *pts[1:-1], np.asarray(goal, float)]

    def plan(self, start: np.ndarray, goal: np.ndarray) -> list[np.ndarray]:
        """Waypoints after ``start``, about ``spacing`` apart, ending at ``goal``."""
        pts = self.path(start, goal)
        if not pts:
            return [np.asarray(goal, float)]
        out, run = [], 0.0
        for a, b in zip(pts, pts[1:]):
            run += float(np.hypot(*(b - a)))
            if run >= self.spacing:
                out.append(b)
                run = 0.0
        if not out or np.hypot(*(out[-1] - pts[-1])) > 1e-9:
            out.append(pts[-1])
        return out


def reach_of(vessel) -> float:
    """How near a waypoint counts as reached: 60 m, or 1.5 ship lengths for long ships."""
    return max(60.0, 1.5 * vessel.length)


@dataclass
class Route:
    """One ship's waypoints and how far along them it is."""

    waypoints: list[np.ndarray]
    leg: int = 0
    reach: float = 80.0
    distance: float = field(default=math.nan)  # to the current waypoint, last time

    @property
    def waypoint(self) -> np.ndarray:
        return self.waypoints[self.leg]

    @property
    def final(self) -> bool:
        return self.leg == len(self.waypoints) - 1


class MissionLayer:
    """Routes for the ships Sailing drives, rewritten into their observations."""

    def __init__(self, harbour: Harbour, planner: RoutePlanner | None = None) -> None:
        self.harbour = harbour
        self.planner = planner or RoutePlanner(harbour)
        self.routes: dict[int, Route] = {}
        self._cache: dict[tuple, list[np.ndarray]] = {}

    def start(self, ship: int, position: np.ndarray, mission: Mission, reach: float) -> Route:
        """Plan ``mission`` from ``position`` for row ``ship``."""
        waypoints, here = [], np.asarray(position[:2], float)
        for p in mission.points(self.harbour):
            key = (tuple(np.round(here, 0)), tuple(np.round(p, 0)))
            if key not in self._cache:
                self._cache[key] = self.planner.plan(here, p)
            waypoints += self._cache[key]
            here = p
        route = self.routes[ship] = Route(waypoints, reach=reach)
        route.distance = float(np.hypot(*(route.waypoint - position[:2])))
        return route

    def update(self, states: np.ndarray) -> dict[int, float]:
        """Advance every route whose ship reached its waypoint; returns the metres each ship
        gained towards its current waypoint since the last update (Sailing's progress)."""
        progress = {}
        for k, r in self.routes.items():
            p = states[k, :2]
            d = float(np.hypot(*(r.waypoint - p)))
            progress[k] = r.distance - d
            while not r.final and (d < r.reach or self._passed(r, p)):
                r.leg += 1
                d = float(np.hypot(*(r.waypoint - p)))
            r.distance = d
        return progress

    @staticmethod
    def _passed(r: Route, p: np.ndarray) -> bool:
        """The ship is beyond its waypoint along the next leg (it went by wide of it)."""
        wp, nxt = r.waypoints[r.leg], r.waypoints[r.leg + 1]
        return float(np.dot(p - wp, nxt - wp)) > 0.0

    def rewrite(self, obs: np.ndarray, states: np.ndarray) -> np.ndarray:
        """``obs`` with each routed ship's goal features pointing at its waypoint."""
        for k, r in self.routes.items():
            dn, de = r.waypoint - states[k, :2]
            bearing = wrap_pi(math.atan2(de, dn) - states[k, 2])
            obs[k, GOAL_SLICE] = (math.hypot(dn, de) / 1000.0, math.sin(bearing),
                                  math.cos(bearing))
        return obs
