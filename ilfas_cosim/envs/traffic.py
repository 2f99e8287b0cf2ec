"""A case file running in a simulation: per episode, draw the ships, reset, orchestrate.

:class:`CaseTraffic` owns the :class:`.HarbourSim` of a case file
(own ship first, then the allocated neighbours), the :class:`.Orchestrator` registered as a
manipulator of its execution, and the scripted :class:`.WaypointFollower` that drives the
neighbours until a trained Sailing policy does (pass ``neighbour_policy`` to the envs).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..cases.follower import WaypointFollower
from ..cases.model import CaseFile
from ..cases.orchestrator import Command, Orchestrator
from ..cases.plan import ShipPlan, realise
from ..config import Config
from .harbour import ControlFactory, HarbourSim

if TYPE_CHECKING:
    from ..cosim.execution import Execution


class CaseRunner(Protocol):
    """What runs a case's plans, a manipulator of the execution: the in-process
    :class:`.Orchestrator`, or the bus's stand-in for the orchestrator node."""

    commands: dict[int, Command]  # this decision's orders for the ships the case drives

    @property
    def scripted(self) -> Sequence[int]: ...  # the rows the case drives

    def start(self, plans: list[ShipPlan]) -> None: ...

    def drain(self) -> list[dict]: ...  # the case events since the last call

    def on_reset(self, execution: Execution) -> None: ...

    def before_step(self, execution: Execution) -> None: ...

    def after_reset(self, execution: Execution) -> None: ...  # the sim reset, not observed yet


class CaseTraffic:
    """A case file on its own map (``case_file.harbour``). ``orchestrator`` builds the
    manipulator that runs the plans (default: an :class:`.Orchestrator` in this process; the
    bus passes a remote one). ``control``: builds the Control layer that replaces the PID
    autopilots (see :class:`.HarbourSim`)."""

    def __init__(self, case_file: CaseFile, config: Config,
                 orchestrator: Callable[[HarbourSim], CaseRunner] | None = None,
                 control: ControlFactory | None = None) -> None:
        self.case_file, self.harbour = case_file, case_file.harbour
        harbour = case_file.harbour
        scenario, plans = realise(case_file, np.random.default_rng(0))
        self.sim = HarbourSim(config, harbour, scenario, control)
        sim = self.sim
        self.orchestrator = (orchestrator or Orchestrator)(sim)
        sim.execution.add_manipulator(self.orchestrator)
        self.follower = WaypointFollower([s.vessel for s in scenario.ships],
                                         config.simulation.decision_period)
        self.plans = plans
        self.mission_name = ""

    def reset(self, seed: int, mission: int | None = None) -> np.ndarray:
        """A new episode: the case file's ships drawn for ``seed``, then the sim's reset.
        ``mission`` picks the own ship's mission (index into ``Mission.choices``) instead."""
        scenario, self.plans = realise(self.case_file, np.random.default_rng([seed, 1]),
                                       mission)
        self.orchestrator.start(self.plans)
        self.sim.scripted[:] = False
        self.sim.scripted[self.orchestrator.scripted] = True
        self.follower.reset(seed)
        self.mission_name = self._mission_of(scenario.ships[0].start, scenario.ships[0].goal)
        self.sim.restart(seed, scenario)
        self.orchestrator.after_reset(self.sim.execution)  # the bus: the node's first update
        return self.sim.observe()

    def _mission_of(self, start: tuple[float, float, float], goal: np.ndarray) -> str:
        """Which of the own ship's missions an episode drew, as "goal from (north, east)"
        ("" if the case has one), so a failure can be traced to the way in or out."""
        own = self.case_file.own
        if not own.alternatives:
            return ""
        name = self.harbour.name_of(goal) or f"({goal[0]:.0f}, {goal[1]:.0f})"
        return f"{name} from ({start[0]:.0f}, {start[1]:.0f})"

    def neighbour_actions(self, observations: np.ndarray) -> np.ndarray:
        """The scripted follower's actions (rows of unscripted ships: keep)."""
        ex = self.sim.execution
        return self.follower(ex.states, ex.targets, self.orchestrator.commands)
