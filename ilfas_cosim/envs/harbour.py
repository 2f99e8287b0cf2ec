"""The Sailing-layer simulation shared by the Gymnasium and PettingZoo environments.

One decision step (``[simulation] decision_period``): every ship's Sailing action changes its
targets (paper Formula 2), the execution runs the decision period in one call (the PID
autopilot instances turn targets into commands at every communication step), the execution's
observers sense the decision's end (the geometry, then the rule metrics), and rewards, ends
and sensors are computed for every ship at once (Formula 1 observations).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from ..config import Config
from ..cosim.duties import FEATURES as DUTY_FEATURES
from ..cosim.duties import DutyWatch
from ..cosim.encounters import course_over_ground, encounter
from ..cosim.execution import Execution
from ..cosim.geometry import TRACK_FEATURES, DecisionGeometry, wrap_pi
from ..cosim.orders import KEEP
from ..cosim.roles import ControlLayer
from ..cosim.scenario import Scenario
from ..cosim.sensors import AisTracker, Gnss, Lidar
from ..cosim.world import OBSTACLE_KINDS, Harbour
from ..fmi.presets import Vessel
from .metrics import RuleMetrics
from .observation import ENV_SLICE, GOAL_SLICE, TRACKS_START, obs_size
from .risk import collision_risk, rule_duties

OUTCOMES = ("arrival", "collision", "grounding", "left_map", "timeout")
# the ends paid ``[rewards] collision``, as codes (1 + index into OUTCOMES): leaving the map
# fails the mission as a grounding does; were it free, a ship paying for close quarters (or
# each step) would learn to sail off the chart to stop paying
ControlFactory = Callable[[Sequence[Vessel]], ControlLayer]  # the ships' vessels -> Control
# (a table indexed by code: np.isin costs tens of microseconds a call)
_FAILURE = np.isin(np.arange(len(OUTCOMES) + 1),
                   [1 + OUTCOMES.index(o) for o in ("collision", "grounding", "left_map")])


class HarbourSim:
    """All ships of ``scenario`` in ``harbour``; ``step`` takes one action per active ship."""

    def __init__(self, config: Config, harbour: Harbour, scenario: Scenario,
                 control: ControlFactory | None = None) -> None:
        """``control``: builds the Control layer for the ships' vessels (a manipulator, e.g.
        :func:`ilfas_cosim.rl.control_layer.control_layer`); it replaces the PID autopilots."""
        self.config = config
        self.rewards = config.rewards  # a curriculum stage may set its own (SailingEpisode.reset)
        self.harbour = harbour
        self.scenario = scenario
        self.ids = scenario.ids
        vessels = [s.vessel for s in scenario.ships]
        self.execution = Execution(config, list(zip(self.ids, vessels)),
                                   autopilot=control is None)
        self.control: ControlLayer | None = None
        if control is not None:
            self.control = control(vessels)
            self.execution.add_manipulator(self.control)
        s = config.sensors
        self.lidar = Lidar(s.lidar_rays, s.lidar_range, s.lidar_mount_height)
        self.static_segments = harbour.obstacle_segments(min_height=s.lidar_mount_height)
        self.gnss = Gnss(s.gnss_position_std, s.gnss_heading_std)
        self.k = s.tracked_ships
        self.length = np.array([v.length for v in vessels])
        self.beam = np.array([v.beam for v in vessels])
        self.max_speed = np.array([v.max_speed for v in vessels])
        self.speed_step = np.array([v.speed_step for v in vessels])
        self.heading_step = np.array([v.heading_step for v in vessels])
        self.goals = np.array([sp.goal for sp in scenario.ships])
        # the decision's geometry, then the rule metrics: observers of the execution,
        # sampling at reset and once a decision, in that order
        every = config.steps_per_decision
        self.geometry = DecisionGeometry(self.execution.states, self.length, self.beam,
                                         *harbour.area_index(), self.lidar.angles,
                                         self.lidar.max_range, self.static_segments, self.k,
                                         every)
        self._vn, self._ve = self.geometry.velocity[:, 0], self.geometry.velocity[:, 1]
        self._measured = s.gnss_position_std > 0 or s.gnss_heading_std > 0
        self.tracker = AisTracker(len(self.ids), config.simulation.decision_period,
                                  s.ais_interval, s.ais_position_std)
        c = config.colreg
        self.duties = DutyWatch(self.length, c.domain_open_water, c.risk_tcpa,
                                c.detection_range) if s.duties else None
        n = len(self.ids)
        diagonal = np.hypot(self.length, self.beam)
        contact = 0.5 * (diagonal[:, None] + diagonal[None, :])
        np.fill_diagonal(contact, -1.0)
        # neighbours that pass through each other (benchmark targets) never touch
        ghost = np.array([not sp.collide_with_targets for sp in scenario.ships])
        ghost[0] = False
        contact[(ghost[:, None] | ghost[None, :]) & (np.arange(n)[:, None] > 0)
                & (np.arange(n)[None, :] > 0)] = -1.0
        self._contact_distance = contact
        kinds = [a.kind for a in harbour.areas]
        self._obstacle = np.array([k in OBSTACLE_KINDS for k in kinds], bool)
        self._lane = np.array([k == "channel_lane" for k in kinds], bool)
        self._recreation = np.array([k == "recreation_zone" for k in kinds], bool)
        self._lane_heading = np.array([math.radians(float(a.properties.get("heading_deg", 0.0)))
                                       for a in harbour.areas if a.kind == "channel_lane"])
        self.obs_size = obs_size(config)
        self.active = np.ones(n, bool)
        self._last_turn = np.zeros(n, int)  # each ship's last heading order: -1 port, +1 starboard
        self.helm_hold = float(config.simulation.helm_hold)
        # seconds from each ship's last heading order to its next decision's order
        self._since_turn = np.full(n, np.inf)
        # ships driven by a case orchestrator: their goal is a sub-goal, and they arrive when
        # the orchestrator says their case is done
        self.scripted = np.zeros(n, bool)
        self.case_done = np.zeros(n, bool)
        self.sail_on = np.zeros(n, bool)  # an ended ship that keeps its targets (departs)
        self.outcome: list[str | None] = [None] * n
        self.contacts: list[dict | None] = [None] * n  # how each collision came about
        self.decisions = 0
        self.metrics = RuleMetrics(self.ids, self.geometry, self.active, self._lane,
                                   self._lane_heading, self._recreation,
                                   config.simulation.decision_period, every)
        self.execution.add_observer(self.geometry)
        self.execution.add_observer(self.metrics)

    @property
    def velocity(self) -> np.ndarray:
        """(N, 2) every ship's velocity over ground (north, east) [m/s] at this decision."""
        return self.geometry.velocity

    @property
    def target_speed(self) -> np.ndarray:
        return self.execution.targets[:, 0]

    @property
    def target_heading(self) -> np.ndarray:
        return self.execution.targets[:, 1]

    # -- episode ------------------------------------------------------------------------------
    def reset(self, seed: int, scenario: Scenario | None = None) -> np.ndarray:
        """New episode; ``scenario`` (same ships, other starts and goals) replaces the one
        given at construction for this and later episodes. Returns the first observations:
        :meth:`restart`, then :meth:`observe`."""
        self.restart(seed, scenario)
        return self.observe()

    def restart(self, seed: int, scenario: Scenario | None = None) -> None:
        """Everything of :meth:`reset` but the first observation, which a caller that has
        more to set first (the bus: the orchestrator node's first update) makes itself."""
        if scenario is not None:
            if [(s.id, s.vessel.name) for s in scenario.ships] != \
                    [(s.id, s.vessel.name) for s in self.scenario.ships]:
                raise ValueError("a new scenario must have the same ships and vessels")
            self.scenario = scenario
            self.goals[:] = [sp.goal for sp in scenario.ships]
        self.rng = np.random.default_rng(seed)
        self.active[:] = True  # before the execution's reset: the rule metrics read it
        # the execution's reset: its manipulators (the orchestrator), then its observers
        # (the geometry, the rule metrics)
        self.execution.reset([sp.start_parameters() for sp in self.scenario.ships], seed=seed)
        st = self.execution.states
        self._last_turn[:] = 0
        self._since_turn[:] = np.inf
        self.case_done[:] = False
        self.sail_on[:] = False
        self.outcome = [None] * len(self.ids)
        self.contacts = [None] * len(self.ids)
        self.decisions = 0
        self.tracker.reset(st[:, 0], st[:, 1], self._vn, self._ve)
        if self.duties is not None:
            self.duties.reset()

    def _goal_distance(self, position: np.ndarray | None = None) -> np.ndarray:
        p = self.execution.states if position is None else position
        return np.hypot(self.goals[:, 0] - p[:, 0], self.goals[:, 1] - p[:, 1])

    # -- one decision -------------------------------------------------------------------------
    @property
    def periods(self) -> tuple[int, ...]:
        """A decision's communication steps, split where the Control layer acts again."""
        if self.control is not None:
            return tuple(self.control.periods)
        return (self.config.steps_per_decision,)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[str | None]]:
        """``actions`` (N, 2) of ints; rows of inactive ships are ignored.

        Returns (observations (N, obs), rewards (N,), outcome per ship: None while sailing,
        else the reason it ended: 'arrival', 'collision', 'grounding', 'left_map' or
        'timeout'). It is :meth:`order`, the decision period's physics, :meth:`settle`;
        a vector environment runs the three itself, the physics of all its episodes at once.
        """
        self.order(actions)
        self.sail()
        return self.settle()

    def sail(self) -> None:
        """The decision period's physics: every manipulator (the orchestrator, in process or
        over the bus) acts once per decision, a learned Control again at each of its
        periods within it."""
        for k, n in enumerate(self.periods):
            self.execution.step(n, None if k == 0 else (self.control,))

    def order(self, actions: np.ndarray) -> None:
        """The Sailing orders of one decision: ``actions`` change the ships' targets."""
        a = np.asarray(actions, int)
        act = self.active.copy()
        ex = self.execution
        speed = np.clip(self.target_speed + (KEEP - a[:, 0]) * self.speed_step, 0.0,
                        self.max_speed)
        # a control action is a changed order: "speed up" at full speed (or "down" when
        # stopped) leaves the telegraph where it was and is not counted (nor penalised)
        speed_changed = act & (speed != self.target_speed)
        turn = a[:, 1] - KEEP  # -1 port, +1 starboard, 0 the heading kept
        since = self._since_turn
        if self.helm_hold > 0:  # the helm holds: the other way waits out the hold
            held = (act & ~self.scripted & (turn != 0) & (turn == -self._last_turn)
                    & (since < self.helm_hold - 1e-9))
            turn = np.where(held, 0, turn)
            self.metrics.helm_held += held
        heading_changed = act & (turn != 0)
        reversals = heading_changed & (turn == -self._last_turn)
        self._last_turn = np.where(heading_changed, turn, self._last_turn)
        self._since_turn = (np.where(heading_changed, 0.0, since)
                            + self.config.simulation.decision_period)
        m = self.metrics
        m.speed_actions += speed_changed
        m.steering_actions += heading_changed
        m.helm_reversals += reversals
        # an ended ship stops where it is, unless it sails on (a neighbour that departed)
        ex.targets[:, 0] = np.where(act, speed, np.where(self.sail_on, self.target_speed, 0.0))
        ex.targets[:, 1] = np.where(act, wrap_pi(self.target_heading + turn * self.heading_step),
                                    self.target_heading)
        self._ordered = (act, speed_changed, heading_changed, reversals, turn,
                         ex.states[:, :2].copy())

    def settle(self) -> tuple[np.ndarray, np.ndarray, list[str | None]]:
        """After the decision period's physics: sensors, rewards, ends (see :meth:`step`)."""
        act, speed_changed, heading_changed, reversals, turn, before = self._ordered
        ex = self.execution
        self.decisions += 1  # the execution's observers have sensed the decision's end
        r = self.rewards
        dist = self._goal_distance()
        # progress towards the goal the ship has now, so a new sub-goal gives no jump
        self.goal_progress = self._goal_distance(before) - dist  # metres gained, per ship
        rewards = r.step + r.progress * self.goal_progress
        if r.wrong_lane:
            rewards += r.wrong_lane * self.metrics.wrong_lane
        if r.recreation_zone:
            rewards += r.recreation_zone * self.metrics.in_recreation
        if r.close_quarters and len(self.ids) > 1:  # alone, a ship runs no risk
            hulls = 0.5 * r.cpa_between_hulls * self.length if r.cpa_between_hulls else None
            rewards += r.close_quarters * collision_risk(ex.states[:, :2], self.velocity,
                                                         r.cpa_limit, r.tcpa_limit, hulls)
        if (r.give_way or r.stand_on or r.cross_ahead) and len(self.ids) > 1:
            give, stand, ahead = rule_duties(ex.states[:, :2], self.velocity,
                                             ex.states[:, 2], self.length,
                                             self.config.colreg.domain_open_water,
                                             r.tcpa_limit, self.config.colreg.stand_on_acts)
            rewards += r.give_way * give * np.where(act, turn, 0)  # +1 starboard, -1 port
            rewards += r.stand_on * stand * (speed_changed | heading_changed)
            rewards += r.cross_ahead * ahead
        if r.control_action:
            rewards += r.control_action * (speed_changed.astype(float) + heading_changed)
        if r.helm_reversal:
            rewards += r.helm_reversal * reversals
        end = self._ends(dist)
        if ex.time >= self.config.simulation.max_time - 1e-9:
            end[end == 0] = len(OUTCOMES)  # timeout
        end[~act] = 0
        rewards += np.where(end == 1, r.arrival, 0.0)
        rewards += np.where(_FAILURE[end], r.collision, 0.0)
        rewards[~act] = 0.0
        for k in np.flatnonzero(end):
            self.outcome[k] = OUTCOMES[end[k] - 1]
            if end[k] == 2:
                self.contacts[k] = self._contact(k)
        self.active &= end == 0
        return self.observe(), rewards, list(self.outcome)

    def _ends(self, dist: np.ndarray) -> np.ndarray:
        """Code per ship: 0 sailing, else 1 + index into :data:`OUTCOMES` (by priority)."""
        st = self.execution.states
        n, e = st[:, 0], st[:, 1]
        code = np.zeros(len(n), int)
        code[((dist <= self.rewards.arrival_radius) & ~self.scripted) | self.case_done] = 1
        code[~self.harbour.inside_bounds(n, e)] = 4
        code[self.geometry.inside[..., self._obstacle].any(axis=(1, 2))] = 3
        # ship-ship contact (only pairs closer than their half diagonals can touch): a hull
        # corner of one inside the other's rectangle
        near = self.geometry.distance < self._contact_distance
        if near.any():
            corners = self.geometry.points[:, 1:]  # (N, 4, 2)
            rel_n = corners[:, None, :, 0] - n[None, :, None]
            rel_e = corners[:, None, :, 1] - e[None, :, None]
            c, s = np.cos(st[:, 2])[None, :, None], np.sin(st[:, 2])[None, :, None]
            touch = ((np.abs(rel_n * c + rel_e * s) <= 0.5 * self.length[None, :, None])
                     & (np.abs(rel_e * c - rel_n * s) <= 0.5 * self.beam[None, :, None])).any(-1)
            touch &= near
            self._touch = touch | touch.T
            code[self._touch.any(1)] = 2
        return code

    def _contact(self, k: int) -> dict:
        """Ship ``k``'s collision as it happened: the ship it touched (the nearest of any it
        touches), the encounter in COLREG terms, and both speeds over ground."""
        touching = np.flatnonzero(self._touch[k])
        j = int(touching[np.argmin(self.geometry.distance[k, touching])])
        st = self.execution.states
        speed = np.hypot(self._vn, self._ve)
        course = course_over_ground(self.velocity, st[:, 2])
        return {"with": self.ids[j],
                "encounter": encounter((st[k, 0], st[k, 1]), float(course[k]), float(speed[k]),
                                       (st[j, 0], st[j, 1]), float(course[j]), float(speed[j])),
                "speed": round(float(speed[k]), 2), "other_speed": round(float(speed[j]), 2)}

    # -- observation (Formula 1) ----------------------------------------------------------------
    def observe(self) -> np.ndarray:
        st = self.execution.states
        env = self.execution.environment
        g = self.geometry
        if self._measured:
            g.pose[:] = np.stack(self.gnss.measure(st[:, 0], st[:, 1], st[:, 2], self.rng), -1)
            n, e, h = g.pose[:, 0], g.pose[:, 1], g.pose[:, 2]
        else:
            n, e, h = st[:, 0], st[:, 1], st[:, 2]
        tracks = self.tracker.update(st[:, 0], st[:, 1], self.rng) if self.decisions else \
            self.tracker.estimates
        ranges = g.scan(self._measured)
        N = len(self.ids)
        obs = np.zeros((N, self.obs_size), np.float32)
        ch, sh = np.cos(h), np.sin(h)
        obs[:, 0] = n / 1000.0
        obs[:, 1] = e / 1000.0
        obs[:, 2:5] = st[:, 3:6] * (1.0, 1.0, 10.0)
        obs[:, 5], obs[:, 6] = sh, ch
        obs[:, 7] = self.target_speed
        # the target heading relative to the bow: what the autopilot is still turning through
        turn = self.target_heading - h
        obs[:, 8], obs[:, 9] = np.sin(turn), np.cos(turn)
        obs[:, ENV_SLICE] = [env[0], env[1], env[2], math.sin(env[3]),
                                      math.cos(env[3]), env[4], env[5] / 10.0,
                                      math.sin(env[6]), math.cos(env[6])]
        # the goal's bearing off the course the autopilot steers for, not off the bow: zero
        # means the present target heading leads to the goal, so a heading change is only
        # needed when it is not (the bow lags the target in a turn)
        dn, de = self.goals[:, 0] - n, self.goals[:, 1] - e
        bearing = wrap_pi(np.arctan2(de, dn) - self.target_heading)
        g0 = GOAL_SLICE.start
        obs[:, g0] = np.hypot(dn, de) / 1000.0
        obs[:, g0 + 1], obs[:, g0 + 2] = np.sin(bearing), np.cos(bearing)
        o = TRACKS_START
        if self.k:  # the k nearest tracked ships, nearest first, own body frame
            obs[:, o:o + self.k * TRACK_FEATURES] = g.nearest(tracks, self._measured)
        o += TRACK_FEATURES * self.k
        rays = self.lidar.rays
        obs[:, o:o + rays] = ranges / self.lidar.max_range
        o += rays
        if self.duties is not None:  # the same k ships, the same order as the track block
            self.duties.update(tracks, st[:, 2])
            o2 = o + DUTY_FEATURES * self.k
            obs[:, o:o2] = self.duties.block(n, e, tracks, self.k)
            o = o2
        if self.helm_hold > 0:  # the helm's last side, and the share of the hold left at
            # the next order (0: an order the other way will be obeyed)
            obs[:, o] = self._last_turn * np.clip(1.0 - self._since_turn / self.helm_hold,
                                                  0.0, 1.0)
        return obs

    def close(self) -> None:
        self.execution.close()
