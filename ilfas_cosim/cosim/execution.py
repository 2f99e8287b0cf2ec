"""The execution: one environment instance, per ship a hull (and an autopilot) instance.

Each communication step the algorithm (the C :class:`~ilfas_cosim.fmi.stepper.Stepper`)
copies along the execution's connections (:class:`Connection`, declared by instance and
variable name as libcosim does, resolved to indices once): the environment plug-in's
outputs, through the config's ``[environment.map]``, into every hull's environment inputs,
each hull's heading, surge and yaw rate into its autopilot, and the autopilot's commands
back into the hull. Then it steps every instance and reads
every state (fixed-step Jacobi, as libcosim's ``fixed_step_algorithm``). State, command and
target arrays are the instances' own I/O buffers, so no step copies anything in Python.
Manipulators act before :meth:`Execution.step`, observers after it. Episode reset restores
a saved FMU state when the ship's start is one seen before, and re-initialises otherwise.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..config import ENVIRONMENT_VARIABLES, Config
from ..errors import ConfigError, ModelError
from ..fmi.instance import ModelInstance, Port
from ..fmi.presets import Vessel
from ..fmi.stepper import Stepper
from ..paths import fmus_dir
from .autopilot import AUTOPILOT_INPUTS, AUTOPILOT_OUTPUTS, autopilot_parameters

HULL_COMMANDS = ("rudder_cmd", "propeller_cmd")
HULL_INPUTS = HULL_COMMANDS + ENVIRONMENT_VARIABLES + ("mooring",)
HULL_STATE = ("north", "east", "heading", "u", "v", "r", "rudder", "propeller")
_CACHE = 64


class Observer(ABC):
    """Watches the execution (the decision's geometry, the rule metrics); never writes its
    inputs. The call order is :mod:`.roles`'."""

    def on_reset(self, execution: Execution) -> None:  # noqa: B027 - optional hook
        """A new episode started; states hold the initial values."""

    @abstractmethod
    def after_step(self, execution: Execution) -> None:
        """A block of communication steps finished; ``execution.time`` is its end."""


class Manipulator(ABC):
    """Changes the execution's inputs before a block of steps (the case orchestrator, a
    learned Control layer)."""

    def on_reset(self, execution: Execution) -> None:  # noqa: B027 - optional hook
        """A new episode started."""

    @abstractmethod
    def before_step(self, execution: Execution) -> None:
        """Change inputs (``execution.commands``) for the coming block of steps."""


@dataclass(frozen=True)
class Connection:
    """One output of a model instance copied to one input of another every communication
    step: libcosim's variable connection, by the instances' and variables' names."""

    source: str  # model instance
    output: str  # its output variable
    target: str  # model instance
    input: str  # its input variable


def routes_of(members: Sequence[tuple[ModelInstance, Port | None, Port | None]],
              connections: Sequence[Connection]) -> list[tuple[int, int, int, int]]:
    """The algorithm's routes (source member, output index, target member, input index)
    for ``connections``: the names resolved once, so a step copies by index."""
    index: dict[str, int] = {}
    for k, (instance, _, _) in enumerate(members):
        if instance.name in index:
            raise ModelError(f"two model instances are named '{instance.name}'; give every "
                             "ship an id of its own")
        index[instance.name] = k

    def find(instance: str, variable: str, role: int, kind: str) -> tuple[int, int]:
        if instance not in index:
            raise ModelError(f"a connection names model instance '{instance}', which the "
                             f"execution does not have ({', '.join(index)})")
        port = members[index[instance]][role]
        names = port.names if port is not None else ()
        if variable not in names:
            raise ModelError(f"a connection names {kind} '{variable}' of '{instance}', which "
                             f"is not among its connected {kind}s ({', '.join(names)})")
        return index[instance], names.index(variable)

    return [(*find(c.source, c.output, 2, "output"), *find(c.target, c.input, 1, "input"))
            for c in connections]


class Execution:
    """Runs ``ships`` (id, vessel) in the environment FMU named by ``config``.

    ``states`` is (N, 8) in :data:`HULL_STATE` order. With ``autopilot=True`` (default) a
    PID autopilot instance per ship turns ``targets`` (N, 2) of (speed [m/s], heading [rad])
    into commands; with ``autopilot=False`` the caller writes ``commands`` (N, 2) of
    (rudder_cmd, propeller_cmd) before each step (a learned Control layer). Either way
    ``commands`` shows what the hulls received in the last step. ``mooring`` (N,) makes a
    ship fast (1) or free (0); a manipulator sets it (the case orchestrator's Stay).
    ``environment`` is the (7,) vector of :data:`ENVIRONMENT_VARIABLES` at ``time`` (what
    the hulls get next step).
    """

    def __init__(self, config: Config, ships: Sequence[tuple[str, Vessel]],
                 autopilot: bool = True) -> None:
        self.config = config
        self.ids = [sid for sid, _ in ships]
        self.vessels = [v for _, v in ships]
        self.step_size = config.simulation.step
        env_cfg = config.environment
        self.env = ModelInstance(env_cfg.fmu, "environment")
        outputs = {v.name for v in self.env.variables.values() if v.causality == "output"}
        env_names: list[str] = []  # FMU output names, in routing order
        env_index: list[int] = []  # their index in ENVIRONMENT_VARIABLES
        for k, name in enumerate(ENVIRONMENT_VARIABLES):
            fmu_name = env_cfg.map.get(name, name)
            if fmu_name in outputs:
                env_names.append(fmu_name)
                env_index.append(k)
            elif name in env_cfg.map:
                raise ConfigError(f"[environment.map] {name} = '{fmu_name}': FMU "
                                  f"{self.env.fmu_path.name} has no output '{fmu_name}'; its "
                                  f"outputs are {', '.join(sorted(outputs)) or 'none'}")
        if not env_names:
            raise ModelError(f"environment FMU {self.env.fmu_path.name} provides none of "
                             f"{', '.join(ENVIRONMENT_VARIABLES)}; map its outputs in "
                             "[environment.map]")
        self._env_index = np.array(env_index)
        self._has_seed = "seed" in self.env.variables
        self.env.check_parameters(env_cfg.parameters)  # a typo fails now, not at reset
        self.env_out = self.env.port(env_names)
        n = len(self.ids)
        self.states = np.zeros((n, len(HULL_STATE)))
        self._hull_in = np.zeros((n, len(HULL_INPUTS)))
        self.commands = self._hull_in[:, :len(HULL_COMMANDS)]
        self.mooring = self._hull_in[:, HULL_INPUTS.index("mooring")]  # 0 free .. 1 made fast
        self.hulls: list[ModelInstance] = []
        self.inputs, self.outputs = [], []
        for k, sid in enumerate(self.ids):
            hull = ModelInstance(fmus_dir() / "hull_mmg.fmu", sid)
            hull.require(HULL_INPUTS + HULL_STATE, "hull")
            self.hulls.append(hull)
            self.inputs.append(hull.port(HULL_INPUTS, buffer=self._hull_in[k]))
            self.outputs.append(hull.port(HULL_STATE, buffer=self.states[k]))
        members = [(self.env, None, self.env_out)]
        members += list(zip(self.hulls, self.inputs, self.outputs))
        # the connections, as libcosim declares them: (instance, output) -> (instance, input)
        self.connections = [Connection(self.env.name, fmu_name, sid, ENVIRONMENT_VARIABLES[k])
                            for sid in self.ids for fmu_name, k in zip(env_names, env_index)]
        self.autopilots: list[ModelInstance] = []
        self._ap_in = np.zeros((n, len(AUTOPILOT_INPUTS)))
        self._ap_out = np.zeros((n, len(AUTOPILOT_OUTPUTS)))
        self.targets = self._ap_in[:, :2]
        self._ap_saved = []
        if autopilot:
            feedback = ("heading", "u", "r")  # what a PID autopilot reads of its hull
            for k, (sid, vessel) in enumerate(ships):
                ap = ModelInstance(fmus_dir() / "autopilot_pid.fmu", f"{sid}.autopilot")
                ap.require(AUTOPILOT_INPUTS + AUTOPILOT_OUTPUTS, "autopilot")
                ap.set_parameters(autopilot_parameters(vessel))
                ap.initialize()
                self._ap_saved.append(ap.save_state())
                self.autopilots.append(ap)
                members.append((ap, ap.port(AUTOPILOT_INPUTS, buffer=self._ap_in[k]),
                                ap.port(AUTOPILOT_OUTPUTS, buffer=self._ap_out[k])))
                self.connections += [Connection(sid, x, ap.name, x) for x in feedback]
                self.connections += [Connection(ap.name, out, sid, cmd) for out, cmd
                                     in zip(AUTOPILOT_OUTPUTS, HULL_COMMANDS)]
        self.algorithm = Stepper(members, routes_of(members, self.connections))
        self.environment = np.zeros(len(ENVIRONMENT_VARIABLES))
        self.environment[ENVIRONMENT_VARIABLES.index("wave_period")] = 8.0
        self.observers: list[Observer] = []
        self.manipulators: list[Manipulator] = []
        self._saved: list[OrderedDict] = [OrderedDict() for _ in self.hulls]
        self.time = 0.0
        self.step_count = 0

    @property
    def n_ships(self) -> int:
        return len(self.ids)

    def add_observer(self, observer: Observer) -> None:
        self.observers.append(observer)

    def add_manipulator(self, manipulator: Manipulator) -> None:
        self.manipulators.append(manipulator)

    # -- episodes ---------------------------------------------------------------------------
    def reset(self, starts: Sequence[dict[str, float]], seed: int = 0) -> None:
        """New episode: ``starts[k]`` are hull parameters (pose, speed, revolutions)."""
        if len(starts) != self.n_ships:
            raise ValueError(f"reset needs {self.n_ships} starts, got {len(starts)}")
        env = self.env
        env.reset()
        params = dict(self.config.environment.parameters)
        if self._has_seed:
            params.setdefault("seed", seed % 2**31)
        env.set_parameters(params)
        env.initialize()
        self.env_out.read()
        for k, (hull, start) in enumerate(zip(self.hulls, starts)):
            key = tuple(sorted(start.items()))
            cache = self._saved[k]
            if key in cache:
                cache.move_to_end(key)
                hull.restore_state(cache[key])
            else:
                hull.reset()
                hull.set_parameters(start)
                hull.initialize()
                cache[key] = hull.save_state()
                if len(cache) > _CACHE:
                    hull.free_state(cache.popitem(last=False)[1])
            self.outputs[k].read()
        for ap, saved in zip(self.autopilots, self._ap_saved):
            ap.restore_state(saved)
        self.time = 0.0
        self.step_count = 0
        self.environment[self._env_index] = self.env_out.values
        # first commands: rudder amidships, the start revolutions; targets: hold course/speed
        self.commands[:, 0] = 0.0
        self.commands[:, 1] = self.states[:, 7]
        self.mooring[:] = 0.0
        self._ap_out[:] = self.commands
        self.targets[:, 0] = self.states[:, 3]
        self.targets[:, 1] = self.states[:, 2]
        for role in (*self.manipulators, *self.observers):
            role.on_reset(self)

    # -- stepping ---------------------------------------------------------------------------
    def step(self, n: int = 1, manipulators: Sequence[Manipulator] | None = None) -> None:
        """``n`` communication steps of every instance (one C call). ``manipulators``: the
        ones that act before it (default: all), e.g. only the Control layer between two
        Sailing decisions."""
        self.manipulate(manipulators)
        if n == 1:
            self.algorithm.step(self.step_size)
        else:
            self.algorithm.run(n, self.step_size)
        self.stepped(n)

    # a vector environment steps many executions' algorithms in one C call
    # (:class:`~ilfas_cosim.fmi.stepper.StepperBatch`): :meth:`step` in its two halves
    def manipulate(self, manipulators: Sequence[Manipulator] | None = None) -> None:
        """What :meth:`step` does before the algorithm steps: the manipulators act."""
        for m in self.manipulators if manipulators is None else manipulators:
            m.before_step(self)

    def stepped(self, n: int) -> None:
        """What :meth:`step` does after the algorithm stepped ``n`` times: time,
        environment vector, observers."""
        self.step_count += n
        self.time = self.step_count * self.step_size
        self.environment[self._env_index] = self.env_out.values
        for o in self.observers:
            o.after_step(self)

    def close(self) -> None:
        for k, hull in enumerate(self.hulls):
            for saved in self._saved[k].values():
                hull.free_state(saved)
            self._saved[k].clear()
            hull.close()
        for ap, saved in zip(self.autopilots, self._ap_saved):
            ap.free_state(saved)
            ap.close()
        self._ap_saved = []
        self.env.close()

    def __enter__(self) -> Execution:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
