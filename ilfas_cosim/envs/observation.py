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
| helm | 1 | with ``[simulation] helm_hold``: the last heading order's side (+1 starboard) |
| | | times the share of the hold still to run: orders the other way wait for 0 |
| course | 1 | with ``[simulation] course_orders``: the course Sailing names, off the track, |
| | | in rad / pi; the :class:`.Helmsman` writes it, the simulator leaves it 0 |

The optional blocks come last, in this order (:data:`OPTIONAL_BLOCKS`), so weights trained
without one can be widened to it (:func:`.checkpoint.load_widened`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..cosim.duties import FEATURES as DUTY_FEATURES
from ..cosim.geometry import TRACK_FEATURES

if TYPE_CHECKING:
    from ..config import Config

OWN_FEATURES = 10
ENV_FEATURES = 9
GOAL_FEATURES = 3
ENV_SLICE = slice(OWN_FEATURES, OWN_FEATURES + ENV_FEATURES)
GOAL_SLICE = slice(ENV_SLICE.stop, ENV_SLICE.stop + GOAL_FEATURES)
TRACKS_START = GOAL_SLICE.stop


HELM_FEATURES = 1
COURSE_FEATURES = 1
# the blocks a layout names only when they are on, in the order they follow the LiDAR
OPTIONAL_BLOCKS = ("duties", "helm_hold", "course_orders")


def _blocks(config: Config) -> dict:
    """The optional blocks ``config`` turns on, as a checkpoint's layout names them."""
    blocks: dict = {}
    if config.sensors.duties:
        blocks["duties"] = True
    if config.simulation.helm_hold > 0:
        blocks["helm_hold"] = float(config.simulation.helm_hold)
    if config.simulation.course_orders:
        blocks["course_orders"] = True
    return blocks


def obs_size(config: Config) -> int:
    """Features of one ship's observation under ``config``'s ``[sensors]`` and helm hold."""
    sensors = config.sensors
    optional = block_widths({"tracked_ships": sensors.tracked_ships, **_blocks(config)})
    return (TRACKS_START + TRACK_FEATURES * sensors.tracked_ships + sensors.lidar_rays
            + sum(optional.values()))


def block_widths(layout: dict) -> dict[str, int]:
    """Features of each optional block a checkpoint ``layout`` names, in observation order."""
    widths = {"duties": DUTY_FEATURES * int(layout.get("tracked_ships", 0)),
              "helm_hold": HELM_FEATURES, "course_orders": COURSE_FEATURES}
    return {b: widths[b] for b in OPTIONAL_BLOCKS if layout.get(b)}


def course_column(config: Config) -> int | None:
    """The observation's ``course_orders`` feature (the last one), None when off."""
    return obs_size(config) - COURSE_FEATURES if config.simulation.course_orders else None


def layout(config: Config) -> dict:
    """What a Sailing checkpoint must match: the observation's size and its variable blocks,
    and the decision period (a policy acts at the pace it was trained at), and the helm's
    hold (its orders are obeyed by that rule)."""
    s = config.sensors
    out = {"obs_size": obs_size(config), "lidar_rays": s.lidar_rays,
           "tracked_ships": s.tracked_ships,
           "decision_period": float(config.simulation.decision_period)}
    # optional blocks are absent when off: checkpoints from before them keep their layout
    return {**out, **_blocks(config)}
