"""The scripted waypoint follower: the named stand-in for a trained Sailing policy that
drives case ships until self-play takes over.

It acts in the Sailing action space (speed up/keep/down × left/keep/right), like the policy
it stands in for, choosing each decision the action whose new targets come closest to
what its command asks:

- **transit**: head for the waypoint at the leg's speed; before a waypoint with a script,
  slow down with distance (``approach_time``) so the ship arrives slowly, and hold the
  course for the last ship length (close to a point its bearing swings) to stop straight;
- **stay** / **wait** / **done**: stop (the autopilot brakes astern) and keep the heading;
- **cycle**: circle the waypoint: steer for a point running 40 degrees ahead on the
  circle (pure pursuit), which converges onto the circle from inside or out;
- ``Random``: Gauss-Markov deviations of speed and track, seeded per episode and ship,
  fading out over the last 60 m before a waypoint with a script.

A case with ``keep_clear = true`` also gives way as the collision regulations ask of it.
When another ship raises its CPA/TCPA alarm (closest approach under ``CLEAR_CPA`` within
``CLEAR_TCPA``) and this ship is the give-way vessel, overtaking it (rule 13) or having it
on its starboard side in a crossing (rule 15), the ship slows: it falls in ``CLEAR_CPA``
astern of the ship it would overtake, and stops for the crossing ship until the alarm
clears. It holds its track, as a script does; head-on meetings are left to the lanes, and
a stand-on ship stands on. By default case ships keep clear of no one, as in the paper's
cases.

It reads the true state (a script may): no sensors, no learning.
"""

from __future__ import annotations

import math

import numpy as np

from ..cosim.encounters import course_over_ground, encounter
from ..cosim.geometry import wrap_pi
from ..cosim.orders import KEEP
from .orchestrator import Command

APPROACH_TIME = 40.0  # s: approach speed = distance / this, before a stop
CREEP = 0.5  # m/s: the slowest approach
NOISE_FADE = 60.0  # m: Random noise fades out this close to a waypoint with a script
PURSUIT = math.radians(40.0)  # how far ahead on a Cycle's circle the follower aims
CLEAR_CPA = 100.0  # m: keep_clear gives way to a ship passing closer than this...
CLEAR_TCPA = 120.0  # s: ...within this time
FOLLOW_TIME = 60.0  # s: an overtaking ship closes the gap to CLEAR_CPA astern this slowly


class WaypointFollower:
    """Sailing actions for every ship with a command (other rows: keep), for ships of the
    given ``vessels`` (rows of the simulation)."""

    def __init__(self, vessels: list, decision_period: float) -> None:
        self.speed_step = np.array([v.speed_step for v in vessels])
        self.heading_step = np.array([v.heading_step for v in vessels])
        self.max_speed = np.array([v.max_speed for v in vessels])
        self.length = np.array([v.length for v in vessels])
        self.dt = decision_period
        self._noise = np.zeros((len(vessels), 2))  # speed [m/s], heading [rad] deviations
        self._rng = np.random.default_rng(0)

    def reset(self, seed: int) -> None:
        self._noise[:] = 0.0
        self._rng = np.random.default_rng([seed, 7])  # its own stream: the sim's stays intact

    def __call__(self, states: np.ndarray, targets: np.ndarray,
                 commands: dict[int, Command]) -> np.ndarray:
        actions = np.full((len(states), 2), KEEP, int)
        velocity = None
        for k, cmd in commands.items():
            speed, heading = self._desired(k, cmd, states[k], float(targets[k, 1]))
            if cmd.keep_clear and speed > 0.0:
                if velocity is None:
                    velocity = over_ground(states)
                speed = min(speed, give_way_speed(k, states, velocity))
            actions[k] = steer(float(targets[k, 0]), float(targets[k, 1]), speed, heading,
                               float(self.speed_step[k]), float(self.heading_step[k]),
                               float(self.max_speed[k]))
        return actions

    def _desired(self, k: int, cmd: Command, state: np.ndarray, keep_heading: float
                 ) -> tuple[float, float]:
        rel = cmd.waypoint - state[:2]
        d = float(np.hypot(*rel))
        if cmd.mode in ("wait", "stay", "done"):
            return 0.0, keep_heading
        if cmd.mode == "cycle":
            c = cmd.cycle
            # pure pursuit of a point running ahead on the circle
            beta = math.atan2(-rel[1], -rel[0])  # bearing of the ship from the centre
            ahead = beta + (1.0 if c.direction == "clockwise" else -1.0) * PURSUIT
            aim = cmd.waypoint + c.radius * np.array([math.cos(ahead), math.sin(ahead)])
            to_aim = aim - state[:2]
            return cmd.speed, math.atan2(to_aim[1], to_aim[0])
        speed = cmd.speed
        if cmd.slow_down:
            speed = min(speed, max(CREEP, d / APPROACH_TIME))
        heading = math.atan2(rel[1], rel[0])
        if cmd.slow_down and d < max(30.0, float(self.length[k])):
            heading = keep_heading  # close in the bearing swings: hold course, stop straight
        if cmd.noise is not None:
            a = math.exp(-self.dt / cmd.noise.period)
            b = math.sqrt(1.0 - a * a)
            sigma = (cmd.noise.speed_std, math.radians(cmd.noise.heading_std_deg))
            for i in range(2):
                self._noise[k, i] = a * self._noise[k, i] + b * sigma[i] * self._rng.normal()
            fade = min(1.0, d / NOISE_FADE) if cmd.slow_down else 1.0  # arrive precisely
            speed = max(0.0, speed + fade * self._noise[k, 0])
            heading += fade * self._noise[k, 1]
        return speed, heading

def steer(target_speed: float, target_heading: float, speed: float, heading: float,
          speed_step: float, heading_step: float, max_speed: float) -> np.ndarray:
    """The Sailing action whose new targets come closest to (``speed``, ``heading``)."""
    # speed action 0 raises, 2 lowers (clipped to [0, max] as the simulation does)
    options = [min(max(target_speed + (KEEP - a) * speed_step, 0.0), max_speed)
               for a in range(3)]
    a_speed = int(np.argmin([abs(u - speed) for u in options]))
    err = float(wrap_pi(heading - target_heading))
    a_heading = 2 if err > 0.5 * heading_step else (0 if err < -0.5 * heading_step else KEEP)
    return np.array([a_speed, a_heading])


def over_ground(states: np.ndarray) -> np.ndarray:
    """(N, 2) velocity north, east from the hull states' surge, sway and heading (the
    current left out: a script's judgement, not a radar's)."""
    c, s = np.cos(states[:, 2]), np.sin(states[:, 2])
    u, v = states[:, 3], states[:, 4]
    return np.stack([u * c - v * s, u * s + v * c], -1)


def give_way_speed(k: int, states: np.ndarray, velocity: np.ndarray) -> float:
    """The highest speed at which ship ``k`` keeps clear of the ships it must give way to
    (inf when there are none). Overtaking a ship on its track (closest approach under
    ``CLEAR_CPA``, however far ahead), k falls back to ``CLEAR_CPA`` astern of it: its speed
    along k's course plus (distance - CLEAR_CPA) / ``FOLLOW_TIME``. A ship crossing from
    starboard that raises the CPA/TCPA alarm: 0, to let it pass ahead."""
    limit = math.inf
    p = states[:, :2] - states[k, :2]
    dv = velocity - velocity[k]
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    course = course_over_ground(velocity, states[:, 2])
    for j in range(len(states)):
        if j == k:
            continue
        closing = float(dv[j] @ dv[j])
        tcpa = max(0.0, -float(p[j] @ dv[j]) / closing) if closing > 1e-12 else 0.0
        cpa = float(np.hypot(*(p[j] + dv[j] * tcpa)))
        if cpa > CLEAR_CPA:
            continue
        meeting = encounter((states[k, 0], states[k, 1]), float(course[k]), float(speed[k]),
                            (states[j, 0], states[j, 1]), float(course[j]), float(speed[j]))
        if meeting == "overtaking":
            along = float(velocity[j] @ (math.cos(course[k]), math.sin(course[k])))
            gap = float(np.hypot(*p[j])) - CLEAR_CPA
            limit = min(limit, max(0.0, along + gap / FOLLOW_TIME))
        elif meeting == "crossing from starboard" and 0.0 < tcpa <= CLEAR_TCPA:
            limit = 0.0
    return limit
