"""The autonomous ship's Sailing policies.

- ``learned`` (the default): the Sailing weights shipped in the package
  (``ilfas_cosim/data/sailing.pt``, trained with ``ilfas-cosim train``; how, and what they
  score, is in ``sailing.json`` beside them). The Mission layer plans the route and the
  network steers along it (:class:`LearnedPilot`).
- a checkpoint path (``runs/<name>/sailing.pt``): other learned weights, the same way.
- ``scripted`` (:class:`ScriptedPilot`), the named scripted fallback: the autonomous ship
  sails its mission the way the harbour's rules say, without looking at traffic. Out of the
  harbour it takes the outbound lane and into it the inbound one, along the lane's
  centreline, then heads for its goal.
- ``colreg`` (:class:`.ColregPilot`), the named scripted fallback that keeps clear of
  traffic by the collision regulations: the Mission layer's route, with a watch on every
  other ship and the give-way or stand-on duty of each encounter.
- ``keep``: never changes speed or heading (a baseline).

A pilot maps the Sailing observations of every ship and the simulator's state to the own
ship's action (:func:`make_pilot`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from .cases.follower import APPROACH_TIME, steer
from .colreg_pilot import ColregPilot
from .config import Config
from .cosim.orders import KEEP
from .cosim.scenario import Scenario, ShipSpec
from .cosim.world import Harbour
from .envs.helmsman import helmsman_for
from .envs.wrappers import MissionGoal
from .errors import ConfigError
from .fmi.presets import Vessel

if TYPE_CHECKING:
    from .models.networks import SailingNet

POLICIES = ("learned", "scripted", "colreg", "keep")
SHIPPED = Path(__file__).parent / "data" / "sailing.pt"  # the default Sailing weights


def lane_route(harbour: Harbour, start: np.ndarray, goal: np.ndarray) -> list[np.ndarray]:
    """Waypoints from ``start`` to ``goal`` through the correct channel lane when the way
    leaves or enters the harbour (crosses the lane's inner end), else just the goal."""
    for lane in harbour.of_kind("channel_lane"):
        v = lane.vertices
        n0, n1 = v[:, 0].min(), v[:, 0].max()
        e_mid = 0.5 * (v[:, 1].min() + v[:, 1].max())
        southward = math.cos(math.radians(float(lane.properties.get("heading_deg", 0)))) < 0
        if southward and start[0] > n1 and goal[0] < n1:  # leaving the harbour
            exit_n = max(n0, goal[0])  # down the lane as far as the goal lies south
            return [np.array([n1 + 150.0, e_mid]), np.array([n1, e_mid]),
                    np.array([exit_n, e_mid]), goal]
        if not southward and start[0] < n1 and goal[0] > n1:  # entering it
            entry_n = max(n0, min(start[0], n1))
            return [np.array([entry_n, e_mid]), np.array([n1, e_mid]),
                    np.array([n1 + 150.0, e_mid]), goal]
    return [goal]


class ScriptedPilot:
    """Drives ship ``index`` along :func:`lane_route` of its mission at ``speed``."""

    def __init__(self, harbour: Harbour, index: int, start: tuple[float, float, float],
                 goal: np.ndarray, vessel: Vessel, speed: float | None = None) -> None:
        self.index = index
        self.route = lane_route(harbour, np.asarray(start[:2], float), np.asarray(goal, float))
        self.vessel = vessel
        self.speed = vessel.service_speed if speed is None else speed
        self.leg = 0

    def reset(self) -> None:
        self.leg = 0

    def act(self, states: np.ndarray, targets: np.ndarray) -> np.ndarray:
        k, v = self.index, self.vessel
        p = states[k, :2]
        reach = max(30.0, 1.5 * v.length)
        while self.leg < len(self.route) - 1 and np.hypot(*(self.route[self.leg] - p)) < reach:
            self.leg += 1
        wp = self.route[self.leg]
        rel = wp - p
        heading = math.atan2(rel[1], rel[0])
        speed = self.speed
        if self.leg == 0 and len(self.route) > 1:  # leaving the berth: ease out
            speed = min(speed, max(1.0, 0.5 * speed))
        if self.leg == len(self.route) - 1:
            speed = min(speed, max(0.5, np.hypot(*rel) / APPROACH_TIME))
        return steer(float(targets[k, 0]), float(targets[k, 1]), speed, heading,
                     v.speed_step, v.heading_step, v.max_speed)


class KeepPilot:
    """Never changes speed or heading."""

    def act(self, obs: np.ndarray, states: np.ndarray, targets: np.ndarray) -> np.ndarray:
        return np.array([KEEP, KEEP])


class _Scripted:
    def __init__(self, pilot: ScriptedPilot) -> None:
        self.pilot = pilot

    def act(self, obs: np.ndarray, states: np.ndarray, targets: np.ndarray) -> np.ndarray:
        return self.pilot.act(states, targets)


_NETS: dict = {}  # checkpoint file -> SailingNet: pilots are made per episode


def _sailing_net(path: str, config: Config) -> SailingNet:
    from .models import checkpoint
    from .models.networks import SailingNet

    key = str(path)
    if key not in _NETS:
        data = checkpoint.load(path, checkpoint.layout(config))
        try:
            net = SailingNet(data["layout"]["obs_size"], int(data["hidden"]))
            net.load_state_dict(data["model"])
        except (KeyError, TypeError, ValueError, RuntimeError) as e:
            missing = f"no '{e.args[0]}'" if isinstance(e, KeyError) else "weights that do " \
                "not fit its network"
            raise checkpoint.CheckpointError(
                f"checkpoint {path} has {missing}; it was not written whole by 'ilfas-cosim "
                "train': retrain or give another file") from None
        _NETS[key] = net.eval()
    return _NETS[key]


class LearnedPilot:
    """The trained Sailing network on the Mission layer's route (greedy actions): the
    observation it is given goes through the same :class:`.MissionGoal` as in training."""

    def __init__(self, path: str, harbour: Harbour, own: ShipSpec, config: Config) -> None:
        import torch

        self.net = _sailing_net(path, config)
        self._torch = torch
        self.goal = MissionGoal()
        self.goal.begin(harbour, 0, own, np.asarray(own.start[:2], float))
        # weights trained with course orders name a course; their helmsman steers for it
        self.helmsman = helmsman_for(config, np.array([own.vessel.heading_step]))

    def act(self, obs: np.ndarray, states: np.ndarray, targets: np.ndarray) -> np.ndarray:
        self.goal.advance(0, states)
        o = np.array(obs[:1], np.float32)
        self.goal.rewrite(0, o[0], states, targets[:, 1])
        if self.helmsman is not None:
            self.helmsman.observe(o)
        with self._torch.no_grad():
            action, *_ = self.net.act(self._torch.as_tensor(o), greedy=True)
        action = action.numpy().astype(int)
        if self.helmsman is not None:
            action = self.helmsman.orders(action, o)
        return action[0]


def check_policy(name: str, config: Config | None = None) -> str:
    """``name`` if it is a named policy, or the path of the usable checkpoint it names for
    ``config`` (``learned``: the shipped weights)."""
    if name == "learned":
        if not SHIPPED.is_file():
            raise ConfigError(f"the shipped Sailing weights {SHIPPED} are missing; reinstall "
                              "ilfas-cosim, give --policy PATH from 'ilfas-cosim train', or "
                              "--policy scripted")
        name = str(SHIPPED)
    elif name in POLICIES:
        return name
    if name.endswith(".pt") or Path(name).exists():
        from .models import checkpoint

        if config is not None:  # the network built once now: a bad file fails before a run
            _sailing_net(name, config)
        else:
            checkpoint.load(name)
        return name
    raise ConfigError(f"unknown policy '{name}'; use {', '.join(POLICIES)} or a Sailing "
                      "checkpoint (.pt) written by 'ilfas-cosim train'")


class Pilot(Protocol):
    """The own ship's pilot for one episode: a decision's (speed, heading) order."""

    def act(self, obs: np.ndarray, states: np.ndarray, targets: np.ndarray) -> np.ndarray: ...


def make_pilot(policy: str, harbour: Harbour, scenario: Scenario, service_speed: float,
               config: Config) -> Pilot:
    """The own ship's pilot for one episode of ``scenario``; ``policy`` is what
    :func:`check_policy` returned (a named fallback or a checkpoint path)."""
    own = scenario.ships[0]
    if policy == "scripted":
        return _Scripted(ScriptedPilot(harbour, 0, own.start, own.goal, own.vessel,
                                       service_speed))
    if policy == "colreg":
        return ColregPilot(harbour, scenario, service_speed, config.colreg)
    if policy == "keep":
        return KeepPilot()
    return LearnedPilot(policy, harbour, own, config)


def keep_actions(n: int) -> np.ndarray:
    return np.full((n, 2), KEEP, int)
