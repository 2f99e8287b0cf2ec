"""The nodes that follow the simulator: the case orchestrator and the policies.

Each answers the simulator's ``sim/obs`` messages (lockstep: see :mod:`.simulator`): a
``reset`` sets an episode up, a round (``step``) carries a step of every episode in flight
(``run --parallel N``) and gets one answer for all of them. What a node keeps per episode
goes with the episode's ``end`` record.
"""

from __future__ import annotations

import queue
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zenoh

from ..cases.files import parse_case_file
from ..cases.follower import WaypointFollower
from ..cases.model import CaseFile
from ..cases.orchestrator import Command, Orchestrator
from ..cases.plan import ShipPlan, realise
from ..config import Config
from ..cosim.scenario import Scenario
from ..cosim.world import load_harbour
from ..policies import Pilot, check_policy, make_pilot
from .codec import BadMessage, decode, encode
from .session import POLICY_NAMES, BusError, NodeSession, act_key, alive_key


class Follower:
    """A node's view of the run: messages from the simulator, handled in zenoh's thread
    (a hand-over to the main thread costs more than the work, and lockstep messages never
    pile up); the main thread waits for the end."""

    def __init__(self, config: Config, run_id: str, node: str, listen: list[str],
                 connect: list[str]) -> None:
        self.config, self.run_id = config, run_id
        self.harbour = load_harbour(config.world.map)
        self._case_file = None  # ((path, text), CaseFile) of the last episode's case
        self.bus = NodeSession(run_id, node, listen, connect)
        self.inbox: queue.Queue = queue.Queue()  # shutdown and failures only
        self.episodes: dict[int, object] = {}  # per episode in flight: the node's state
        self._lock = threading.Lock()
        s = self.bus.session
        self._subs = [s.declare_subscriber(self.bus.keys["obs"], self._on_message),
                      s.declare_subscriber(self.bus.keys["episode"], self._on_message),
                      s.liveliness().declare_subscriber(alive_key(run_id, "sim"),
                                                        self._on_sim_alive, history=True)]
        self.sim_seen = False

    def _on_message(self, sample: zenoh.Sample) -> None:
        try:
            header, arrays = decode(sample.payload.to_bytes())
        except BadMessage:
            return
        if header.get("run") != self.run_id:
            return
        kind = header.get("kind")
        if kind in ("shutdown", "sim_lost"):
            self.inbox.put((header, arrays))
            return
        with self._lock:
            try:
                if kind == "hello":
                    self._pub.put(encode({"run": self.run_id, "kind": "hello",
                                          "name": self.bus.node, "episode": 0, "step": 0}))
                elif kind == "end":
                    self.episodes.pop(header.get("episode"), None)
                elif kind == "reset":
                    self.reset(header, arrays)
                elif kind == "step":
                    self.answer(header, arrays)
            except Exception as e:  # noqa: BLE001 - reported, then the node stops
                self.inbox.put(({"kind": "failed", "error": f"{type(e).__name__}: {e}"}, {}))

    def _on_sim_alive(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.sim_seen = True
        elif self.sim_seen:
            self.inbox.put(({"kind": "sim_lost"}, {}))

    def serve(self, idle_timeout: float = 600.0) -> int:
        self.bus.announce()
        try:
            while True:
                try:
                    header, _ = self.inbox.get(timeout=idle_timeout)
                except queue.Empty:
                    return 0
                kind = header.get("kind")
                if kind in ("shutdown", "sim_lost"):
                    return 0
                if kind == "failed":
                    print(f"error: {self.bus.node}: {header['error']}", file=sys.stderr)
                    return 1
        finally:
            self.bus.close()

    def reset(self, header: dict, arrays: dict) -> None:
        """A new episode (the message carries its case and seed)."""
        raise NotImplementedError

    def answer(self, header: dict, arrays: dict) -> None:
        """One answer to a round: row i of each array is episode ``episodes[i]``."""
        raise NotImplementedError

    def in_round(self, header: dict) -> list[tuple[int, int, object]]:
        """(row, episode, state) of the round's episodes this node has set up."""
        return [(i, ep, self.episodes[ep]) for i, ep in enumerate(header["episodes"])
                if ep in self.episodes]

    def case_episode(self, header: dict) -> tuple[CaseFile, Scenario, list[ShipPlan]]:
        # the simulator's own case text: a case given as a path need not exist here
        key = (header["case_file"], header["case_text"])
        if self._case_file is None or self._case_file[0] != key:
            self._case_file = key, parse_case_file(header["case_text"],
                                                   Path(header["case_file"]), self.harbour)
        case_file = self._case_file[1]
        scenario, plans = realise(case_file, np.random.default_rng([header["seed"], 1]))
        return case_file, scenario, plans


@dataclass
class CaseBoard:
    """What the orchestrator writes for the simulation, as :class:`.HarbourSim` has it."""

    ids: list[str]
    goals: np.ndarray
    case_done: np.ndarray
    sail_on: np.ndarray
    length: np.ndarray


@dataclass
class ExecutionView:
    """What the orchestrator reads of the execution: the published time and states; the
    mooring it sets goes back to the simulator."""

    time: float
    states: np.ndarray
    mooring: np.ndarray


@dataclass
class _Orchestrated:
    board: CaseBoard
    orchestrator: Orchestrator
    sent_commands: dict | None = None
    sent_arrays: dict[str, np.ndarray] = field(default_factory=dict)


class OrchestratorNode(Follower):
    """Runs the real :class:`.Orchestrator` on the states the simulator publishes; its
    arrays and commands go out only when they changed (the simulator keeps the last)."""

    def __init__(self, config: Config, run_id: str, listen: list[str],
                 connect: list[str]) -> None:
        super().__init__(config, run_id, "orchestrator", listen, connect)
        self._pub = self.bus.publisher(self.bus.keys["events"])

    def reset(self, header: dict, arrays: dict) -> None:
        _, scenario, plans = self.case_episode(header)
        n = len(scenario.ships)
        board = CaseBoard([s.id for s in scenario.ships],
                          np.array([s.goal for s in scenario.ships]), np.zeros(n, bool),
                          np.zeros(n, bool), np.array([s.vessel.length for s in scenario.ships]))
        state = _Orchestrated(board, Orchestrator(board))
        state.orchestrator.start(plans)
        self.episodes[header["episode"]] = state
        view = ExecutionView(header["time"], arrays["states"], np.zeros(n))
        state.orchestrator.on_reset(view)
        update, now = self._update(state, view, reset=True)
        self._pub.put(encode({"run": self.run_id, "kind": "reset", "episode": header["episode"],
                              "step": 0, **update}, now))

    def answer(self, header: dict, arrays: dict) -> None:
        updates, changed, stacked = [], [], []
        answered = self.in_round(header)
        for i, ep, state in answered:
            view = ExecutionView(header["time"][i], arrays["states"][i],
                                 np.zeros(len(state.board.ids)))
            state.orchestrator.before_step(view)
            update, now = self._update(state, view)
            updates.append(update)
            if now:
                changed.append(ep)
                stacked.append(now)
        out = {k: np.stack([c[k] for c in stacked]) for k in stacked[0]} if stacked else {}
        self._pub.put(encode({"run": self.run_id, "kind": "update", "round": header["round"],
                              "episodes": [ep for _, ep, _ in answered],
                              "updates": updates, "changed": changed}, out))

    @staticmethod
    def _update(state: _Orchestrated, view: ExecutionView, reset: bool = False
                ) -> tuple[dict, dict[str, np.ndarray]]:
        """One episode's update: its events, and its commands and arrays if they changed."""
        orch, b = state.orchestrator, state.board
        update: dict = {"events": orch.drain()}
        commands = {str(k): c.as_dict() for k, c in orch.commands.items()}
        if reset or commands != state.sent_commands:
            update["commands"] = state.sent_commands = commands
        now = {"goals": b.goals, "case_done": b.case_done, "sail_on": b.sail_on,
               "mooring": view.mooring}
        if reset or any(not np.array_equal(v, state.sent_arrays[k]) for k, v in now.items()):
            state.sent_arrays = {k: v.copy() for k, v in now.items()}
            return update, state.sent_arrays
        return update, {}


@dataclass
class _Piloted:
    pilot: Pilot
    follower: WaypointFollower
    scripted: np.ndarray
    commands: dict[int, Command] = field(default_factory=dict)


class PolicyNode(Follower):
    """``own``: the autonomous ship's policy; ``neighbours``: the scripted follower for every
    ship the case orchestrator drives (its commands come with the observations, when they
    change); ``all``: both in one process, one answer per step (the default: fewest hops)."""

    def __init__(self, config: Config, run_id: str, name: str, policy: str, listen: list[str],
                 connect: list[str]) -> None:
        if name not in POLICY_NAMES:
            raise BusError(f"unknown policy node '{name}'; use one of {', '.join(POLICY_NAMES)}")
        super().__init__(config, run_id, f"policy_{name}", listen, connect)
        self.name, self.policy = name, check_policy(policy, config)
        self._pub = self.bus.publisher(act_key(run_id, name))

    def reset(self, header: dict, arrays: dict) -> None:
        case_file, scenario, plans = self.case_episode(header)
        follower = WaypointFollower([s.vessel for s in scenario.ships],
                                    self.config.simulation.decision_period)
        follower.reset(header["seed"])
        self.episodes[header["episode"]] = _Piloted(
            make_pilot(self.policy, case_file.harbour, scenario,
                       case_file.own.vessel.service_speed, self.config),
            follower, np.array([scenario.ids.index(p.ship) for p in plans], int))

    def answer(self, header: dict, arrays: dict) -> None:
        changed = header.get("commands", {})
        episodes, ships, actions = [], [], []
        answered = self.in_round(header)
        for i, ep, state in answered:
            if str(ep) in changed:
                state.commands = {int(k): Command.from_dict(c)
                                  for k, c in changed[str(ep)].items()}
            states, targets = arrays["states"][i], arrays["targets"][i]
            if self.name in ("own", "all"):
                ships.append(np.zeros(1, int))
                actions.append(state.pilot.act(arrays["obs"][i], states, targets)[None, :])
                episodes.append(np.full(1, ep))
            if self.name in ("neighbours", "all") and len(state.scripted):
                ships.append(state.scripted)
                actions.append(state.follower(states, targets, state.commands)[state.scripted])
                episodes.append(np.full(len(state.scripted), ep))
        self._pub.put(encode({"run": self.run_id, "kind": "act", "name": self.name,
                              "round": header["round"],
                              "episodes": [ep for _, ep, _ in answered]},
                             {"episodes": _rows(episodes, ()), "ships": _rows(ships, ()),
                              "actions": _rows(actions, (2,))}))


def _rows(parts: list[np.ndarray], row: tuple[int, ...]) -> np.ndarray:
    """The parts one under the other as int64; none: an empty array of rows ``row``."""
    return np.concatenate(parts).astype(np.int64) if parts else np.zeros((0, *row), np.int64)
