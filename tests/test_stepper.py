"""The C stepping kernel gives exactly what stepping instances one by one gives."""

import math

import numpy as np
import pytest

from ilfas_cosim.errors import ModelCallError
from ilfas_cosim.fmi.instance import ModelInstance
from ilfas_cosim.fmi.presets import get_preset
from ilfas_cosim.fmi.stepper import Stepper
from ilfas_cosim.paths import fmus_dir, plugins_dir

INPUTS = ["rudder_cmd", "propeller_cmd", "wind_speed", "wind_from"]
OUTPUTS = ["north", "east", "heading", "u", "v", "r"]


def _setup(n):
    env = ModelInstance(plugins_dir() / "wind.fmu", "env")
    env.set_parameters({"seed": 4})
    env.initialize()
    vessel = get_preset("ferry")
    hulls = []
    for k in range(n):
        h = ModelInstance(fmus_dir() / "hull_mmg.fmu", f"h{k}")
        h.set_parameters(vessel.start_parameters(50.0 * k, 0.0, 0.3 * k))
        h.initialize()
        hulls.append(h)
    return env, hulls, vessel


def _steady_helm(n):
    """A Stepper of the wind env and ``n`` hulls with rudder and revolutions held, its
    hulls' output ports and every instance."""
    env, hulls, vessel = _setup(n)
    outs = [h.port(OUTPUTS) for h in hulls]
    ins = [h.port(INPUTS[:2]) for h in hulls]
    for p in ins:
        p.values[:] = [0.1, vessel.service_revs]
    return Stepper([(env, None, None), *zip(hulls, ins, outs)]), outs, [env, *hulls]


def test_stepper_matches_python_stepping_bit_for_bit():
    runs = []
    for use_stepper in (False, True):
        env, hulls, vessel = _setup(3)
        env_out = env.port(["wind_speed", "wind_from"])
        env_out.read()
        ins = [h.port(INPUTS) for h in hulls]
        outs = [h.port(OUTPUTS) for h in hulls]
        stepper = Stepper([(env, None, env_out), *zip(hulls, ins, outs)],
                          [(0, i, 1 + k, 2 + i) for k in range(3) for i in range(2)])
        rows = []
        for step in range(200):
            for k, p in enumerate(ins):
                p.values[:2] = [0.2 * math.sin(0.01 * step + k), vessel.service_revs]
            if use_stepper:
                stepper.step(0.1)
            else:
                wind = env_out.values.copy()  # outputs at t feed inputs at t (Jacobi)
                env.do_step(0.1)
                env_out.read()
                for h, p, o in zip(hulls, ins, outs):
                    p.values[2:4] = wind
                    p.write()
                    h.do_step(0.1)
                    o.read()
            rows.append(np.concatenate([o.values for o in outs]))
        runs.append(np.array(rows))
        assert all(h.time == pytest.approx(20.0) for h in hulls)
        for h in [env, *hulls]:
            h.close()
    assert runs[0].tobytes() == runs[1].tobytes()


def test_stepper_run_equals_repeated_steps():
    finals = []
    for many in (False, True):
        stepper, outs, _ = _steady_helm(2)
        if many:
            stepper.run(100, 0.1)
        else:
            for _ in range(100):
                stepper.step(0.1)
        finals.append(np.concatenate([o.values for o in outs]))
        assert stepper.time == pytest.approx(10.0)
    assert finals[0].tobytes() == finals[1].tobytes()


def test_stepper_reports_the_failing_instance_and_its_message():
    env, hulls, _ = _setup(2)
    stepper = Stepper([(env, None, None), *[(h, None, h.port(OUTPUTS)) for h in hulls]])
    with pytest.raises(ModelCallError) as err:
        stepper.step(-0.1)
    assert err.value.instance == "env" and err.value.function == "fmi2DoStep"
    assert "must be positive" in str(err.value)


def test_a_batch_of_steppers_at_their_own_times_steps_as_each_alone():
    """StepperBatch: one C call for several co-simulations (a vector env's episodes), each
    at its own time, gives what each Stepper.run gives alone; a failure names its instance."""
    from ilfas_cosim.fmi.stepper import StepperBatch

    def build(offset):
        stepper, outs, instances = _steady_helm(2)
        stepper.run(offset, 0.1)  # the episodes stand at different times
        return stepper, outs, instances

    alone, batched = [build(k) for k in (3, 7)], [build(k) for k in (3, 7)]
    for stepper, _, _ in alone:
        stepper.run(40, 0.1)
    batch = StepperBatch()
    batch.run([s for s, _, _ in batched], 25, 0.1)
    batch.run([s for s, _, _ in batched], 15, 0.1)
    for (_, a_outs, a_inst), (_, b_outs, b_inst) in zip(alone, batched):
        assert np.concatenate([o.values for o in a_outs]).tobytes() == \
            np.concatenate([o.values for o in b_outs]).tobytes()
        assert [i.time for i in a_inst] == [i.time for i in b_inst]
    with pytest.raises(ModelCallError) as err:
        batch.run([batched[1][0]], 1, -0.1)
    assert err.value.instance == "env" and err.value.function == "fmi2DoStep"
    for _, _, instances in alone + batched:
        for i in instances:
            i.close()
