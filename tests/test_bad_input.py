"""Bad input: one clear line naming the FMU/variable, never a traceback, nothing lost."""

import math
import re
import shutil
import subprocess
import sys

import pytest

from ilfas_cosim import native
from ilfas_cosim.cli import main
from ilfas_cosim.errors import BuildError, ConfigError, ModelCallError, ModelError
from ilfas_cosim.fmi import build as fmubuild
from ilfas_cosim.fmi.instance import ModelInstance
from ilfas_cosim.fmi.presets import get_preset
from ilfas_cosim.paths import fmus_dir, plugins_dir, project_root

HULL = fmus_dir() / "hull_mmg.fmu"


def test_unknown_preset_lists_the_known_ones():
    with pytest.raises(ConfigError, match="unknown vessel preset 'trawler'.*fishing_boat"):
        get_preset("trawler")


def test_missing_fmu_file_is_one_line_from_the_cli(capsys, tmp_path):
    assert main(["fmus", "validate", str(tmp_path / "none.fmu")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "does not exist" in err and "none.fmu" in err


def test_a_file_that_is_no_fmu_is_a_validation_problem_not_a_traceback(capsys, tmp_path):
    junk = tmp_path / "junk.fmu"
    junk.write_text("not a zip")
    assert main(["fmus", "validate", str(junk)]) == 1
    out = capsys.readouterr().out
    assert "junk.fmu: 1 problem(s)" in out and "not a readable FMU" in out


@pytest.mark.parametrize("args, words", [
    (["run", "--case", "inward_2", "--seed", "-1"], "--seed must be >= 0, got -1"),
    (["eval", "--case", "inward_2", "--seed", "-3"], "--seed must be >= 0, got -3"),
    (["train", "--seed", "-2", "--out", "{tmp}/t"], "--seed must be >= 0, got -2"),
    (["train", "--envs", "0", "--out", "{tmp}/t"], "--envs must be >= 1, got 0"),
    (["train", "--rollout", "0", "--out", "{tmp}/t"], "--rollout must be >= 1, got 0"),
    (["run", "--case", "{tmp}/nowhere.toml"], "nowhere.toml does not exist; give a case"),
    (["run", "--case", "inward_2", "--control", "{tmp}/none.pt"], "control train"),
    (["run", "--case", "inward_2", "--policy", "{tmp}/none.pt"], "runs/<name>/sailing.pt"),
    (["eval", "--suite", "imazoo"], "known suites: "),
    (["eval", "--suite", "imazu", "--episodes", "3"], "--suite fixes its episodes"),
    (["eval", "--suite", "imazu", "--render", "{tmp}/no/where"], "no folder"),
])
def test_bad_run_and_eval_arguments_are_one_line(args, words, tmp_path, capsys):
    assert main([a.replace("{tmp}", str(tmp_path)) for a in args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and words in err[0]
    assert not (tmp_path / "t").exists()


def test_cli_errors_never_show_a_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "ilfas_cosim.cli", "fmus", "validate",
                           str(tmp_path / "x.fmu")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and proc.stderr.startswith("error: ")


def test_corrupt_fmu_file_is_named(tmp_path):
    bad = tmp_path / "broken.fmu"
    bad.write_bytes(b"this is not a zip archive")
    with pytest.raises(ModelError, match="broken.fmu cannot be read"):
        ModelInstance(bad, "x")


def test_fmu_without_a_required_variable_names_it():
    with ModelInstance(plugins_dir() / "calm.fmu", "env") as calm:
        with pytest.raises(ModelError, match="calm.fmu lacks variable.*rudder_cmd.*hull"):
            calm.require(["north", "rudder_cmd"], "hull")
        with pytest.raises(ModelError, match="calm.fmu.*no variable 'heading'"):
            calm.port(["heading"])


@pytest.mark.parametrize("name,value,message", [
    ("L", -7.0, "parameter 'L' = -7.0 is outside its range"),
    ("mass", math.nan, "parameter 'mass' = nan is outside its range"),
    ("Lpp", 7.0, "has no parameter 'Lpp'"),
    ("north", 1.0, "'north' is an output"),
    ("B", "wide", "'B' = 'wide' is not a number"),
])
def test_bad_parameters_name_the_fmu_and_variable(name, value, message):
    with ModelInstance(HULL, "ship") as hull:
        with pytest.raises(ConfigError, match=message) as err:
            hull.set_parameters({name: value})
        assert "hull_mmg.fmu" in str(err.value)


def test_fmu_itself_rejects_nan_inputs_with_its_own_message():
    with ModelInstance(HULL, "ship") as hull:
        hull.initialize()
        with pytest.raises(ModelCallError) as err:
            hull.port(["rudder_cmd"]).write([math.nan])
    assert err.value.function == "fmi2SetReal"
    assert "rudder_cmd = nan is outside" in str(err.value) and "'ship'" in str(err.value)


def test_inconsistent_parameters_fail_initialisation_with_the_fmu_message():
    with ModelInstance(HULL, "ship") as hull:
        hull.set_parameters({"L": 5.0, "B": 6.0})
        with pytest.raises(ModelCallError, match="fmi2ExitInitializationMode.*B = 6 m is larger"):
            hull.initialize()


def test_failed_do_step_quotes_the_fmu_log():
    with ModelInstance(HULL, "ship") as hull:
        hull.initialize()
        hull.do_step(0.1)
        with pytest.raises(ModelCallError) as err:
            hull.do_step(0.0)
    text = str(err.value)
    assert "instance 'ship': fmi2DoStep returned fmi2Error at t = 0.1 s" in text
    assert "step size 0 must be positive" in text


def test_missing_compiler_says_what_to_install(monkeypatch):
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(native.shutil, "which", lambda name: None)
    with pytest.raises(BuildError, match="no C compiler found.*install"):
        native.find_compiler()


@pytest.fixture
def scratch_home(tmp_path, monkeypatch):
    """A project copy with the calm plug-in only, to break and rebuild safely."""
    root = project_root()
    shutil.copytree(root / "fmus" / "common", tmp_path / "fmus" / "common")
    shutil.copytree(root / "plugins" / "calm", tmp_path / "plugins" / "calm",
                    ignore=shutil.ignore_patterns("*.fmu"))
    monkeypatch.setenv("ILFAS_HOME", str(tmp_path))
    return tmp_path


def test_missing_or_stale_fmus_are_built_on_demand(scratch_home):
    fmu = scratch_home / "plugins" / "calm.fmu"
    assert not fmu.exists()
    with ModelInstance(fmu, "env") as env:  # built because missing
        env.initialize()
    first = fmu.stat().st_mtime_ns
    source = scratch_home / "plugins" / "calm" / "model.c"
    source.write_text(source.read_text() + "\n/* edited */\n")
    assert fmubuild.source_for(fmu).is_stale()
    fmubuild.ensure_built(fmu)  # rebuilt because its sources changed
    assert fmu.stat().st_mtime_ns != first
    assert not fmubuild.source_for(fmu).is_stale()


def test_a_failed_compile_names_the_file_and_the_error(scratch_home, capsys):
    source = scratch_home / "plugins" / "calm" / "model.c"
    source.write_text(source.read_text().replace("return 0; }", "return undefined_thing; }"))
    assert main(["fmus", "build", "calm"]) == 2
    err = capsys.readouterr().err
    assert "compiling" in err and "model.c" in err and "undefined_thing" in err
    assert not (scratch_home / "plugins" / "calm.fmu").exists()  # nothing half-written


CASE = """name = "c"
[own]
start = [-1500.0, 0.0, 0.0]
speed = {speed}
goal = "offshore_south"
[[cases]]
index = 1
name = "x"
vessel = "tug"
ships = {ships}
start = [-1000.0, 500.0, {heading}]
spacing = 50.0
goal = [-1000.0, 900.0]
"""


@pytest.mark.parametrize("what, make, words", [
    ("config", lambda d: d / "folder", "is a folder"),
    ("config", lambda d: _write(d / "c.toml", b"[simulation]\nstep = 0.1 # \xff\xfe\n"),
     "is not UTF-8 text"),
    ("config", lambda d: _write(d / "c.toml", b"[sensors]\nlidar_rays = -4\n"),
     "lidar_rays = -4 must be >= 1"),
    ("config", lambda d: _write(d / "c.toml", b"[sensors]\ntracked_ships = -1\n"),
     "tracked_ships = -1 must be >= 0"),
    ("config", lambda d: _write(d / "c.toml", b"[simulation]\nmax_time = -5\n"),
     "needs max_time > 0"),
    ("config", lambda d: _write(d / "c.toml", b"[simulation]\nstep = 1e-300\n"),
     "step >= 0.001 s"),
    ("config", lambda d: _write(d / "c.toml", b"a = " + b"[" * 20000 + b"]" * 20000 + b"\n"),
     "nested too deep"),
    ("case", lambda d: _write(d / "c.toml", CASE.format(speed=-50, ships=1, heading=0)
                              .encode()), "own.speed: must be 0 to"),
    ("case", lambda d: _write(d / "c.toml", CASE.format(speed=1e9, ships=1, heading=0)
                              .encode()), "own.speed: must be 0 to"),
    ("case", lambda d: _write(d / "c.toml", CASE.format(speed=1, ships=1, heading="nan")
                              .encode()), "must be finite numbers"),
    ("case", lambda d: _write(d / "c.toml", CASE.format(speed=1, ships=100000, heading=0)
                              .encode()), "ships: must be 1 to 64"),
    ("case", lambda d: _write(d / "c.toml", b"name = \"c\" # \xff\n"), "is not UTF-8 text"),
    ("curriculum", lambda d: _write(d / "u.toml", b'name = "u"\n[[stages]]\nname = "a"\n'
                                    b'cases = { inward_2 = 1.0 }\n[[stages]]\nname = "a"\n'
                                    b'cases = { route_only = 1.0 }\n'), "used twice"),
    ("curriculum", lambda d: _write(d / "u.toml", b'name = 5\n[[stages]]\nname = "a"\n'
                                    b'cases = { inward_2 = 1.0 }\n'), "name must be a string"),
])
def test_bad_files_are_one_line_naming_them(tmp_path, what, make, words):
    from ilfas_cosim.cases.curriculum import load_curriculum
    from ilfas_cosim.cases.files import load_case_file
    from ilfas_cosim.config import load_config
    from ilfas_cosim.cosim.world import load_harbour

    (tmp_path / "folder").mkdir()
    path = make(tmp_path)
    with pytest.raises(ConfigError) as e:
        if what == "config":
            load_config(path)
        elif what == "case":
            load_case_file(path, load_harbour(load_config().world.map))
        else:
            load_curriculum(path)
    msg = str(e.value)
    assert "\n" not in msg and words in msg and str(path.name) in msg, msg


def _write(path, data: bytes):
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("text, words", [
    (b"[bus]\nlisten = 5\n", "[bus] listen must be a list of strings"),
    (b'[bus]\nlisten = "tcp/127.0.0.1:0"\n', "[bus] listen must be a list of strings"),
    (b'[bus]\nconnect = ["localhost"]\n', "is no zenoh endpoint"),
])
def test_bad_bus_endpoints_are_one_line_before_any_node_starts(tmp_path, text, words):
    from ilfas_cosim.config import load_config

    cfg = _write(tmp_path / "c.toml", text)
    with pytest.raises(ConfigError, match=re.escape(words)):
        load_config(cfg)


def test_a_binary_map_is_one_line(tmp_path):
    from ilfas_cosim.cosim.world import load_harbour

    with pytest.raises(ConfigError, match="is not UTF-8 text"):
        load_harbour(_write(tmp_path / "m.geojson", b"\x89PNG\r\n\x1a\n\xff\xfe"))


def test_a_checkpoint_without_its_network_size_is_refused_before_any_node_starts(tmp_path,
                                                                                capsys):
    import torch

    from ilfas_cosim.policies import SHIPPED

    data = torch.load(SHIPPED, map_location="cpu", weights_only=True)
    del data["hidden"]
    bad = tmp_path / "no_hidden.pt"
    torch.save(data, bad)
    assert main(["run", "--case", "inward_2", "--policy", str(bad), "--no-record"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no 'hidden'" in err[0] and "no_hidden.pt" in err[0], err


@pytest.mark.parametrize("args", [
    ["train", "--out", "{blocked}/run", "--steps", "64"],
    ["control", "train", "--out", "{blocked}/ctl", "--steps", "64"],
    ["control", "retrain", "recordings", "--out", "{blocked}/ctl.pt"],
    ["run", "--case", "inward_2", "--config", "{config}"],
])
def test_an_output_folder_that_cannot_be_written_is_one_line_before_any_work(
        tmp_path, capsys, args):
    blocked = tmp_path / "a_file"  # a folder inside a file: unwritable even for root
    blocked.write_text("not a folder")
    config = tmp_path / "config.toml"
    config.write_text(f'[recording]\ndir = "{blocked}/rec"\n')
    argv = [a.format(blocked=blocked, config=config) for a in args]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot write there" in err and str(blocked) in err
    assert not (tmp_path / "runs").exists()
