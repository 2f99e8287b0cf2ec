"""The human-rule metrics of an episode, per ship, as the paper's Tables 3-5 count them."""

from __future__ import annotations

import math

import numpy as np

from ..cosim.encounters import course_over_ground
from ..cosim.execution import Execution, Observer
from ..cosim.geometry import DecisionGeometry, wrap_pi


class RuleMetrics(Observer):
    """Per-episode human-rule metrics of every ship, accumulated as arrays.

    Channel time and the share of it in the lane whose direction matches the ship's course
    (starboard-side traffic), time in the recreation zone, minimum distance to every other
    ship, and the number of speed and steering actions: orders that changed the target
    speed or heading (paper Tables 3-5). The simulation counts the orders as it gives them;
    the rest this observer samples from the execution at reset and at the end of every
    decision (every ``every`` communication steps), after :class:`.DecisionGeometry` (an
    observer added before it) has sensed the decision. ``active`` is the simulation's own
    array of ships still sailing, read in place. Its per-ship state of the moment
    (``in_channel``, ``wrong_lane``, ``in_recreation``) is what the rewards pay for.
    """

    def __init__(self, ids: list[str], geometry: DecisionGeometry, active: np.ndarray,
                 lane: np.ndarray, lane_heading: np.ndarray, recreation: np.ndarray,
                 decision_period: float, every: int) -> None:
        """``lane``, ``recreation``: per map area, whether it is a channel lane or the
        recreation zone; ``lane_heading`` [rad]: each lane's direction of traffic."""
        self.ids = ids
        self._geometry, self._active = geometry, active
        self._lane, self._lane_heading, self._recreation = lane, lane_heading, recreation
        self._decision_period, self.every = decision_period, every
        self._start()

    def _start(self) -> None:
        """Every figure of a new episode, at nought (the one list of them: a reset cannot
        forget one)."""
        n = len(self.ids)
        self.channel_time = np.zeros(n)
        self.correct_lane_time = np.zeros(n)
        self.recreation_time = np.zeros(n)
        self.min_distance = np.full((n, n), np.inf)
        self.speed_actions = np.zeros(n, int)
        self.steering_actions = np.zeros(n, int)
        self.helm_reversals = np.zeros(n, int)  # steering orders the other way from the last
        self.helm_held = np.zeros(n, int)  # orders the other way not obeyed: the helm held
        self.in_channel = np.zeros(n, bool)  # midship in a channel lane, per ship
        self.wrong_lane = np.zeros(n)  # 1.0 where in a lane against its direction
        self.in_recreation = np.zeros(n)  # 1.0 where in the recreation zone

    # -- observer hooks -------------------------------------------------------------------------
    def on_reset(self, execution: Execution) -> None:
        self._start()
        self.sample(execution, 0.0)

    def after_step(self, execution: Execution) -> None:
        if execution.step_count % self.every == 0:  # a decision ended
            self.sample(execution, self._decision_period)

    def sample(self, execution: Execution, dt: float) -> None:
        """The rule state now, and ``dt`` seconds of it counted."""
        g = self._geometry
        # course over ground; a (nearly) stopped ship's course is its heading
        course = course_over_ground(g.velocity, execution.states[:, 2])
        mid = g.inside[:, 0]  # (N, A) areas holding each ship's midship point
        lanes = mid[:, self._lane]
        against = np.abs(wrap_pi(course[:, None] - self._lane_heading[None, :])) > math.pi / 2
        in_channel = lanes.any(1)
        wrong = (lanes & against).any(1)
        rec_zone = mid[:, self._recreation].any(1)
        self.in_channel = in_channel
        self.wrong_lane = wrong.astype(float)
        self.in_recreation = rec_zone.astype(float)
        act = self._active
        self.channel_time += dt * (act & in_channel)
        self.correct_lane_time += dt * (act & in_channel & ~wrong)
        self.recreation_time += dt * (act & rec_zone)
        np.minimum(self.min_distance, np.where(act[:, None], g.distance, np.inf),
                   out=self.min_distance)

    # -- the record -----------------------------------------------------------------------------
    def summary(self, k: int) -> dict:
        ct = float(self.channel_time[k])
        return {"lane_compliance": float(self.correct_lane_time[k]) / ct if ct > 0 else 1.0,
                "channel_time": ct, "recreation_zone_time": float(self.recreation_time[k]),
                "min_distance": {other: float(self.min_distance[k, j])
                                 for j, other in enumerate(self.ids) if j != k},
                "speed_actions": int(self.speed_actions[k]),
                "steering_actions": int(self.steering_actions[k]),
                "helm_reversals": int(self.helm_reversals[k]),
                "helm_held": int(self.helm_held[k])}
