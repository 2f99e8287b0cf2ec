"""The human-rule metrics of an episode, per ship, as the paper's Tables 3-5 count them."""

from __future__ import annotations

import numpy as np


class RuleMetrics:
    """Per-episode human-rule metrics of every ship, accumulated as arrays.

    Channel time and the share of it in the lane whose direction matches the ship's course
    (starboard-side traffic), time in the recreation zone, minimum distance to every other
    ship, and the number of speed and steering actions: orders that changed the target
    speed or heading (paper Tables 3-5).
    """

    def __init__(self, ids: list[str]) -> None:
        n = len(ids)
        self.ids = ids
        self.channel_time = np.zeros(n)
        self.correct_lane_time = np.zeros(n)
        self.recreation_time = np.zeros(n)
        self.min_distance = np.full((n, n), np.inf)
        self.speed_actions = np.zeros(n, int)
        self.steering_actions = np.zeros(n, int)
        self.helm_reversals = np.zeros(n, int)  # steering orders the other way from the last
        self.helm_held = np.zeros(n, int)  # orders the other way not obeyed: the helm held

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
