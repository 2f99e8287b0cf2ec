"""The case orchestrator: a manipulator that runs every neighbour's case plan.

Before each decision it checks each neighbour's progress and hands it its next waypoint
when it reaches the current one (paper Formula 10: the sub-goal G), runs the waypoint's
scripts (Stay, Cycle; a stopped ship on Stay is made fast through the hull's ``mooring``
input), ends the ship's case at its final goal, and reports every step of
this as a :class:`CaseEvent`. It writes sub-goals into the simulation's goal array, so a
neighbour's observation carries its sub-goal (the same Sailing policy can drive it:
self-play), and a :class:`Command` per ship for the scripted :mod:`.follower`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..cosim.execution import Manipulator
from .actions import Cycle, Random, Stay
from .plan import ShipPlan

if TYPE_CHECKING:
    from ..cosim.execution import Execution
    from ..envs.harbour import HarbourSim

WAIT, TRANSIT, SCRIPT, DONE = "wait", "transit", "script", "done"
STOPPED = 0.15  # m/s: a Stay's clock starts once the ship is this slow
ON_CIRCLE = 1.5  # m: a Cycle's clock starts once the ship is this close to its circle ...
ALONG = math.radians(20.0)  # ... and heads along it within this angle


@dataclass
class CaseEvent:
    """One thing that happened in a case: ``kind`` is start, subgoal, reached, stay_start,
    stay_end, cycle_start, cycle_end or finished."""

    time: float
    ship: str
    case: str
    kind: str
    event: int  # the case event's index (0: the leg to goal_position)
    name: str
    waypoint: tuple[float, float]

    def as_dict(self) -> dict:
        return {"time": self.time, "ship": self.ship, "case": self.case, "kind": self.kind,
                "event": self.event, "name": self.name, "waypoint": list(self.waypoint)}


@dataclass
class Command:
    """What the scripted follower should do now with one ship."""

    mode: str  # wait, transit, stay, cycle, done
    waypoint: np.ndarray
    speed: float = 0.0
    slow_down: bool = False  # approach to a stop (the leg ends in a script)
    noise: Random | None = None
    cycle: Cycle | None = None
    keep_clear: bool = False  # the case's ``keep_clear``: give way to the ships it should

    def as_dict(self) -> dict:
        """For the bus: the scripted follower may run in another process."""
        return {"mode": self.mode, "waypoint": [float(x) for x in self.waypoint],
                "speed": self.speed, "slow_down": self.slow_down,
                "noise": None if self.noise is None else asdict(self.noise),
                "cycle": None if self.cycle is None else asdict(self.cycle),
                "keep_clear": self.keep_clear}

    @staticmethod
    def from_dict(d: dict) -> Command:
        return Command(d["mode"], np.array(d["waypoint"], float), d["speed"], d["slow_down"],
                       None if d["noise"] is None else Random(**d["noise"]),
                       None if d["cycle"] is None else Cycle(**d["cycle"]),
                       bool(d.get("keep_clear", False)))


@dataclass
class _Progress:
    plan: ShipPlan
    index: int  # the ship's row in the simulation
    phase: str = WAIT
    leg: int = 0
    script: int = 0
    script_start: float | None = None
    anchor: np.ndarray | None = None  # where a Stay began
    log: list[tuple[float, str]] = field(default_factory=list)


class Orchestrator(Manipulator):
    """Runs case plans for ships of ``sim``: writes their sub-goals into ``sim.goals`` and
    marks ``sim.case_done`` (the ship arrives) and ``sim.sail_on`` (a ship that ends its case
    without a final Stay sails on, out of the way, instead of stopping on its goal)."""

    def __init__(self, sim: HarbourSim) -> None:
        self.ids = sim.ids
        self.goals = sim.goals
        self.case_done, self.sail_on = sim.case_done, sim.sail_on
        self.lengths = sim.length
        self.progress: list[_Progress] = []
        self.commands: dict[int, Command] = {}
        self.events: list[CaseEvent] = []
        self._new: list[CaseEvent] = []

    @property
    def scripted(self) -> np.ndarray:
        """Rows of the ships this orchestrator drives."""
        return np.array([p.index for p in self.progress], int)

    def start(self, plans: list[ShipPlan]) -> None:
        """Set the plans of the coming episode (call before the execution's reset)."""
        self.progress = [_Progress(p, self.ids.index(p.ship)) for p in plans]

    def drain(self) -> list[dict]:
        """Case events since the last call, as dicts (for the bus and the recorder)."""
        out, self._new = self._new, []
        return [e.as_dict() for e in out]

    # -- manipulator hooks --------------------------------------------------------------------
    def on_reset(self, execution: Execution) -> None:
        self.events, self._new, self.commands = [], [], {}
        self.case_done[:] = False
        self.sail_on[:] = False
        for p in self.progress:
            p.phase, p.leg, p.script, p.script_start, p.anchor = WAIT, 0, 0, None, None
            self._emit(0.0, p, "start")
        self.before_step(execution)

    def after_reset(self, execution: Execution) -> None:
        """Nothing: in this process the orchestrator acted in the execution's reset."""

    def before_step(self, execution: Execution) -> None:
        t, states = execution.time, execution.states
        for p in self.progress:
            self._advance(p, t, states[p.index])
            self._command(p, states[p.index])
            # a Stay makes the ship fast once stopped (lines, anchor): it holds its position
            stay = p.phase == SCRIPT and p.script_start is not None and \
                isinstance(p.plan.legs[p.leg].scripts[p.script], Stay)
            execution.mooring[p.index] = 1.0 if stay else 0.0

    # -- progress ------------------------------------------------------------------------------
    def _advance(self, p: _Progress, t: float, state: np.ndarray) -> None:
        legs = p.plan.legs
        if p.phase == WAIT and t >= p.plan.start_time - 1e-9:
            p.phase = TRANSIT
            self._subgoal(p, t)
        if p.phase == TRANSIT:
            leg = legs[p.leg]
            d = float(np.hypot(*(state[:2] - leg.waypoint)))
            if d <= self._reach(p, stops=bool(leg.scripts)):
                self._emit(t, p, "reached")
                if leg.scripts:
                    p.phase, p.script, p.script_start = SCRIPT, 0, None
                else:
                    self._next_leg(p, t)
        if p.phase == SCRIPT:
            script = legs[p.leg].scripts[p.script]
            name = "stay" if isinstance(script, Stay) else "cycle"
            if p.script_start is None:  # a Stay begins once stopped, a Cycle once on its circle
                if isinstance(script, Stay):
                    ready = abs(state[3]) < STOPPED
                else:  # on the circle and sailing along it
                    rel = state[:2] - legs[p.leg].waypoint
                    d = float(np.hypot(*rel))
                    sign = 1.0 if script.direction == "clockwise" else -1.0
                    tangent = math.atan2(rel[1], rel[0]) + sign * 0.5 * math.pi
                    along = abs(math.remainder(state[2] - tangent, 2 * math.pi)) < ALONG
                    ready = abs(d - script.radius) < ON_CIRCLE and along
                if ready:
                    p.script_start, p.anchor = t, state[:2].copy()
                    self._emit(t, p, f"{name}_start")
            elif t - p.script_start >= script.duration - 1e-9:
                self._emit(t, p, f"{name}_end")
                p.script, p.script_start = p.script + 1, None
                if p.script == len(legs[p.leg].scripts):
                    self._next_leg(p, t)

    def _reach(self, p: _Progress, stops: bool) -> float:
        """How close counts as reaching a waypoint: one ship length passing through, half a
        length (at least 5 m) where the ship must stop or circle."""
        length = float(self.lengths[p.index])
        return max(5.0, 0.5 * length) if stops else max(15.0, length)

    def _next_leg(self, p: _Progress, t: float) -> None:
        if p.leg + 1 >= len(p.plan.legs):
            p.phase = DONE
            self.case_done[p.index] = True
            self.sail_on[p.index] = not p.plan.legs[-1].scripts
            self._emit(t, p, "finished")
            return
        p.leg += 1
        p.phase = TRANSIT
        self._subgoal(p, t)

    def _subgoal(self, p: _Progress, t: float) -> None:
        self.goals[p.index] = p.plan.legs[p.leg].waypoint
        self._emit(t, p, "subgoal")

    def _emit(self, t: float, p: _Progress, kind: str) -> None:
        leg = p.plan.legs[min(p.leg, len(p.plan.legs) - 1)]
        ev = CaseEvent(round(t, 6), p.plan.ship, p.plan.case.name, kind,
                       leg.event.index if leg.event else 0,
                       leg.event.name if leg.event else "goal",
                       (float(leg.waypoint[0]), float(leg.waypoint[1])))
        self.events.append(ev)
        self._new.append(ev)

    def _command(self, p: _Progress, state: np.ndarray) -> None:
        leg = p.plan.legs[p.leg]
        if p.phase == WAIT:
            cmd = Command("wait", state[:2].copy())
        elif p.phase == TRANSIT:
            cmd = Command("transit", leg.waypoint, leg.speed, slow_down=bool(leg.scripts),
                          noise=leg.noise)
        elif p.phase == SCRIPT:
            script = leg.scripts[p.script]
            if isinstance(script, Cycle):
                cmd = Command("cycle", leg.waypoint, script.speed, cycle=script)
            else:
                cmd = Command("stay", leg.waypoint if p.anchor is None else p.anchor)
        else:
            cmd = Command("done", state[:2].copy())
        cmd.keep_clear = p.plan.case.keep_clear
        self.commands[p.index] = cmd
