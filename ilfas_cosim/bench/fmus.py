"""FMU stepping cost: our model instances vs fmpy's documented calls vs libcosimpy.

Every contender steps the same built FMUs (``n`` hulls + the ``wind`` plug-in, whose two
outputs feed every hull) with 0.1 s communication steps. Rounds are interleaved
(A, B, C, A, B, C, ...) so machine noise hits all contenders alike; medians are reported.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..fmi.instance import ModelInstance
from ..fmi.presets import get_preset
from ..fmi.spec import load_spec
from ..fmi.stepper import Stepper
from ..paths import fmus_dir, plugins_dir

STEP = 0.1
HULL_INPUTS = ("rudder_cmd", "propeller_cmd", "current_north", "current_east", "wind_speed",
               "wind_from", "wave_height", "wave_period", "wave_from")
HULL_OUTPUTS = ("north", "east", "heading", "u", "v", "r", "rudder", "propeller")
ENV_OUTPUTS = ("wind_speed", "wind_from")


def _start(k: int) -> dict[str, float]:
    vessel = get_preset("autonomous_ship")
    return vessel.start_parameters(100.0 * k, 0.0, 0.0)


class PortsLoop:
    """Our :class:`ModelInstance`/:class:`Port` path driven from Python (3 calls per hull)."""

    def __init__(self, n_hulls: int) -> None:
        self.env = ModelInstance(plugins_dir() / "wind.fmu", "env")
        self.env.initialize()
        self.env_out = self.env.port(ENV_OUTPUTS)
        self.hulls, self.ins, self.outs = [], [], []
        revs = get_preset("autonomous_ship").service_revs
        for k in range(n_hulls):
            h = ModelInstance(fmus_dir() / "hull_mmg.fmu", f"hull{k}")
            h.set_parameters(_start(k))
            h.initialize()
            p = h.port(HULL_INPUTS)
            p.values[:] = [0.05, revs, 0, 0, 0, 0, 0, 8.0, 0]
            self.hulls.append(h)
            self.ins.append(p)
            self.outs.append(h.port(HULL_OUTPUTS))

    def run(self, steps: int) -> None:
        env, env_out, triples = self.env, self.env_out, list(zip(self.hulls, self.ins, self.outs))
        for _ in range(steps):
            env.do_step(STEP)
            wind = env_out.read()
            for hull, inp, out in triples:
                inp.values[4:6] = wind
                inp.write()
                hull.do_step(STEP)
                out.read()

    def close(self) -> None:
        for h in self.hulls:
            h.close()
        self.env.close()


class OursLoop(PortsLoop):
    """The same instances and ports stepped by the C :class:`Stepper`: one call per step."""

    def __init__(self, n_hulls: int) -> None:
        super().__init__(n_hulls)
        members = [(self.env, None, self.env_out)]
        members += list(zip(self.hulls, self.ins, self.outs))
        routes = [(0, i, 1 + k, HULL_INPUTS.index(name))
                  for k in range(n_hulls) for i, name in enumerate(ENV_OUTPUTS)]
        self.stepper = Stepper(members, routes)

    def run(self, steps: int) -> None:
        step = self.stepper.step
        for _ in range(steps):
            step(STEP)


class FmpyLoop:
    """fmpy's documented ``setReal``/``doStep``/``getReal`` (new ctypes arrays per call)."""

    def __init__(self, n_hulls: int) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        def make(path: Path, name: str,
                 params: dict[str, float]) -> tuple[FMU2Slave, dict[str, int]]:
            md = read_model_description(str(path))
            slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                              modelIdentifier=md.coSimulation.modelIdentifier,
                              instanceName=name)
            vrs = {v.name: v.valueReference for v in md.modelVariables}
            slave.instantiate()
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
            if params:
                slave.setReal([vrs[k] for k in params], list(params.values()))
            slave.exitInitializationMode()
            return slave, vrs

        self.env, ev = make(plugins_dir() / "wind.fmu", "env", {})
        self.env_vr = [ev[n] for n in ENV_OUTPUTS]
        revs = get_preset("autonomous_ship").service_revs
        self.hulls = []
        for k in range(n_hulls):
            slave, hv = make(fmus_dir() / "hull_mmg.fmu", f"hull{k}", _start(k))
            self.hulls.append((slave, [hv[n] for n in HULL_INPUTS], [hv[n] for n in HULL_OUTPUTS],
                               [0.05, revs, 0, 0, 0, 0, 0, 8.0, 0]))
        self.t = 0.0

    def run(self, steps: int) -> None:
        for _ in range(steps):
            self.env.doStep(self.t, STEP)
            wind = self.env.getReal(self.env_vr)
            for slave, vin, vout, values in self.hulls:
                values[4:6] = wind
                slave.setReal(vin, values)
                slave.doStep(self.t, STEP)
                slave.getReal(vout)
            self.t += STEP

    def close(self) -> None:
        for slave, *_ in self.hulls:
            slave.terminate()
            slave.freeInstance()
        self.env.terminate()
        self.env.freeInstance()


class LibcosimLoop:
    """libcosimpy (OSP libcosim): the same FMUs connected in one execution, looped in C++."""

    def __init__(self, n_hulls: int) -> None:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
        from libcosimpy.CosimSlave import CosimLocalSlave

        log_output_level(CosimLogLevel.ERROR)
        self.execution = CosimExecution.from_step_size(step_size=int(STEP * 1e9))
        hv = {v.name: v.value_reference for v in load_spec(fmus_dir() / "hull_mmg").variables}
        ev = {v.name: v.value_reference for v in load_spec(plugins_dir() / "wind").variables}
        env = self.execution.add_local_slave(
            CosimLocalSlave(fmu_path=str(plugins_dir() / "wind.fmu"), instance_name="env"))
        revs = get_preset("autonomous_ship").service_revs
        for k in range(n_hulls):
            h = self.execution.add_local_slave(
                CosimLocalSlave(fmu_path=str(fmus_dir() / "hull_mmg.fmu"), instance_name=f"h{k}"))
            for name, value in {**_start(k), "rudder_cmd": 0.05, "propeller_cmd": revs}.items():
                self.execution.real_initial_value(h, hv[name], float(value))
            for name in ENV_OUTPUTS:
                self.execution.connect_real_variables(env, ev[name], h, hv[name])
        # an observer that reads every hull output each step, as our loop does
        self.observer = CosimObserver.create_last_value()
        self.execution.add_observer(self.observer)

    def run(self, steps: int) -> None:
        self.execution.step(step_count=steps)

    def close(self) -> None:
        del self.execution


@dataclass
class Figure:
    name: str
    us_per_step: float  # whole co-simulation step (all hulls + env)
    n_hulls: int

    @property
    def us_per_ship_step(self) -> float:
        return self.us_per_step / self.n_hulls


def _time(fn: Callable[[int], None], steps: int) -> float:
    t0 = time.perf_counter()
    fn(steps)
    return (time.perf_counter() - t0) / steps * 1e6


def measure(n_hulls: int, steps: int = 2000, rounds: int = 5,
            contenders: tuple[str, ...] = ("ours", "ports", "fmpy", "libcosim")) -> list[Figure]:
    makers = {"ours": OursLoop, "ports": PortsLoop, "fmpy": FmpyLoop,
              "libcosim": LibcosimLoop}
    loops = {}
    for name in contenders:
        try:
            loops[name] = makers[name](n_hulls)
        except ImportError:
            continue
    samples: dict[str, list[float]] = {n: [] for n in loops}
    for loop in loops.values():
        loop.run(100)  # warm up
    for _ in range(rounds):
        for name, loop in loops.items():
            samples[name].append(_time(loop.run, steps))
    for loop in loops.values():
        loop.close()
    return [Figure(n, statistics.median(s), n_hulls) for n, s in samples.items()]


def measure_resets(repeats: int = 2000) -> dict[str, float]:
    """Microseconds per episode reset of one hull: restore state, reset + init, new instance."""
    vessel = get_preset("autonomous_ship")
    params = vessel.start_parameters(0.0, 0.0, 0.0)
    hull = ModelInstance(fmus_dir() / "hull_mmg.fmu", "reset-bench")
    hull.set_parameters(params)
    hull.initialize()
    saved = hull.save_state()
    t0 = time.perf_counter()
    for _ in range(repeats):
        hull.restore_state(saved)
    restore = (time.perf_counter() - t0) / repeats * 1e6
    t0 = time.perf_counter()
    for _ in range(repeats):
        hull.reset()
        hull.set_parameters(params)
        hull.initialize()
    reinit = (time.perf_counter() - t0) / repeats * 1e6
    hull.free_state(saved)
    hull.close()
    n_new = max(20, repeats // 50)
    t0 = time.perf_counter()
    for k in range(n_new):
        h = ModelInstance(fmus_dir() / "hull_mmg.fmu", f"new{k}")
        h.set_parameters(params)
        h.initialize()
        h.close()
    new = (time.perf_counter() - t0) / n_new * 1e6
    return {"restore_state": restore, "reset_and_initialize": reinit, "new_instance": new}


def report(quick: bool = False) -> str:
    """The benchmark table, ratios first."""
    steps = 300 if quick else 2000
    rounds = 3 if quick else 7
    lines = ["## FMU stepping (0.1 s steps, hull_mmg x N + wind plug-in)", ""]
    rows = []
    for n in (1, 9):
        figs = {f.name: f for f in measure(n, steps=steps, rounds=rounds)}
        ours = figs["ours"].us_per_step
        line = f"- {n} hull(s) + env: ours {ours:.1f} us/step"
        for key, label in (("ports", "Python-driven ports"), ("fmpy", "fmpy documented calls"),
                           ("libcosim", "libcosimpy")):
            if key in figs:
                line += f", {label} {figs[key].us_per_step / ours:.2f}x slower"
        rows.append(line)
        for f in figs.values():
            rows.append(f"    {f.name:9s} {f.us_per_step:8.1f} us per step  "
                        f"{f.us_per_ship_step:6.2f} us per ship-step")
    lines += rows
    if not quick:
        target = [f for f in measure(9, steps=steps, rounds=rounds, contenders=("ours",))][0]
        ok = "meets" if target.us_per_step <= 35.0 else "misses"
        lines.append(f"- target: 9 hulls + env <= 35 us/step: {target.us_per_step:.1f} us ({ok})")
    resets = measure_resets(300 if quick else 2000)
    lines += ["", "## Episode reset of one hull", ""]
    base = resets["restore_state"]
    for name, us in resets.items():
        lines.append(f"- {name:22s} {us:9.2f} us  ({us / base:7.1f}x restore_state)")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    print(report())
