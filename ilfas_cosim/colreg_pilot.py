"""``colreg``: the named scripted fallback that keeps clear of traffic by the rules.

The Mission layer's route (the one the learned ship steers along, :class:`.MissionGoal`), at
service speed and slowing for the berth as the scripted pilot does, with a watch on every
other ship the way a bridge officer keeps one: a straight-line CPA/TCPA per ship, the
encounter named once when the risk appears (:func:`.encounter`, as the judge names it) and
the duty that goes with it held until the ship has passed. What it does, by duty:

- **give way** (rules 8, 13-16 and 2: head-on, crossing from starboard, overtaking, a
  stopped ship): the smallest alteration off the route, at least ``MIN_ALTERATION``, that
  clears every ship in sight by ``MARGIN`` x the domain, passing astern of a ship crossing
  from starboard. To starboard; when overtaking or passing a stopped ship, starboard first
  and then port. Held, never eased (unless land closes it), until the ships have passed,
  then the route is planned again from where the ship is. When no heading clears, the best
  one at half speed or slower (astern of a ship it overtakes, stopped for a ship crossing
  from starboard, as case ships give way).
- **stand on** (rule 17: crossing from port, overtaken): course and speed kept until the
  give-way ship has clearly failed (the judge's ``stand_on_acts``), then as "give way",
  to starboard only (17(c)).

In restricted waters (a channel lane, or land within ``RESTRICTED`` lengths: the harbour's
basin and fairway) it keeps to its lane, as rule 9 asks, and gives way by speed only, as the
harbour's case ships do (:func:`.give_way_speed`): it falls in astern of a ship it would
overtake and stops for one crossing from starboard. An alteration begun in open water is
carried on into them.

It reads the true states and the ``[colreg]`` thresholds (the domain is the rules' figure
of what keeping clear means, not a tuned value), no sensors and no learning: a reference for
what rule-keeping costs on each suite, and a sanity check that the judge can be satisfied.
Headings that would bring land within ``CLEARANCE`` lengths of the track in the next
``LOOKAHEAD`` metres are not taken.
"""

from __future__ import annotations

import math

import numpy as np

from .cases.follower import APPROACH_TIME, give_way_speed, over_ground, steer
from .colreg import cpa_tcpa
from .config import ColregConfig
from .cosim.encounters import course_over_ground, encounter
from .cosim.geometry import wrap_pi
from .cosim.orders import KEEP
from .cosim.scenario import Scenario
from .cosim.world import Harbour
from .envs.wrappers import MissionGoal

GIVE_WAY = frozenset({"head-on", "crossing from starboard", "overtaking", "other stopped",
                      "own stopped"})
EITHER_SIDE = frozenset({"overtaking", "other stopped", "own stopped"})  # rules 13 and 2
MIN_ALTERATION = math.radians(30.0)  # large enough to be readily apparent (rule 8(b))
STEP = math.radians(10.0)  # the alterations tried, up to MAX_ALTERATION
MAX_ALTERATION = math.radians(90.0)
MARGIN = 1.25  # x the domain: what a chosen heading must predict, hull to hull
LOOKAHEAD = 600.0  # m of a candidate heading checked for land ...
CLEARANCE = 0.75  # ... this many own lengths to either side of the track
RESTRICTED = 6.0  # own lengths: land this near (or a channel lane) is restricted water
DEADBAND = 1.0  # heading steps: a course error this small gets no helm order
_ALTERATIONS = np.arange(0.0, MAX_ALTERATION + 1e-9, STEP)


class ColregPilot:
    """The own ship (row 0) of ``scenario`` on its route, keeping clear as above."""

    def __init__(self, harbour: Harbour, scenario: Scenario, service_speed: float,
                 colreg: ColregConfig) -> None:
        self.harbour, self.c, self.speed = harbour, colreg, service_speed
        own = scenario.ships[0]
        self.own, self.vessel = own, own.vessel
        self.length = np.array([s.vessel.length for s in scenario.ships], float)
        self.goal = MissionGoal()
        self.goal.begin(harbour, 0, own, np.asarray(own.start[:2], float))
        self._edges = harbour.obstacle_segments()
        self._lanes = np.array([a.kind == "channel_lane" for a in harbour.areas], bool)
        self.duties: dict[int, str] = {}  # ship -> its encounter, from risk until passed
        self.base: float | None = None  # the route heading when the avoidance began
        self.alteration = 0.0  # rad off ``base``, + starboard: held while giving way

    def desired(self, states: np.ndarray) -> tuple[float, float]:
        """Speed [m/s] and heading [rad] along the route with no traffic: for the look-ahead
        point, easing out of the berth and slowing for the destination."""
        self.goal.advance(0, states)
        route = self.goal.layer.routes[0]
        p = states[0, :2]
        rel = route.waypoint - p
        speed = self.speed
        if np.hypot(*(p - self.own.start[:2])) < 2.0 * self.vessel.length:
            speed = min(speed, max(1.0, 0.5 * speed))  # leaving the berth: ease out
        if route.final:
            speed = min(speed, max(0.5, route.to_go(p) / APPROACH_TIME))
        return speed, math.atan2(rel[1], rel[0])

    def act(self, obs: np.ndarray, states: np.ndarray, targets: np.ndarray) -> np.ndarray:
        speed, heading = self.desired(states)
        speed, heading = self._keep_clear(states, targets, speed, heading)
        v = self.vessel
        action = steer(float(targets[0, 0]), float(targets[0, 1]), speed, heading,
                       v.speed_step, v.heading_step, v.max_speed)
        if abs(float(wrap_pi(heading - targets[0, 1]))) <= DEADBAND * v.heading_step:
            action[1] = KEEP  # within a step of the course asked: no helm order
        return action

    # -------------------------------------------------------------------------- the watch

    def _waters(self, states: np.ndarray) -> tuple[float, bool]:
        """The domain [m] and whether own is in restricted waters: in a channel lane, or
        land within ``RESTRICTED`` lengths."""
        c, n, e = self.c, float(states[0, 0]), float(states[0, 1])
        in_lane = bool(self.harbour.locate(n, e)[0][self._lanes].any())
        near_land = self._land_distance(n, e) < RESTRICTED * self.vessel.length
        return (c.domain_channel if in_lane else c.domain_open_water) * self.length[0], \
            in_lane or near_land

    def _land_distance(self, n: float, e: float) -> float:
        """Metres from (n, e) to the nearest edge of an obstacle (thin breakwaters too)."""
        seg = self._edges
        if not len(seg):
            return math.inf
        a, d = seg[:, :2], seg[:, 2:] - seg[:, :2]
        t = np.clip(((np.array([n, e]) - a) * d).sum(1) / np.maximum((d * d).sum(1), 1e-9),
                    0.0, 1.0)
        closest = a + d * t[:, None]
        return float(np.hypot(closest[:, 0] - n, closest[:, 1] - e).min())

    def _hull_cpa(self, states: np.ndarray, velocity: np.ndarray, own_velocity: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every other ship's predicted hull CPA [m], TCPA [s] and range [m] with own at
        ``own_velocity`` (..., 2); row 0 (own) is inf."""
        rel_p = states[:, :2] - states[0, :2]
        rel_v = velocity - own_velocity[..., None, :]
        cpa, tcpa = cpa_tcpa(rel_p, rel_v)
        hull = np.maximum(cpa - 0.5 * (self.length + self.length[0]), 0.0)
        hull[..., 0] = np.inf
        return hull, tcpa, np.hypot(rel_p[:, 0], rel_p[:, 1])

    def _keep_clear(self, states: np.ndarray, targets: np.ndarray, speed: float,
                    heading: float) -> tuple[float, float]:
        c = self.c
        velocity = over_ground(states)
        course = course_over_ground(velocity, states[:, 2])
        own_speed = float(np.hypot(*velocity[0]))
        domain, restricted = self._waters(states)
        hull, tcpa, rng = self._hull_cpa(states, velocity, velocity[0])
        near = rng <= c.detection_range
        near[0] = False
        for j in list(self.duties):  # passed (range opening) or gone out of sight
            if tcpa[j] < 0.0 or not near[j]:
                del self.duties[j]
        at_risk = near & (tcpa >= 0.0) & (tcpa <= c.risk_tcpa) & (hull < domain)
        for j in np.flatnonzero(at_risk):
            if int(j) not in self.duties:
                self.duties[int(j)] = encounter(
                    (states[0, 0], states[0, 1]), float(course[0]), own_speed,
                    (states[j, 0], states[j, 1]), float(course[j]),
                    float(np.hypot(*velocity[j])))
        give_way = [j for j, kind in self.duties.items() if kind in GIVE_WAY]
        failed = [j for j, kind in self.duties.items() if kind not in GIVE_WAY
                  and 0.0 <= tcpa[j] < c.stand_on_acts and hull[j] < domain]
        if not give_way and not failed:
            if any(kind not in GIVE_WAY for kind in self.duties.values()):
                return float(targets[0, 0]), float(targets[0, 1])  # stand on: course, speed
            if self.base is not None and not self._clears(states, velocity, speed, heading,
                                                          domain, ()):
                return speed, wrap_pi(self.base + self.alteration)  # not yet clear to resume
            if self.base is not None:  # back to the route: planned again from here
                self.goal.begin(self.harbour, 0, self.own, states[0, :2].copy())
                speed, heading = self.desired(states)
            self.base, self.alteration = None, 0.0
            return speed, heading
        if restricted and self.base is None:  # keep to the lane, give way by speed
            return min(speed, give_way_speed(0, states, velocity)), heading
        if self.base is None:
            self.base = heading
        either = not failed and all(self.duties[j] in EITHER_SIDE for j in give_way)
        astern = [j for j in give_way if self.duties[j] == "crossing from starboard"]
        best, best_cpa, fallback = None, -1.0, None
        for a in self._candidates(either):
            h = float(wrap_pi(self.base + a))
            if not self._on_water(states, h):
                continue
            if self._clears(states, velocity, speed, h, domain, astern):
                best = a
                break
            worst = self._worst(states, velocity, speed, h)
            if worst > best_cpa:
                best_cpa, fallback = worst, a
        if best is None:  # no heading clears: the best one, slowed as a follower slows
            self.alteration = self.alteration if fallback is None else fallback
            slow = give_way_speed(0, states, velocity)
            return min(speed, slow, 0.5 * speed) if math.isfinite(slow) else 0.5 * speed, \
                float(wrap_pi(self.base + self.alteration))
        self.alteration = best
        return speed, float(wrap_pi(self.base + best))

    def _candidates(self, either_side: bool) -> list[float]:
        """Alterations off ``base``, smallest first, none smaller than the one held (a
        decisive alteration is not eased while the ships are passing) unless land leaves
        nothing larger; the smaller ones come last."""
        held = abs(self.alteration)
        larger = [a for a in _ALTERATIONS if a >= max(MIN_ALTERATION, held) - 1e-9]
        smaller = [a for a in _ALTERATIONS[::-1] if MIN_ALTERATION - 1e-9 <= a < held - 1e-9]
        options = larger + smaller
        if not either_side:
            return options if self.alteration >= 0.0 else [-a for a in options]
        out = []
        for a in options:
            out += [a, -a] if self.alteration >= 0.0 else [-a, a]
        return out

    def _prediction(self, states: np.ndarray, velocity: np.ndarray, speed: float,
                    heading: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        own_v = max(speed, 0.5) * np.array([math.cos(heading), math.sin(heading)])
        hull, tcpa, rng = self._hull_cpa(states, velocity, own_v)
        return hull, tcpa, own_v

    def _clears(self, states: np.ndarray, velocity: np.ndarray, speed: float, heading: float,
                domain: float, astern: list[int]) -> bool:
        """Own at (speed, heading) passes every ship in sight by ``MARGIN`` x the domain, or
        the ship has passed; and astern of the ships in ``astern`` (it does not cross
        ahead)."""
        hull, tcpa, own_v = self._prediction(states, velocity, speed, heading)
        rng = np.hypot(*(states[:, :2] - states[0, :2]).T)
        relevant = (rng <= self.c.detection_range) & (tcpa >= 0.0) & (tcpa <= self.c.risk_tcpa)
        if np.any(relevant & (hull < MARGIN * domain)):
            return False
        for j in astern:  # at the CPA, own is behind the crossing ship's beam
            t = max(float(tcpa[j]), 0.0)
            rel = states[j, :2] + velocity[j] * t - (states[0, :2] + own_v * t)
            if float(rel @ velocity[j]) < 0.0:  # own ahead of its bow: it would cross ahead
                return False
        return True

    def _worst(self, states: np.ndarray, velocity: np.ndarray, speed: float,
               heading: float) -> float:
        hull, tcpa, _ = self._prediction(states, velocity, speed, heading)
        ahead = (tcpa >= 0.0) & (tcpa <= self.c.risk_tcpa)
        return float(hull[ahead].min()) if ahead.any() else math.inf

    def _on_water(self, states: np.ndarray, heading: float) -> bool:
        """The next ``LOOKAHEAD`` metres at ``heading`` keep ``CLEARANCE`` lengths off land
        on either side (a track along a breakwater grounds the hull, not the midship)."""
        d = np.linspace(50.0, LOOKAHEAD, 12)[:, None]
        side = np.array([-1.0, 0.0, 1.0]) * CLEARANCE * self.vessel.length
        c, s = math.cos(heading), math.sin(heading)
        n = (states[0, 0] + d * c - side * s).ravel()
        e = (states[0, 1] + d * s + side * c).ravel()
        return bool(self.harbour.inside_bounds(n, e).all()
                    and not self.harbour.on_obstacle(n, e).any())
