"""docs/design.md is the contract of the names users rely on: it must name every config
key, FMU variable, bus key, recording topic and environment id the code defines, and no file of the
project may point outside the repository."""

import subprocess
from dataclasses import fields

from ilfas_cosim.bus.session import keys
from ilfas_cosim.config import _SECTIONS, ENVIRONMENT_VARIABLES
from ilfas_cosim.cosim.autopilot import AUTOPILOT_INPUTS, AUTOPILOT_OUTPUTS
from ilfas_cosim.cosim.execution import HULL_INPUTS, HULL_STATE
from ilfas_cosim.paths import project_root
from ilfas_cosim.recording.topics import ROS2

DOC = (project_root() / "docs" / "design.md").read_text()


def test_every_config_key_is_in_the_contract():
    for section, cls in _SECTIONS.items():
        row = next(line for line in DOC.splitlines() if line.startswith(f"| `[{section}]`"))
        for f in fields(cls):
            assert f"`{f.name}`" in row, f"[{section}] {f.name} missing from docs/design.md"


def test_every_fmu_variable_bus_key_and_topic_is_in_the_contract():
    for name in (*HULL_INPUTS, *HULL_STATE, *ENVIRONMENT_VARIABLES, *AUTOPILOT_INPUTS,
                 *AUTOPILOT_OUTPUTS):
        assert f"`{name}`" in DOC, name
    for key in keys("RUN").values():
        if key != "ilfas/RUN":
            tail = key.removeprefix("ilfas/RUN/").replace("*", "<name>" if "policy" in key
                                                           else "<node>")
            assert f"`{tail}`" in DOC, key
    for name in ROS2:
        assert f"`ilfas_msgs/msg/{name}`" in DOC, name


def test_every_registered_environment_id_is_in_the_contract():
    import ilfas_cosim
    from ilfas_cosim.envs.sailing import HarbourParallelEnv

    for env_id in ilfas_cosim._IDS:
        assert f"`{env_id}`" in DOC, env_id
    assert f"`{HarbourParallelEnv.metadata['name']}`" in DOC


def test_no_file_of_the_project_points_outside_it():
    files = subprocess.run(["git", "ls-files"], cwd=project_root(), capture_output=True,
                           text=True, check=True).stdout.split()
    for name in files:
        path = project_root() / name
        if path.suffix in (".png", ".pt", ".gif", ".mp4", ".fmu") or not path.is_file():
            continue
        text = path.read_text(errors="ignore")
        outside = ("shared" + "/DESIGN", "shared" + "/NOTES", "../" + "shared")  # not us
        assert not any(word in text for word in outside), name
