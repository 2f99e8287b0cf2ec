"""The simulator node: executions and recorders, in lockstep with the other nodes.

Lockstep (keys in docs/design.md, prefix ``ilfas/<run_id>/``). At an episode's reset the
simulator publishes a ``reset`` message on ``sim/obs`` with the case, the seed and the
initial states: every node sets the episode up from it alone (zenoh keeps no order between
two publishers, so nothing may depend on the ``episode`` record arriving first), and the
orchestrator answers with its first update, fetched once the simulation has reset and
before its first observation (``RemoteOrchestrator.after_reset``, which the case's traffic
calls; no hook of the execution touches the bus). Then per decision step k, in the episode
loop (:func:`.episodes.sail`):

1. the simulator publishes ``sim/obs``: every ship's observation, state and targets, the
   step index, and the orchestrator's commands when its last update changed them;
2. in parallel, the orchestrator answers on ``case/events`` with its update for step k
   (sub-goals, case ends, mooring, commands, case events; arrays and commands only when
   they changed, so most answers are a header), and every policy answers on
   ``policy/<name>/act`` with the actions of its ships;
3. the simulator records step k while they think; once every answer is in, it hands the
   update to :class:`RemoteOrchestrator` (a manipulator: applied before the physics, where
   the in-process orchestrator acts), steps, and publishes step k + 1.

This is exactly the in-process order, so a recording re-simulates bit for bit in one process.

**Several episodes in flight** (``run --parallel N``): N slots, each an execution of the case
with its own recorder, sail episodes side by side in *rounds*: one ``sim/obs`` message
carries the step of every slot (arrays stacked slot by slot), one answer from each node
carries every slot's actions or updates. So a round costs the bus what one step did, and
the nodes decode, think and publish once for N episodes. Each episode's lockstep is the one
above, so its recording is the one a single-episode run writes; only the order in which
the episodes finish varies. One episode is a round of one slot.

Messages carry the run and the round (a reset: its episode); anything else (stale,
foreign, malformed, or an answer that leaves out an episode of the round) is dropped.
Every node holds a liveliness token ``alive/<node>``; the simulator ends an episode with
``policy_lost`` or ``orchestrator_lost`` when a token goes or no answer comes in time.
"""

from __future__ import annotations

import json
import sys
import time
from collections import deque
from collections.abc import Generator
from dataclasses import dataclass
from typing import TextIO

import numpy as np

from ..cases.files import load_case_file
from ..config import Config
from ..cosim.world import load_harbour
from ..envs.episode import EpisodeResult
from ..envs.harbour import HarbourSim
from ..envs.traffic import CaseTraffic
from ..episodes import AgentLost, sail
from ..recording.recorder import Recorder, RecorderSlot
from ..rl.control_layer import control_layer
from .link import RemoteOrchestrator, SimLink
from .session import NodeSession, node_names

LOST_OUTCOMES = ("policy_lost", "orchestrator_lost", "recorder_lost")


class RemoteAgents:
    """A slot's agents over the bus: its step goes out in the next round, and its actions
    (and the orchestrator's update) come from that round's answers."""

    def __init__(self, link: SimLink, orchestrator: RemoteOrchestrator) -> None:
        self.link, self.orchestrator = link, orchestrator

    def begin(self, episode: int, seed: int) -> None:
        pass

    def observe(self, step: int, obs: np.ndarray) -> None:
        self.link.stage(self.orchestrator, step, obs)

    def actions(self, step: int) -> np.ndarray:
        actions, update = self.link.answers.pop(self.orchestrator.episode)
        self.orchestrator.hold(update)
        return actions


@dataclass
class Slot:
    """One execution of the case and what sails it: an episode in flight at a time."""

    traffic: CaseTraffic
    agents: RemoteAgents
    recorder: RecorderSlot | None
    loop: Generator[int, None, EpisodeResult] | None = None

    @property
    def orchestrator(self) -> RemoteOrchestrator:
        return self.agents.orchestrator


def run_sim(config: Config, case: str, run_id: str, episodes: int, seed: int,
            listen: list[str], connect: list[str], record: bool = True,
            timeout: float = 10.0, join_timeout: float = 60.0, out: TextIO | None = None,
            control: str | None = None, live: tuple[str, int] | None = None,
            parallel: int = 1) -> int:
    """The simulator node: runs ``episodes`` over the bus, ``parallel`` of them in flight;
    progress as JSON lines on ``out``. Returns 0, or 3 when a node was lost."""
    out = out or sys.stdout
    harbour = load_harbour(config.world.map)
    case_file = load_case_file(case, harbour)
    bus = NodeSession(run_id, "sim", listen, connect)
    slots: list[Slot] = []
    recorder = None
    try:  # an open session keeps the process alive: a bad FMU or case must not hang it
        link = SimLink(bus, case_file, 0, timeout)
        layer = control_layer(control, config)  # checked once; it builds one per slot
        for _ in range(max(1, min(parallel, episodes))):
            traffic = CaseTraffic(case_file, config, control=layer,
                                  orchestrator=lambda sim: RemoteOrchestrator(sim, link))
            slots.append(Slot(traffic, RemoteAgents(link, traffic.orchestrator), None))
        link.n_ships = len(slots[0].traffic.sim.ids)
        recorder = Recorder(config.recording.dir, run_id, live) if record else None
        for i, slot in enumerate(slots):  # one writer process for the episodes in flight;
            # with several, an episode's end does not wait for its file (the run's end does)
            slot.recorder = None if recorder is None else recorder.slot(i, len(slots) == 1)
    except BaseException:
        _close(slots, bus, recorder)
        raise
    try:
        nodes = node_names(config.bus.policies)
        bus.announce()
        _emit(out, {"event": "waiting", "nodes": list(nodes)})
        link.box.wait_alive(nodes, join_timeout)
        link.handshake(nodes, join_timeout)
        status = _sail_all(slots, link, config.bus.policies, case_file.name, episodes, seed,
                           out)
        if recorder is not None:
            recorder.finish()  # every file complete before the nodes hear the run is over
        link.episode_record({"kind": "shutdown"})
    finally:
        _close(slots, bus, recorder)
    return status


def _sail_all(slots: list[Slot], link: SimLink, policies: list[str], case: str,
              episodes: int, seed: int, out: TextIO) -> int:
    """Sail ``episodes`` on the slots in rounds, and each slot takes the next episode when
    its last one ends. With two slots or more they form two groups whose rounds
    alternate: while the nodes think about one group's round, the simulator steps the
    other's."""
    queue = deque(range(episodes))
    t0 = time.perf_counter()
    status = 0

    def advance(slot: Slot, lost: AgentLost | None = None) -> None:
        """To the slot's next stop (its step staged for the next round, or recorded), or
        its episode's end."""
        nonlocal status
        try:
            next(slot.loop) if lost is None else slot.loop.throw(lost)
            return
        except StopIteration as done:
            summary = done.value
        ep = slot.orchestrator.episode
        link.in_flight.discard(ep)
        link.box.drop(ep)
        link.answers.pop(ep, None)
        link.episode_record({"kind": "end", "episode": ep, "outcome": summary.outcome,
                             "steps": summary.steps})
        _emit(out, {"event": "end", **summary.__dict__, "dropped": link.dropped,
                    "elapsed": time.perf_counter() - t0})
        slot.loop = None
        if summary.outcome in LOST_OUTCOMES:
            status = 3
            queue.clear()  # the others in flight end with the round that finds the node gone

    def begin(slot: Slot) -> None:
        ep = queue.popleft()
        slot.orchestrator.episode, slot.orchestrator.seed = ep, seed + ep
        link.in_flight.add(ep)
        link.episode_record({"kind": "start", "episode": ep, "seed": seed + ep, "case": case})
        _emit(out, {"event": "start", "episode": ep, "seed": seed + ep})

        def progress(step: int, sim: HarbourSim) -> None:
            if step % 20 == 0:
                _emit(out, {"event": "progress", "episode": ep, "step": step,
                            "time": sim.execution.time})

        slot.loop = sail(slot.traffic, slot.agents, ep, seed + ep, slot.recorder, progress)
        advance(slot)

    groups = [slots[g::2] for g in range(min(2, len(slots)))]
    rounds: dict[int, int] = {}  # group -> its round in flight

    def send(g: int) -> None:  # the group's staged steps out, then recorded meanwhile
        sailing = [s for s in groups[g] if s.loop is not None]
        if sailing:
            rounds[g] = link.publish_round([s.orchestrator.episode for s in sailing])
            for slot in sailing:
                advance(slot)

    for slot in slots:
        if queue:
            begin(slot)
    for g in range(len(groups)):
        send(g)
    while rounds:
        for g in list(rounds):
            try:
                link.collect_round(rounds.pop(g), policies)
                lost = None
            except AgentLost as e:
                lost = e
            for slot in groups[g]:
                if slot.loop is not None:
                    advance(slot, lost)
                if slot.loop is None and queue:
                    begin(slot)
            send(g)
    return status


def _close(slots: list[Slot], bus: NodeSession, recorder: Recorder | None) -> None:
    try:
        if recorder is not None:
            recorder.close()
    finally:  # a second stop while the recording closes must not leave the bus open
        bus.close()
        for slot in slots:
            slot.traffic.sim.close()


def _emit(out: TextIO, record: dict) -> None:
    out.write(json.dumps(record, default=str) + "\n")
    out.flush()
