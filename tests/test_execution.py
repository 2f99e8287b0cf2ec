"""The execution: PID autopilot instances in the loop, external control, roles, plug-in maps
(including an environment FMU built outside this code base with pythonfmu)."""

import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ilfas_cosim.config import load_config
from ilfas_cosim.cosim.autopilot import autopilot_parameters
from ilfas_cosim.cosim.execution import Execution, Manipulator, Observer
from ilfas_cosim.fmi.instance import ModelInstance
from ilfas_cosim.fmi.presets import get_preset
from ilfas_cosim.paths import fmus_dir, project_root

SHIP = get_preset("autonomous_ship")


def _execution(config=None, ships=1, autopilot=True) -> Execution:
    cfg = config or load_config()
    ex = Execution(cfg, [(f"s{k}", SHIP) for k in range(ships)], autopilot=autopilot)
    ex.reset([SHIP.start_parameters(-500.0 + 200 * k, 0.0, 0.0) for k in range(ships)])
    return ex


def test_autopilot_fmu_computes_the_documented_law():
    ap = ModelInstance(fmus_dir() / "autopilot_pid.fmu", "ap")
    params = autopilot_parameters(SHIP)
    ap.set_parameters(params)
    ap.initialize()
    inp = ap.port(["target_speed", "target_heading", "heading", "u", "r"])
    out = ap.port(["rudder_cmd", "propeller_cmd"])
    # heading error across north (350 deg -> 10 deg) wraps to +20 deg, not -340
    inp.write([3.0, math.radians(10), math.radians(350), 2.5, 0.001])
    ap.do_step(0.1)
    rudder, revs = out.read()
    err = math.radians(20)
    expect = params["heading_gain"] * (err - params["derivative_time"] * 0.001)
    assert rudder == pytest.approx(min(expect, params["rudder_max"]), rel=1e-12)
    n = params["revs_per_speed"] * 3.0 + params["speed_gain"] * 0.5  # speeding up
    assert revs == pytest.approx(min(n, params["propeller_max"]), rel=1e-12)
    # limits: a large error saturates the rudder, a crash stop saturates astern
    inp.write([0.0, 0.0, math.radians(90), 4.0, 0.0])
    ap.do_step(0.1)
    rudder, revs = out.read()
    assert rudder == pytest.approx(-params["rudder_max"])
    assert revs == pytest.approx(max(-params["brake_gain"] * 4.0, params["propeller_min"]))
    ap.close()


def test_autopilot_in_the_loop_turns_to_the_target_and_holds_speed():
    ex = _execution()
    u0 = ex.states[0, 3]
    ex.targets[0] = (u0, math.radians(45))
    for _ in range(240):  # 240 s, about 10 L/U
        ex.step(10)
    heading_err = (ex.states[0, 2] - math.radians(45) + math.pi) % (2 * math.pi) - math.pi
    assert abs(math.degrees(heading_err)) < 1.0
    assert abs(ex.states[0, 5]) < 0.01  # settled, not still swinging
    assert ex.states[0, 3] == pytest.approx(u0, rel=0.03)  # speed lost in the turn regained
    # the hull received the autopilot's commands (routed, one step later)
    assert abs(ex.commands[0, 0]) <= SHIP.parameters["rudder_max"]
    assert ex.commands[0, 1] > 0
    ex.close()


def test_autopilot_brakes_astern_and_stops_the_ship_on_zero_target_speed():
    ex = _execution()
    ex.targets[0, 0] = 0.0
    ex.step(20)
    assert ex.commands[0, 1] < 0.0  # astern to brake
    start = ex.states[0, :2].copy()
    for _ in range(60):
        ex.step(100)  # 600 s
    assert abs(ex.states[0, 3]) < 0.05  # stopped, not going astern
    assert abs(ex.commands[0, 1]) < 0.5
    travelled = np.hypot(*(ex.states[0, :2] - start))
    assert travelled < 8 * SHIP.length  # stopping distance of a few lengths
    ex.close()


def test_external_control_writes_commands_directly():
    ex = _execution(autopilot=False)
    assert not ex.autopilots
    ex.commands[0] = (0.3, ex.states[0, 7])
    for _ in range(30):
        ex.step(10)
    assert ex.states[0, 6] == pytest.approx(0.3, abs=1e-6)  # rudder reached the command
    assert ex.states[0, 5] > 0.005  # turning to starboard
    ex.close()


def test_step_n_equals_n_single_steps_and_reset_replays():
    a, b = _execution(ships=3), _execution(ships=3)
    for ex in (a, b):
        ex.targets[:, 1] = [0.3, -0.2, 0.1]
    a.step(25)
    for _ in range(25):
        b.step()
    assert a.states.tobytes() == b.states.tobytes() and a.time == pytest.approx(b.time)
    first = a.states.copy()
    a.reset([SHIP.start_parameters(-500.0 + 200 * k, 0.0, 0.0) for k in range(3)])
    a.targets[:, 1] = [0.3, -0.2, 0.1]
    a.step(25)
    assert a.states.tobytes() == first.tobytes()  # restored FMU states replay bit for bit
    a.close()
    b.close()


class _Count(Observer, Manipulator):
    def __init__(self):
        self.resets = self.before = self.after = 0

    def on_reset(self, execution):
        self.resets += 1

    def before_step(self, execution):
        self.before += 1
        execution.targets[:, 0] = 0.0  # a manipulator acts on the inputs

    def after_step(self, execution):
        assert execution.time > 0
        self.after += 1


def test_observers_and_manipulators_are_called_in_order():
    ex = _execution()
    role = _Count()
    ex.add_manipulator(role)
    ex.add_observer(role)
    ex.reset([SHIP.start_parameters(0.0, 0.0, 0.0)])
    for _ in range(5):
        ex.step(10)
    assert (role.resets, role.before, role.after) == (2, 5, 5)
    assert (ex.targets[:, 0] == 0.0).all()
    ex.close()


def test_environment_vector_follows_the_plugin_through_the_default_names(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[environment]\nfmu = "plugins/tide.fmu"\n[environment.parameters]\n'
                   'amplitude = 1.0\nflood_towards = 1.5708\nperiod = 44714.0\nphase = 1.5708\n')
    ex = _execution(load_config(cfg))
    ex.step(10)
    assert ex.environment[1] > 0.5  # current_east
    ex.close()


# --------------------------------------------------------------------------- third-party FMU


@pytest.fixture(scope="module")
def pythonfmu_tide(tmp_path_factory) -> Path:
    """The example plug-in of docs/plugins.md, built with pythonfmu (not by this project)."""
    pytest.importorskip("pythonfmu")
    src = project_root() / "examples" / "pythonfmu_tide"
    work = tmp_path_factory.mktemp("pythonfmu")
    shutil.copy(src / "ThirdPartyTide.py", work)
    shutil.copy(src / "config.toml", work)
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", "ThirdPartyTide.py"],
                   cwd=work, check=True, capture_output=True)
    assert (work / "ThirdPartyTide.fmu").is_file()
    return work


def test_a_pythonfmu_plugin_with_other_names_works_through_the_map(pythonfmu_tide):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(pythonfmu_tide / "ThirdPartyTide.fmu")) == []
    cfg = load_config(pythonfmu_tide / "config.toml")
    assert cfg.environment.map == {"current_north": "Current.vN", "current_east": "Current.vE"}
    calm = _execution(load_config())
    tide = _execution(cfg)
    for ex in (calm, tide):
        for _ in range(60):
            ex.step(10)
    assert tide.environment[1] == pytest.approx(0.8)  # Speed = 0.8 towards east
    assert tide.environment[0] == pytest.approx(0.0, abs=1e-12)
    drift = tide.states[0, 1] - calm.states[0, 1]
    assert 35.0 < drift < 0.8 * 60  # ramped in over 10 s, then 0.8 m/s
    calm.close()
    tide.close()


def test_a_pythonfmu_plugin_unmapped_is_a_one_line_error(pythonfmu_tide, tmp_path):
    from ilfas_cosim.errors import ConfigError, ModelError

    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[environment]\nfmu = "{pythonfmu_tide / "ThirdPartyTide.fmu"}"\n')
    with pytest.raises(ModelError, match=r"provides none of current_north.*\[environment.map\]"):
        _execution(load_config(cfg))
    cfg.write_text(f'[environment]\nfmu = "{pythonfmu_tide / "ThirdPartyTide.fmu"}"\n'
                   '[environment.map]\ncurrent_north = "Current.north"\n')
    with pytest.raises(ConfigError, match="no output 'Current.north'; its outputs are "
                                        "Current.vE, Current.vN"):
        _execution(load_config(cfg))


def test_a_misspelt_plugin_parameter_fails_at_construction(pythonfmu_tide, tmp_path):
    from ilfas_cosim.errors import ConfigError

    cfg = tmp_path / "c.toml"
    cfg.write_text((pythonfmu_tide / "config.toml").read_text()
                   .replace('fmu = "ThirdPartyTide.fmu"',
                            f'fmu = "{pythonfmu_tide / "ThirdPartyTide.fmu"}"')
                   .replace("Speed = 0.8", "Speeed = 0.8"))
    with pytest.raises(ConfigError, match="no parameter 'Speeed'.*its parameters: Ramp, Speed"):
        _execution(load_config(cfg))


def test_the_example_config_runs_the_sailing_env_from_any_folder(pythonfmu_tide, monkeypatch):
    # the example config has no [world] section: its default map resolves to the project's
    from ilfas_cosim.envs import HarbourSailingEnv

    monkeypatch.chdir(pythonfmu_tide.parent)
    env = HarbourSailingEnv(config=pythonfmu_tide / "config.toml")
    env.reset(seed=0)
    for _ in range(20):
        env.step([1, 1])
    assert env.sim.execution.environment[1] == pytest.approx(0.8)
    env.close()


def test_connections_are_declared_by_name_and_resolved_to_the_routes():
    from ilfas_cosim.config import ENVIRONMENT_VARIABLES
    from ilfas_cosim.cosim.execution import Connection, routes_of
    from ilfas_cosim.errors import ModelError

    config = load_config()
    vessel = get_preset("ferry")
    with Execution(config, [("a", vessel), ("b", vessel)]) as ex:
        names = {(c.source, c.output, c.target, c.input) for c in ex.connections}
        env = [c for c in ex.connections if c.source == "environment"]
        assert {c.target for c in env} == {"a", "b"}
        assert {c.input for c in env} <= set(ENVIRONMENT_VARIABLES) and len(env) % 2 == 0
        assert ("a", "heading", "a.autopilot", "heading") in names
        assert ("b.autopilot", "rudder_cmd", "b", "rudder_cmd") in names
        assert ("a.autopilot", "propeller_cmd", "b", "propeller_cmd") not in names
        members = [(ex.env, None, ex.env_out), *zip(ex.hulls, ex.inputs, ex.outputs)]
        # a route by index copies exactly the named variables
        (src, i, dst, j), = routes_of(members, [Connection("a", "u", "b", "mooring")])
        assert (members[src][0].name, members[src][2].names[i]) == ("a", "u")
        assert (members[dst][0].name, members[dst][1].names[j]) == ("b", "mooring")
        with pytest.raises(ModelError, match="output 'speed' of 'a'"):
            routes_of(members, [Connection("a", "speed", "b", "mooring")])
        with pytest.raises(ModelError, match="model instance 'c'"):
            routes_of(members, [Connection("a", "u", "c", "mooring")])
        with pytest.raises(ModelError, match="two model instances are named 'a'"):
            routes_of([*members, members[1]], [])
