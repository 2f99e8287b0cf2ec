"""The Mission layer: a mission becomes a route of destinations for Sailing.

A mission is what a skipper is told: depart to an offshore destination, enter to a berth, or
visit survey points in order. :class:`RoutePlanner` plans the way there over the harbour's
navigable grid: one Dijkstra search back from a destination gives every cell its cheapest
next move there, so a route from any start is a walk down that field. Cells closer to a
structure than the clearance are blocked. Sailing against a channel lane's direction costs
``wrong_lane_cost`` times more, so routes keep to the starboard lane. The recreation zone
costs ``recreation_cost`` times more.
:class:`MissionLayer` follows the ship along the path (:class:`Route`) and hands Sailing
the point a look-ahead distance further on as its goal, the way a pilot steers for a mark
ahead rather than for the next buoy: the goal moves smoothly, and heading for it keeps the
ship on the route. :class:`.MissionGoal` (``envs/wrappers.py``) writes that goal into the
ship's observation (Formula 1) and scores Sailing by the metres gained along the route.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass

import numpy as np

from ..cosim.geometry import wrap_pi
from ..cosim.scenario import ShipSpec
from ..cosim.world import Harbour
from ..fmi.presets import Vessel

_MOVES = [(dn, de) for dn in (-1, 0, 1) for de in (-1, 0, 1) if dn or de]


@dataclass(frozen=True)
class Mission:
    """``depart`` / ``enter``: one destination; ``survey``: several points in order."""

    kind: str
    destinations: tuple[str | tuple[float, float], ...]

    def points(self, harbour: Harbour) -> list[np.ndarray]:
        return [harbour.point(d) if isinstance(d, str) else np.asarray(d, float)
                for d in self.destinations]


def own_mission_of(own: ShipSpec) -> Mission:
    """The own ship's mission in a case: enter (its goal lies further north, in the
    harbour) or depart, to its goal."""
    kind = "enter" if own.goal[0] > own.start[0] else "depart"
    return Mission(kind, (tuple(float(x) for x in own.goal),))


class RoutePlanner:
    """Cheapest paths over a grid of ``cell`` metres that prefer the correct lane.

    Training starts ships anywhere, so a search per start would be a third of the rollout
    time; instead the cost to go and the next cell of every cell are found once per goal
    cell (one search backwards from the goal) and kept in ``_fields``.
    """

    def __init__(self, harbour: Harbour, cell: float = 25.0, clearance: float = 45.0,
                 wrong_lane_cost: float = 8.0, recreation_cost: float = 4.0,
                 berth_room: float = 120.0, room_cost: float = 2.0) -> None:
        self.harbour, self.cell = harbour, cell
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
        # nearer than ``berth_room`` to a structure costs up to ``room_cost`` times more, so
        # a route rounds a pier head or a breakwater end wide and lines up with a gap early
        # (a ship cuts the corners it is routed round)
        from scipy.ndimage import distance_transform_edt

        solid = harbour.on_obstacle(gn, ge)
        room = distance_transform_edt(~solid) * cell if solid.any() else np.full(gn.shape, np.inf)
        self.room = 1.0 + (room_cost - 1.0) * np.clip((berth_room - room) / berth_room, 0, 1)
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
        self._costs = self._graph = None  # the moves' costs, and as a sparse matrix
        self._fields: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

    def cell_of(self, p: np.ndarray) -> tuple[int, int]:
        """The grid cell (row, column) holding position ``p`` (north, east)."""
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

    def _move_costs(self) -> np.ndarray:
        """``[k, i, j]``: the cost of the move ``_MOVES[k]`` from cell (i, j); inf where it
        leaves the grid, or leaves or enters a blocked cell."""
        rows, cols = self.blocked.shape

        def pad(a: np.ndarray, fill: object) -> np.ndarray:
            return np.pad(a, 1, constant_values=fill)

        free, lanes = pad(~self.blocked, False), pad(self.lane_heading, np.nan)
        divider, recreation, room = (pad(self.divider, False), pad(self.recreation, False),
                                     pad(self.room, 1.0))
        costs = np.full((len(_MOVES), rows, cols), np.inf)
        for k, (dn, de) in enumerate(_MOVES):
            nb = (slice(1 + dn, rows + 1 + dn), slice(1 + de, cols + 1 + de))
            lane = lanes[nb]
            in_lane = ~np.isnan(lane)  # (left out of wrap_pi: NaN makes its % ten times slower)
            wrong = np.zeros(lane.shape, bool)
            wrong[in_lane] = np.abs(wrap_pi(math.atan2(de, dn) - lane[in_lane])) > math.pi / 2
            step = np.full(lane.shape, math.hypot(dn, de))
            step = np.where(wrong, step * self.wrong_lane_cost,
                            np.where(divider[nb], step * 1.5, step))
            step = np.where(recreation[nb], step * self.recreation_cost, step)
            step = step * room[nb]
            costs[k] = np.where(~self.blocked & free[nb], step, np.inf)
        return costs

    def field(self, goal_cell: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Every cell's cost to go to the free cell ``goal_cell`` and the flat index of its
        next cell on the way (-1 at the goal and where it cannot be reached); found once per
        goal cell.

        Of the equally cheap next cells (open water has many) it takes the one most nearly
        towards the goal, so that a path keeps near the straight line rather than running
        diagonally first and straight after."""
        if goal_cell in self._fields:
            return self._fields[goal_cell]
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import dijkstra

        rows, cols = self.blocked.shape
        index = np.arange(rows * cols).reshape(rows, cols)
        if self._graph is None:
            self._costs = self._move_costs()
            # entry [nb, c] the cost of c -> nb: the graph reversed, so that one search from
            # the goal finds every cell's cost to go
            ok = np.isfinite(self._costs)
            k, i, j = np.nonzero(ok)
            shift = np.array([dn * cols + de for dn, de in _MOVES])
            c = index[i, j]
            self._graph = csr_matrix((self._costs[ok], (c + shift[k], c)),
                                     shape=(rows * cols, rows * cols))
        cost = dijkstra(self._graph, indices=goal_cell[0] * cols + goal_cell[1])
        here = cost.reshape(rows, cols)
        there = np.pad(here, 1, constant_values=np.inf)
        tn, te = goal_cell[0] - index // cols, goal_cell[1] - index % cols
        far = np.maximum(np.hypot(tn, te), 1e-9)
        best, succ = np.full((rows, cols), -np.inf), np.full((rows, cols), -1)
        reached = np.isfinite(here)
        for k, (dn, de) in enumerate(_MOVES):
            # a move on a cheapest path (to rounding) whose direction is nearer the goal's
            nb = (slice(1 + dn, rows + 1 + dn), slice(1 + de, cols + 1 + de))
            tight = reached & (self._costs[k] + there[nb] <= here * (1 + 1e-12))
            toward = (dn * tn + de * te) / (math.hypot(dn, de) * far)
            better = tight & (toward > best)
            best[better], succ[better] = toward[better], index[better] + dn * cols + de
        self._fields[goal_cell] = cost, succ.ravel()
        return self._fields[goal_cell]

    def path(self, start: np.ndarray, goal: np.ndarray) -> list[np.ndarray]:
        """Cell centres from start to goal (the end points included), or [] if none: a
        cheapest path, walked down the goal's :meth:`field`."""
        s, g = self._free_near(self.cell_of(start)), self._free_near(self.cell_of(goal))
        cost, succ = self.field(g)
        cols = self.blocked.shape[1]
        c, end = s[0] * cols + s[1], g[0] * cols + g[1]
        if not math.isfinite(cost[c]):
            return []
        cells = [c]
        while c != end:
            c = int(succ[c])
            cells.append(c)
        i, j = np.divmod(np.array(cells[1:-1], int), cols)
        pts = np.column_stack([self.n[i], self.e[j]])
        return [np.asarray(start[:2], float), *pts, np.asarray(goal, float)]


def reach_of(vessel: Vessel) -> float:
    """How near a destination counts as reached: 60 m, or 1.5 ship lengths for long ships."""
    return max(60.0, 1.5 * vessel.length)


def lookahead_of(vessel: Vessel) -> float:
    """How far ahead along the route Sailing's goal lies: 150 m, or two ship lengths. About
    a turning radius: nearer, the goal swings round at every kink of the grid path; further,
    the ship cuts the corners it was routed round."""
    return max(150.0, 2.0 * vessel.length)


class Route:
    """One ship's planned path as a polyline, and how far along it the ship is.

    ``s`` is the arc length of the ship's projection on the path, searched near the last
    one so that a path passing close to itself is not short-cut. Sailing's goal is the point
    ``lookahead`` metres further on (pure pursuit), held at the next mission destination
    (a survey point, the final goal) until the ship is within ``reach`` of it.
    """

    BACK, AHEAD = 150.0, 400.0  # the projection's search window around the last one [m]

    def __init__(self, points: list[np.ndarray], stops: list[int], lookahead: float,
                 reach: float) -> None:
        pts = np.array(points, float)
        seg = np.diff(pts, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        # kept as Python floats: every decision walks a few dozen segments, where numpy's
        # per-call cost would be most of the time
        self.points, self.segments = pts.tolist(), seg.tolist()
        self.lengths = lengths.tolist()
        self.cum = np.concatenate([[0.0], np.cumsum(lengths)]).tolist()  # arc length [m]
        self.stops = [self.cum[i] for i in stops]  # arc lengths of the destinations
        self.lookahead, self.reach = lookahead, reach
        self.s = 0.0
        self.stop = 0
        self._p = pts[0].copy()  # the ship's position at the last advance

    @property
    def final(self) -> bool:
        return self.stop == len(self.stops) - 1

    @property
    def waypoint(self) -> np.ndarray:
        """The goal Sailing steers for."""
        return np.array(self._at(min(self.s + self.lookahead, self.stops[self.stop])))

    def to_go(self, p: np.ndarray) -> float:
        """Metres still to sail from ``p`` to the next destination: back to the path, then
        along it. Near the destination it is the straight distance to it, so the last
        metres of an approach count as much as the first."""
        n, e = self._at(self.s)
        return self.stops[self.stop] - self.s + math.hypot(n - float(p[0]), e - float(p[1]))

    @property
    def destination(self) -> np.ndarray:
        return self.point_at(self.stops[self.stop])

    def point_at(self, s: float) -> np.ndarray:
        """The path point ``s`` metres along it (clamped to the ends)."""
        return np.array(self._at(s))

    def _at(self, s: float) -> tuple[float, float]:
        if not self.lengths:
            return tuple(self.points[-1])
        i = min(max(bisect_left(self.cum, s) - 1, 0), len(self.lengths) - 1)
        length = self.lengths[i]
        t = 0.0 if length == 0 else (s - self.cum[i]) / length
        t = min(max(t, 0.0), 1.0)
        (n, e), (dn, de) = self.points[i], self.segments[i]
        return n + t * dn, e + t * de

    def project(self, p: np.ndarray) -> float:
        """Arc length of the path point nearest ``p`` within the search window."""
        if not self.lengths:
            return 0.0
        pn, pe = float(p[0]), float(p[1])
        lo = max(0, bisect_left(self.cum, self.s - self.BACK) - 1)
        hi = min(bisect_left(self.cum, self.s + self.AHEAD) + 1, len(self.lengths))
        best, k, tk = math.inf, lo, 0.0
        for i in range(lo, hi):
            (n, e), (dn, de), length = self.points[i], self.segments[i], self.lengths[i]
            t = ((pn - n) * dn + (pe - e) * de) / max(length, 1e-9) ** 2
            t = min(max(t, 0.0), 1.0)
            d = math.hypot(n + t * dn - pn, e + t * de - pe)
            if d < best:  # the first of equals, as argmin
                best, k, tk = d, i, t
        return self.cum[k] + tk * self.lengths[k]

    def advance(self, p: np.ndarray) -> float:
        """Move the ship's place on the path to ``p``; returns the metres gained: how much
        :meth:`to_go` shrank."""
        before = self.to_go(self._p)
        self.s = min(self.project(p), self.stops[self.stop])
        gained = before - self.to_go(p)
        pn, pe = float(p[0]), float(p[1])
        while not self.final:
            n, e = self._at(self.stops[self.stop])
            if math.hypot(n - pn, e - pe) >= self.reach:
                break
            self.stop += 1
        self._p = np.array(p, float)
        return gained


class MissionLayer:
    """Routes for the ships Sailing drives, rewritten into their observations."""

    def __init__(self, harbour: Harbour, planner: RoutePlanner | None = None) -> None:
        self.harbour = harbour
        self.planner = planner or RoutePlanner(harbour)
        self.routes: dict[int, Route] = {}
        self._cache: dict[tuple, list[np.ndarray]] = {}

    def start(self, ship: int, position: np.ndarray, mission: Mission, reach: float,
              lookahead: float = 150.0) -> Route:
        """Plan ``mission`` from ``position`` for row ``ship``."""
        here = np.asarray(position[:2], float)
        points, stops = [here], []
        for p in mission.points(self.harbour):
            # the planner's path depends on the start only through its grid cell: a ship
            # that starts a few metres off its last start reuses the route
            key = (self.planner.cell_of(here), tuple(float(x) for x in p))
            if key not in self._cache:
                path = self.planner.path(here, p)
                self._cache[key] = path[1:] if path else [np.asarray(p, float)]
            points += self._cache[key]
            stops.append(len(points) - 1)
            here = p
        route = self.routes[ship] = Route(points, stops, lookahead, reach)
        return route

    def update(self, states: np.ndarray) -> dict[int, float]:
        """Move every routed ship along its route; returns the metres each gained along it
        since the last update (Sailing's progress)."""
        return {k: r.advance(states[k, :2]) for k, r in self.routes.items()}
