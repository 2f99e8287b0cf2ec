"""The Sailing observation's layout (paper Formula 1): the one place it is written out.

The simulator fills it (:meth:`.HarbourSim.observe`), the Mission layer's goal rewrite
overwrites its goal block (:class:`.MissionGoal`), checkpoints record it (:func:`layout`) and
refuse weights trained on another. Blocks, in order:

| block | features | what |
| --- | ---: | --- |
| own | 10 | N, E / 1000; u, v, 10 r; sin/cos heading; target speed, its heading off the bow |
| environment | 9 | current N/E, wind speed, sin/cos wind_from, Hs, Tp / 10, sin/cos wave_from |
| goal | 3 | distance to go / 1000, sin, cos of its bearing off the target heading |
| tracks | 7 k | per tracked ship, nearest first: body x, y, vx, vy, CPA, TCPA, present |
| LiDAR | rays | ranges / max range, from the bow clockwise |
| duties | 2 k | with ``[sensors] duties``: per tracked ship, in the tracks' order, the |
| | | give-way and the stand-on duty held toward it (:class:`.DutyWatch`) |
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..cosim.duties import FEATURES as DUTY_FEATURES
from ..cosim.geometry import TRACK_FEATURES

if TYPE_CHECKING:
    from ..config import Config, SensorsConfig

OWN_FEATURES = 10
ENV_FEATURES = 9
GOAL_FEATURES = 3
ENV_SLICE = slice(OWN_FEATURES, OWN_FEATURES + ENV_FEATURES)
GOAL_SLICE = slice(ENV_SLICE.stop, ENV_SLICE.stop + GOAL_FEATURES)
TRACKS_START = GOAL_SLICE.stop


def obs_size(sensors: SensorsConfig) -> int:
    """Features of one ship's observation under ``[sensors]``."""
    duties = DUTY_FEATURES * sensors.tracked_ships if sensors.duties else 0
    return TRACKS_START + TRACK_FEATURES * sensors.tracked_ships + sensors.lidar_rays + duties


def layout(config: Config) -> dict:
    """What a Sailing checkpoint must match: the observation's size and its variable blocks,
    and the decision period (a policy acts at the pace it was trained at)."""
    s = config.sensors
    out = {"obs_size": obs_size(s), "lidar_rays": s.lidar_rays,
           "tracked_ships": s.tracked_ships,
           "decision_period": float(config.simulation.decision_period)}
    if s.duties:  # absent when off: checkpoints from before the block keep their layout
        out["duties"] = True
    return out
