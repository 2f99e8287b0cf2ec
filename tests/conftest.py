import pytest

from ilfas_cosim.fmi.build import build_all


@pytest.fixture(scope="session", autouse=True)
def built_fmus():
    """Build every FMU once (a no-op when they are up to date)."""
    return build_all()


_REAR_END = """
name = "rear_end"
description = "A ship holding 3 m/s behind a tug doing 1 m/s in the outbound lane"
[own]
start = [0.0, -75.0, 180.0]
speed = 3.0
goal = "offshore_south"
[[cases]]
index = 1
name = "slow_tug"
vessel = "tug"
ships = 1
start = [-250.0, -75.0, 180.0]
goal = "offshore_south"
[[cases.events]]
index = 1
name = "channel"
waypoint = [-1400.0, -75.0]
actions = [{ action = "Speed", speed = 1.0 }]
"""


@pytest.fixture()
def rear_end_case(tmp_path):
    """A case file outside the project's cases/ folder in which the own ship, holding its
    speed (policy ``keep``), runs into the stern of a slower tug: an overtaking collision."""
    path = tmp_path / "elsewhere" / "rear_end.toml"
    path.parent.mkdir()
    path.write_text(_REAR_END)
    return path
