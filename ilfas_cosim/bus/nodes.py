"""The nodes of a run: simulator, case orchestrator and policies, each its own process.

Lockstep (keys in docs/design.md, prefix ``ilfas/<run_id>/``). At an episode's reset the
simulator publishes a ``reset`` message on ``sim/obs`` with the case, the seed and the
initial states: every node sets the episode up from it alone (zenoh keeps no order between
two publishers, so nothing may depend on the ``episode`` record arriving first), and the
orchestrator answers with its first update. Then per decision step k:

1. the simulator publishes ``sim/obs``: every ship's observation, state and targets, the
   orchestrator's commands of step k-1, and the step index;
2. in parallel, the orchestrator answers on ``case/events`` with its update for step k
   (sub-goals, case ends, mooring, commands, case events), and every policy answers on
   ``policy/<name>/act`` with the actions of its ships;
3. the simulator waits for all of them, applies the update (as a manipulator would in this
   process), steps, records, and publishes step k + 1.

This is exactly the in-process order, so a recording re-simulates bit for bit in one process.
Messages carry run, episode and step; anything else (stale, foreign, malformed) is dropped.
Every node holds a liveliness token ``alive/<node>``; the simulator ends an episode with
``policy_lost`` or ``orchestrator_lost`` when a token goes or no answer comes in time.
"""

from __future__ import annotations

import json
import queue
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace
from typing import TextIO

import numpy as np
import zenoh

from ..cases.model import CaseFile, load_case_file, parse_case_file
from ..cases.orchestrator import Command, Orchestrator
from ..cases.plan import ShipPlan, realise
from ..config import Config
from ..cosim.execution import Execution
from ..cosim.roles import Manipulator
from ..cosim.scenario import Scenario
from ..cosim.world import load_harbour
from ..envs.harbour import HarbourSim
from ..envs.traffic import CaseTraffic
from ..episodes import AgentLost, run_episode
from ..policies import check_policy, make_pilot
from ..rl import control_layer
from .codec import BadMessage, decode, encode
from .session import BusError, act_key, alive_key, keys, open_session

POLICY_NAMES = ("all", "own", "neighbours")


def node_names(policies: list[str]) -> tuple[str, ...]:
    """The nodes a simulator waits for, given ``[bus] policies``."""
    return ("orchestrator", *(f"policy_{p}" for p in policies))


class Mailbox:
    """Answers keyed by (kind, name, episode, step), filled by zenoh callbacks."""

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

    def drop_before(self, episode: int) -> None:
        with self._cond:
            for k in [k for k in self._items if k[2] < episode]:
                del self._items[k]


def _lost(node: str) -> str:
    return "orchestrator_lost" if node == "orchestrator" else "policy_lost"


def _node_of_alive(key: str) -> str:
    return key.rsplit("/", 1)[-1]


class _Bus:
    """One node's session: publishers, liveliness token, and parsing of the run's keys."""

    def __init__(self, run_id: str, node: str, listen: list[str], connect: list[str]) -> None:
        self.run_id, self.node = run_id, node
        self.keys = keys(run_id)
        self.session = open_session(listen, connect)
        self.token = None

    def publisher(self, key: str):
        return self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                              express=True)

    def announce(self) -> None:
        self.token = self.session.liveliness().declare_token(alive_key(self.run_id, self.node))

    def close(self) -> None:
        try:
            if self.token is not None:
                self.token.undeclare()
            self.session.close()
        except Exception:  # noqa: BLE001 - best effort on the way out
            pass


# ----------------------------------------------------------------------------- simulator side
class RemoteOrchestrator(Manipulator):
    """The simulator's end of the orchestrator: applies the updates that come over the bus
    exactly where the in-process orchestrator would act."""

    def __init__(self, sim: HarbourSim, link: SimLink) -> None:
        self.sim, self.link = sim, link
        self.commands: dict[int, Command] = {}
        self._events: list[dict] = []
        self._scripted: list[int] = []
        self.step = 0

    @property
    def scripted(self) -> np.ndarray:
        return np.array(self._scripted, int)

    def start(self, plans: list[ShipPlan]) -> None:
        self._scripted = [self.sim.ids.index(p.ship) for p in plans]

    def drain(self) -> list[dict]:
        out, self._events = self._events, []
        return out

    def on_reset(self, execution: Execution) -> None:
        self.step = 0
        self.link.publish_obs("reset", 0, execution, None)
        self._apply(self.link.take_update("reset", 0), execution)

    def before_step(self, execution: Execution) -> None:
        self._apply(self.link.take_update("step", self.step), execution)
        self.step += 1

    def _apply(self, update: tuple[dict, dict], execution: Execution) -> None:
        header, arrays = update
        sim = self.sim
        sim.goals[:] = arrays["goals"]
        sim.case_done[:] = arrays["case_done"]
        sim.sail_on[:] = arrays["sail_on"]
        execution.mooring[:] = arrays["mooring"]
        self.commands = {int(k): Command.from_dict(c) for k, c in header["commands"].items()}
        self._events += header["events"]


class SimLink:
    """The simulator's bus connection: publishes observations and collects answers."""

    def __init__(self, bus: _Bus, timeout: float) -> None:
        self.bus, self.timeout = bus, timeout
        self.box = Mailbox()
        self.dropped = 0  # answers dropped: undecodable, foreign, stale or out of range
        self.episode = 0
        self.case, self.seed = "", 0
        self.case_file = None  # the CaseFile, whose text goes out with each reset
        self._obs = bus.publisher(bus.keys["obs"])
        self._episode_pub = bus.publisher(bus.keys["episode"])
        self.orchestrator: RemoteOrchestrator | None = None
        s = bus.session
        self._subs = [s.declare_subscriber(bus.keys["act"], self._on_answer),
                      s.declare_subscriber(bus.keys["events"], self._on_answer),
                      s.liveliness().declare_subscriber(bus.keys["alive"], self._on_alive,
                                                        history=True)]

    def _on_answer(self, sample: zenoh.Sample) -> None:
        """File an answer; one that does not decode, belongs to another run or episode, or
        names a ship, step or order that does not exist is dropped and counted."""
        try:
            header, arrays = decode(sample.payload.to_bytes())
            key = (str(header["kind"]), str(header.get("name", "")), int(header["episode"]),
                   int(header["step"]))
        except (BadMessage, KeyError, TypeError, ValueError):
            self.dropped += 1
            return
        if header.get("run") != self.bus.run_id or key[2] < self.episode or key[3] < 0:
            self.dropped += 1  # foreign or stale
            return
        if key[0] == "act" and not self._fits(arrays):
            self.dropped += 1
            return
        self.box.put(key, (header, arrays))

    def _fits(self, arrays: dict) -> bool:
        """Actions for ships of this episode, one (speed, heading) order of 0-2 each."""
        ships, actions = arrays.get("ships"), arrays.get("actions")
        n = len(self.orchestrator.sim.ids) if self.orchestrator is not None else 0
        if not isinstance(ships, np.ndarray) or not isinstance(actions, np.ndarray):
            return False
        if ships.ndim != 1 or actions.shape != (len(ships), 2):
            return False
        if ships.dtype.kind not in "iu" or actions.dtype.kind not in "iu":
            return False
        if not len(ships):  # a policy node with no ship to drive this episode
            return True
        return bool(ships.min() >= 0 and ships.max() < n
                    and len(set(ships.tolist())) == len(ships)
                    and actions.min() >= 0 and actions.max() <= 2)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        self.box.liveliness(_node_of_alive(str(sample.key_expr)),
                            sample.kind == zenoh.SampleKind.PUT)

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

    def publish_obs(self, kind: str, step: int, execution: Execution,
                    obs: np.ndarray | None) -> None:
        sim = self.orchestrator.sim
        cmds = {str(k): c.as_dict() for k, c in self.orchestrator.commands.items()}
        arrays = {"states": execution.states, "targets": execution.targets,
                  "active": sim.active}
        if obs is not None:
            arrays["obs"] = obs
        header = {"run": self.bus.run_id, "kind": kind, "episode": self.episode, "step": step,
                  "time": execution.time, "commands": cmds}
        if kind == "reset":  # self-contained: nodes set up the episode from this message
            cf = self.case_file  # its text, not its name: a case given as a path is not
            header.update(case=self.case, seed=self.seed,  # in the nodes' cases folder
                          case_file=str(cf.source), case_text=cf.text)
        self._obs.put(encode(header, arrays))

    def take_update(self, kind: str, step: int) -> tuple[dict, dict]:
        return self.box.take(("update" if kind == "step" else "reset", "", self.episode, step),
                             "orchestrator", self.timeout)


class RemoteAgents:
    """The policies, over the bus: publish step k, wait for every policy's actions."""

    def __init__(self, link: SimLink, sim: HarbourSim, policies: list[str]) -> None:
        self.link, self.sim, self.policies = link, sim, list(policies)

    def begin(self, episode: int, seed: int) -> None:
        pass

    def observe(self, step: int, obs: np.ndarray) -> None:
        self.link.publish_obs("step", step, self.sim.execution, obs)

    def actions(self, step: int) -> np.ndarray:
        link = self.link
        actions = np.ones((len(self.sim.ids), 2), int)
        for name in self.policies:
            header, arrays = link.box.take(("act", name, link.episode, step),
                                           f"policy_{name}", link.timeout)
            rows = arrays["ships"].astype(int)
            actions[rows] = arrays["actions"][:len(rows)]
        return actions


def run_sim(config: Config, case: str, run_id: str, episodes: int, seed: int,
            listen: list[str], connect: list[str], record: bool = True,
            timeout: float = 10.0, join_timeout: float = 60.0, out: TextIO | None = None,
            control: str | None = None, live: tuple[str, int] | None = None) -> int:
    """The simulator node: runs ``episodes`` over the bus; progress as JSON lines on ``out``.
    Returns 0, or 3 when a node was lost."""
    from ..recording.recorder import Recorder

    out = out or sys.stdout
    harbour = load_harbour(config.world.map)
    case_file = load_case_file(case, harbour)
    bus = _Bus(run_id, "sim", listen, connect)
    try:  # an open session keeps the process alive: a bad FMU or case must not hang it
        link = SimLink(bus, timeout)
        link.case_file = case_file
        traffic = CaseTraffic(case_file, config, control=control_layer(control, config),
                              orchestrator=lambda sim: RemoteOrchestrator(sim, link))
        link.orchestrator = traffic.orchestrator
    except BaseException:
        bus.close()
        raise
    recorder = None
    status = 0
    nodes = node_names(config.bus.policies)
    try:
        recorder = Recorder(config.recording.dir, run_id, live) if record else None
        bus.announce()
        _emit(out, {"event": "waiting", "nodes": list(nodes)})
        link.box.wait_alive(nodes, join_timeout)
        link.handshake(nodes, join_timeout)
        agents = RemoteAgents(link, traffic.sim, config.bus.policies)
        for ep in range(episodes):
            link.episode, link.case, link.seed = ep, case_file.name, seed + ep
            link.box.drop_before(ep)
            link.episode_record({"kind": "start", "episode": ep, "seed": seed + ep,
                                 "case": case_file.name})
            _emit(out, {"event": "start", "episode": ep, "seed": seed + ep})

            def progress(step: int, sim: HarbourSim, ep: int = ep) -> None:
                if step % 20 == 0:
                    _emit(out, {"event": "progress", "episode": ep, "step": step,
                                "time": sim.execution.time})

            summary = run_episode(traffic, agents, ep, seed + ep, recorder, progress)
            record_ = {"kind": "end", "episode": ep, "outcome": summary.outcome,
                       "steps": summary.steps}
            link.episode_record(record_)
            _emit(out, {"event": "end", **summary.__dict__, "dropped": link.dropped})
            if summary.outcome in ("policy_lost", "orchestrator_lost", "recorder_lost"):
                status = 3
                break
        link.episode_record({"kind": "shutdown"})
    finally:
        try:
            if recorder is not None:
                recorder.close()
        finally:  # a second stop while the recording closes must not leave the bus open
            bus.close()
            traffic.sim.close()
    return status


def _emit(out: TextIO, record: dict) -> None:
    out.write(json.dumps(record, default=str) + "\n")
    out.flush()


# ----------------------------------------------------------------------------- the other nodes
class _Follower:
    """A node's view of the run: messages from the simulator, handled in the main thread."""

    def __init__(self, config: Config, run_id: str, node: str, listen: list[str],
                 connect: list[str]) -> None:
        self.config, self.run_id = config, run_id
        self.harbour = load_harbour(config.world.map)
        self._case_file = None  # ((path, text), CaseFile) of the last episode's case
        self.bus = _Bus(run_id, node, listen, connect)
        self.inbox: queue.Queue = queue.Queue()  # shutdown and failures only
        self._lock = threading.Lock()
        s = self.bus.session
        self._subs = [s.declare_subscriber(self.bus.keys["obs"], self._on_message),
                      s.declare_subscriber(self.bus.keys["episode"], self._on_message),
                      s.liveliness().declare_subscriber(alive_key(run_id, "sim"),
                                                        self._on_sim_alive, history=True)]
        self.sim_seen = False

    def _on_message(self, sample: zenoh.Sample) -> None:
        # handled right here in zenoh's thread: a hand-over to the main thread costs more
        # than the work (steps are lockstep, so messages never pile up)
        try:
            header, arrays = decode(sample.payload.to_bytes())
        except BadMessage:
            return
        if header.get("run") != self.run_id:
            return
        if header.get("kind") in ("shutdown", "sim_lost"):
            self.inbox.put((header, arrays))
            return
        with self._lock:
            try:
                if header.get("kind") == "hello":
                    self.hello(header)
                else:
                    self.handle(header, arrays)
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
                    header, arrays = self.inbox.get(timeout=idle_timeout)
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

    def handle(self, header: dict, arrays: dict) -> None:
        raise NotImplementedError

    def hello(self, header: dict) -> None:
        self._pub.put(encode({"run": self.run_id, "kind": "hello", "name": self.bus.node,
                              "episode": 0, "step": 0}))

    def case_episode(self, header: dict) -> tuple[CaseFile, Scenario, list[ShipPlan]]:
        # the simulator's own case text: a case given as a path need not exist here
        key = (header["case_file"], header["case_text"])
        if self._case_file is None or self._case_file[0] != key:
            self._case_file = key, parse_case_file(header["case_text"],
                                                   Path(header["case_file"]), self.harbour)
        case_file = self._case_file[1]
        scenario, plans = realise(case_file, np.random.default_rng([header["seed"], 1]))
        return case_file, scenario, plans


class OrchestratorNode(_Follower):
    """Runs the real :class:`.Orchestrator` on the states the simulator publishes."""

    def __init__(self, config: Config, run_id: str, listen: list[str],
                 connect: list[str]) -> None:
        super().__init__(config, run_id, "orchestrator", listen, connect)
        self._pub = self.bus.publisher(self.bus.keys["events"])
        self.orch: Orchestrator | None = None

    def handle(self, header: dict, arrays: dict) -> None:
        kind = header["kind"]
        if kind == "reset":  # a new episode (the message carries its case and seed)
            _, scenario, plans = self.case_episode(header)
            n = len(scenario.ships)
            self.board = SimpleNamespace(
                ids=[s.id for s in scenario.ships], goals=np.array([s.goal for s in
                                                                    scenario.ships]),
                case_done=np.zeros(n, bool), sail_on=np.zeros(n, bool),
                length=np.array([s.vessel.length for s in scenario.ships]))
            self.orch = Orchestrator(self.board)
            self.orch.start(plans)
            self.episode = header["episode"]
        if kind in ("reset", "step") and self.orch is not None:
            view = SimpleNamespace(time=header["time"], states=arrays["states"],
                                   mooring=np.zeros(len(self.board.ids)))
            if kind == "reset":
                self.orch.on_reset(view)
            else:
                self.orch.before_step(view)
            b = self.board
            self._pub.put(encode(
                {"run": self.run_id, "kind": "reset" if kind == "reset" else "update",
                 "episode": header["episode"], "step": header["step"],
                 "commands": {str(k): c.as_dict() for k, c in self.orch.commands.items()},
                 "events": self.orch.drain()},
                {"goals": b.goals, "case_done": b.case_done, "sail_on": b.sail_on,
                 "mooring": view.mooring}))


class PolicyNode(_Follower):
    """``own``: the autonomous ship's policy; ``neighbours``: the scripted follower for every
    ship the case orchestrator drives (sub-goals and commands come with the observations);
    ``all``: both in one process, one answer per step (the default: the fewest hops)."""

    def __init__(self, config: Config, run_id: str, name: str, policy: str, listen: list[str],
                 connect: list[str]) -> None:
        if name not in POLICY_NAMES:
            raise BusError(f"unknown policy node '{name}'; use one of {', '.join(POLICY_NAMES)}")
        super().__init__(config, run_id, f"policy_{name}", listen, connect)
        self.name, self.policy = name, check_policy(policy, config)
        self._pub = self.bus.publisher(act_key(run_id, name))
        self.pilot = self.follower = None
        self.messages = 0

    def handle(self, header: dict, arrays: dict) -> None:
        from ..cases.follower import WaypointFollower

        kind = header["kind"]
        if kind == "reset":  # a new episode (the message carries its case and seed)
            case_file, scenario, plans = self.case_episode(header)
            self.pilot = make_pilot(self.policy, case_file.harbour, scenario,
                                    case_file.own.vessel.service_speed, self.config)
            self.follower = WaypointFollower([s.vessel for s in scenario.ships],
                                             self.config.simulation.decision_period)
            self.follower.reset(header["seed"])
            self.scripted = [scenario.ids.index(p.ship) for p in plans]
        elif kind == "step" and self.pilot is not None:
            states, targets = arrays["states"], arrays["targets"]
            ships, actions = [], []
            if self.name in ("own", "all"):
                ships.append(np.array([0]))
                actions.append(self.pilot.act(arrays["obs"], states, targets)[None, :])
            if self.name in ("neighbours", "all") and self.scripted:
                cmds = {int(k): Command.from_dict(c) for k, c in header["commands"].items()}
                rows = np.array(self.scripted, int)
                ships.append(rows)
                actions.append(self.follower(states, targets, cmds)[rows])
            ships = np.concatenate(ships) if ships else np.zeros(0, int)
            actions = np.concatenate(actions) if actions else np.zeros((0, 2), int)
            self.messages += 1
            self._pub.put(encode({"run": self.run_id, "kind": "act", "name": self.name,
                                  "episode": header["episode"], "step": header["step"]},
                                 {"ships": ships, "actions": np.asarray(actions, np.int64)}))
