"""The simulator's end of the bus: the mailbox its answers land in, the link that
publishes rounds and resets and files the answers, and the orchestrator's stand-in that
applies them (the lockstep: :mod:`.simulator`)."""

from __future__ import annotations

import threading
import time

import numpy as np
import zenoh

from ..cases.model import CaseFile
from ..cases.orchestrator import Command
from ..cases.plan import ShipPlan
from ..cosim.execution import Execution, Manipulator
from ..envs.harbour import HarbourSim
from ..episodes import AgentLost
from .codec import BadMessage, decode, encode
from .session import BusError, NodeSession


class Mailbox:
    """Answers filled by zenoh callbacks, keyed by (kind, name, episode, round): a reset's
    answer by its episode (round 0), a round's by its round (episode -1)."""

    def __init__(self) -> None:
        self._items: dict[tuple, tuple[dict, dict]] = {}
        self._cond = threading.Condition()
        self.lost: set[str] = set()
        self.alive: set[str] = set()

    def put(self, key: tuple, item: tuple[dict, dict]) -> None:
        with self._cond:
            self._items[key] = item
            self._cond.notify_all()

    def liveliness(self, node: str, present: bool) -> None:
        with self._cond:
            if present:
                self.alive.add(node)
                self.lost.discard(node)
            elif node in self.alive:
                self.alive.discard(node)
                self.lost.add(node)
            self._cond.notify_all()

    def wait_alive(self, nodes: tuple[str, ...], timeout: float) -> None:
        deadline = time.monotonic() + timeout
        with self._cond:
            while not set(nodes) <= self.alive:
                left = deadline - time.monotonic()
                if left <= 0:
                    missing = sorted(set(nodes) - self.alive)
                    raise BusError(f"node(s) {', '.join(missing)} did not join the bus within "
                                   f"{timeout:g} s")
                self._cond.wait(left)

    def take(self, key: tuple, node: str, timeout: float) -> tuple[dict, dict]:
        """The answer for ``key`` from ``node``; AgentLost if the node goes or is silent."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while key not in self._items:
                if node in self.lost:
                    raise AgentLost(_lost(node), f"{node} left the bus")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AgentLost(_lost(node), f"{node} did not answer within {timeout:g} s")
                self._cond.wait(left)
            return self._items.pop(key)

    def drop(self, episode: int) -> None:
        """Forget an ended episode's reset answers (a late one is dropped on arrival; round
        answers are taken by their round)."""
        with self._cond:
            for k in [k for k in self._items if k[2] == episode]:
                del self._items[k]


def _lost(node: str) -> str:
    return "orchestrator_lost" if node == "orchestrator" else "policy_lost"


class SimLink:
    """The simulator's bus connection, shared by its slots: publishes the rounds and the
    resets, and files the answers, dropping what answers no round or episode in flight."""

    def __init__(self, bus: NodeSession, case_file: CaseFile, n_ships: int,
                 timeout: float) -> None:
        self.bus, self.case_file, self.n_ships = bus, case_file, n_ships
        self.timeout = timeout
        self.box = Mailbox()
        self.dropped = 0  # answers dropped: undecodable, foreign, stale or out of range
        self.in_flight: set[int] = set()  # the episodes sailing: their resets' answers are let in
        self.round = -1  # the last round published
        self._rounds: dict[int, tuple[list[int], float]] = {}  # awaited: episodes, sent at
        self._staged: dict[int, tuple[RemoteOrchestrator, int, np.ndarray]] = {}  # by episode
        self.answers: dict[int, tuple[np.ndarray, tuple[dict, dict]]] = {}  # per episode
        self._obs = bus.publisher(bus.keys["obs"])
        self._episode_pub = bus.publisher(bus.keys["episode"])
        s = bus.session
        self._subs = [s.declare_subscriber(bus.keys["act"], self._on_answer),
                      s.declare_subscriber(bus.keys["events"], self._on_answer),
                      s.liveliness().declare_subscriber(bus.keys["alive"], self._on_alive,
                                                        history=True)]

    # -- answers, in zenoh's threads ---------------------------------------------------------
    def _on_answer(self, sample: zenoh.Sample) -> None:
        """File an answer; one that does not decode, belongs to another run, answers no
        round or episode in flight, leaves out an episode of its round, or names a ship or
        order that does not exist is dropped and counted."""
        try:
            header, arrays = decode(sample.payload.to_bytes())
            kind = str(header["kind"])
            if kind in ("act", "update"):
                key = (kind, str(header.get("name", "")), -1, int(header["round"]))
                awaited = self._rounds.get(key[3])
                fresh = awaited is not None and header["episodes"] == awaited[0]
            else:
                key = (kind, str(header.get("name", "")), int(header["episode"]),
                       int(header["step"]))
                fresh = kind == "hello" or (kind == "reset" and key[2] in self.in_flight)
        except (BadMessage, KeyError, TypeError, ValueError):
            self.dropped += 1
            return
        if header.get("run") != self.bus.run_id or not fresh:
            self.dropped += 1  # foreign or stale
            return
        if kind == "act" and not self._fits(arrays, header["episodes"]):
            self.dropped += 1
            return
        self.box.put(key, (header, arrays))

    def _fits(self, arrays: dict, round_episodes: list[int]) -> bool:
        """Actions for ships of the round's episodes, one (speed, heading) order of 0-2
        each, no ship twice."""
        rows = [arrays.get(k) for k in ("episodes", "ships", "actions")]
        if not all(isinstance(a, np.ndarray) and a.dtype.kind in "iu" for a in rows):
            return False
        episodes, ships, actions = rows
        if ships.ndim != 1 or episodes.shape != ships.shape or actions.shape != (len(ships), 2):
            return False
        if not len(ships):  # a policy node with no ship to drive in these episodes
            return True
        pairs = set(zip(episodes.tolist(), ships.tolist()))
        return bool(ships.min() >= 0 and ships.max() < self.n_ships
                    and len(pairs) == len(ships) and set(episodes.tolist())
                    <= set(round_episodes)
                    and actions.min() >= 0 and actions.max() <= 2)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        self.box.liveliness(str(sample.key_expr).rsplit("/", 1)[-1],
                            sample.kind == zenoh.SampleKind.PUT)

    # -- the simulator's side ------------------------------------------------------------------
    def handshake(self, nodes: tuple[str, ...], timeout: float) -> None:
        """Say hello until every node has answered: a liveliness token can arrive before the
        node's subscriptions have reached us, and a message sent then would be lost."""
        deadline = time.monotonic() + timeout
        waiting = set(nodes)
        while waiting:
            if time.monotonic() > deadline:
                raise BusError(f"node(s) {', '.join(sorted(waiting))} joined the bus but did "
                               f"not answer within {timeout:g} s")
            self.episode_record({"kind": "hello"})
            for node in list(waiting):
                try:
                    self.box.take(("hello", node, 0, 0), node, 0.1)
                    waiting.discard(node)
                except AgentLost:
                    if node in self.box.lost:
                        raise BusError(f"node {node} left the bus while joining") from None

    def episode_record(self, record: dict) -> None:
        self._episode_pub.put(encode({"run": self.bus.run_id, **record}))

    def publish_reset(self, orchestrator: RemoteOrchestrator, execution: Execution) -> None:
        """An episode's reset, self-contained: the nodes set the episode up from it alone.
        It carries the case's text, not its name: a case given as a path is not in the
        nodes' cases folder."""
        cf = self.case_file
        self._obs.put(encode(
            {"run": self.bus.run_id, "kind": "reset", "episode": orchestrator.episode,
             "step": 0, "time": execution.time, "case": cf.name, "seed": orchestrator.seed,
             "case_file": str(cf.source), "case_text": cf.text},
            {"states": execution.states, "targets": execution.targets,
             "active": orchestrator.sim.active}))

    def stage(self, orchestrator: RemoteOrchestrator, step: int, obs: np.ndarray) -> None:
        """A slot's step, for its group's next round."""
        self._staged[orchestrator.episode] = (orchestrator, step, obs)

    def publish_round(self, episodes: list[int]) -> int:
        """One ``sim/obs`` message with the staged steps of ``episodes``, stacked in that
        order; returns the round's number."""
        staged = [self._staged.pop(ep) for ep in episodes]
        self.round += 1
        executions = [o.sim.execution for o, _, _ in staged]
        header = {"run": self.bus.run_id, "kind": "step", "round": self.round,
                  "episodes": episodes, "steps": [k for _, k, _ in staged],
                  "time": [ex.time for ex in executions]}
        changed = {str(o.episode): o.changed_commands for o, _, _ in staged
                   if o.changed_commands is not None}
        if changed:
            header["commands"] = changed
        for o, _, _ in staged:
            o.changed_commands = None
        self._rounds[self.round] = (episodes, time.monotonic())  # before any answer can come
        self._obs.put(encode(header, {
            "states": np.stack([ex.states for ex in executions]),
            "targets": np.stack([ex.targets for ex in executions]),
            "active": np.stack([o.sim.active for o, _, _ in staged]),
            "obs": np.stack([obs for _, _, obs in staged])}))
        return self.round

    def collect_round(self, r: int, policies: list[str]) -> None:
        """Every node's answer to round ``r``, filed per episode in :attr:`answers`;
        AgentLost when a node goes or stays silent past the timeout."""
        episodes, asked = self._rounds[r]
        left = lambda: max(0.0, self.timeout - (time.monotonic() - asked))  # noqa: E731
        try:
            acts = [self.box.take(("act", name, -1, r), f"policy_{name}", left())[1]
                    for name in policies]
            header, arrays = self.box.take(("update", "", -1, r), "orchestrator", left())
        finally:
            del self._rounds[r]
        # one pass per answer (every episode in it is the round's: :meth:`_fits`); ships no
        # policy drives keep their orders (1, 1)
        row = {ep: i for i, ep in enumerate(episodes)}
        actions = np.ones((len(episodes), self.n_ships, 2), int)
        for a in acts:
            actions[[row[ep] for ep in a["episodes"].tolist()], a["ships"]] = a["actions"]
        at = {ep: i for i, ep in enumerate(header["changed"])}
        for i, (ep, update) in enumerate(zip(episodes, header["updates"])):
            mine = {} if ep not in at else {
                k: arrays[k][at[ep]] for k in ("goals", "case_done", "sail_on", "mooring")}
            self.answers[ep] = (actions[i], (update, mine))


class RemoteOrchestrator(Manipulator):
    """The simulator's end of the orchestrator node, one per slot: applies the node's
    updates exactly where the in-process orchestrator would act. A step's update is handed
    over with the actions (``hold``); the reset's is fetched by :meth:`after_reset`, which
    the case's traffic calls once the simulation has reset. No hook of the execution
    touches the bus."""

    def __init__(self, sim: HarbourSim, link: SimLink) -> None:
        self.sim, self.link = sim, link
        self.episode, self.seed = 0, 0
        self.commands: dict[int, Command] = {}
        self.changed_commands: dict | None = None  # for the policies, with the next step
        self._arrays: dict[str, np.ndarray] = {}  # the last arrays sent: they hold till new
        self._update: tuple[dict, dict] | None = None
        self._events: list[dict] = []
        self._scripted: list[int] = []

    @property
    def scripted(self) -> np.ndarray:
        return np.array(self._scripted, int)

    def start(self, plans: list[ShipPlan]) -> None:
        self._scripted = [self.sim.ids.index(p.ship) for p in plans]

    def drain(self) -> list[dict]:
        out, self._events = self._events, []
        return out

    def hold(self, update: tuple[dict, dict]) -> None:
        """The update for the coming decision, applied by :meth:`before_step`."""
        self._update = update

    def on_reset(self, execution: Execution) -> None:
        self.commands, self.changed_commands, self._arrays = {}, None, {}

    def after_reset(self, execution: Execution) -> None:
        """The exchange of an episode's start, once the simulation has reset and before
        its first observation: the reset out, the orchestrator node's first update in. Its
        case ends are not applied: the simulation's reset clears them after the in-process
        orchestrator's, so they hold from the first step's update on."""
        self.link.publish_reset(self, execution)
        header, arrays = self.link.box.take(("reset", "", self.episode, 0), "orchestrator",
                                            self.link.timeout)
        case_done, sail_on = self.sim.case_done.copy(), self.sim.sail_on.copy()
        self._apply((header, arrays), execution)
        self.sim.case_done[:], self.sim.sail_on[:] = case_done, sail_on

    def before_step(self, execution: Execution) -> None:
        update, self._update = self._update, None
        if update is None:
            raise RuntimeError("a step without the orchestrator's update")  # a bug, not input
        self._apply(update, execution)

    def _apply(self, update: tuple[dict, dict], execution: Execution) -> None:
        header, arrays = update
        if arrays:
            self._arrays = arrays
        a, sim = self._arrays, self.sim
        sim.goals[:] = a["goals"]
        sim.case_done[:] = a["case_done"]
        sim.sail_on[:] = a["sail_on"]
        execution.mooring[:] = a["mooring"]
        if "commands" in header:
            self.changed_commands = header["commands"]
            self.commands = {int(k): Command.from_dict(c) for k, c in header["commands"].items()}
        self._events += header["events"]
