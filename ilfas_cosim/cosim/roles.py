"""libcosim's roles: observers watch the execution, manipulators change its inputs (both
declared with the execution that calls them, :mod:`.execution`), and the Control layer's.

Call order for both: ``on_reset(execution)`` once per episode, then for every call of
``Execution.step(n)`` ``before_step(execution)`` (manipulators) → the algorithm steps n
communication steps in one C call → ``after_step(execution)`` (observers). The simulator
calls it once per Sailing decision (30 steps of 0.1 s at the defaults), and once per control
period within a decision when a learned Control layer acts more often: roles see the
execution at those points, not at every communication step, which is what keeps a decision
one C call. An observer that wants the execution once a decision takes the decision's
communication steps as its decimation factor, as libcosim's observers do: the decision's
geometry (:class:`.geometry.DecisionGeometry`) and the rule metrics
(:class:`~ilfas_cosim.envs.metrics.RuleMetrics`), in that order. Observers run in the order
they were added and must not write inputs; manipulators act only in ``before_step``. A
:class:`ControlLayer` is the manipulator that stands in for the PID autopilots.
"""

from __future__ import annotations

from abc import abstractmethod

from .execution import Manipulator


class ControlLayer(Manipulator):
    """The Control layer as a manipulator: turns every ship's Sailing targets into rudder
    and propeller commands, acting at the start of each of its control periods. A decision
    period is stepped as :attr:`periods` (communication steps per control period), so the
    simulator can hand it the execution between them."""

    @property
    @abstractmethod
    def periods(self) -> list[int]:
        """A decision period's communication steps, one entry per control period."""
