import pytest

from ilfas_cosim.fmi.build import build_all


@pytest.fixture(scope="session", autouse=True)
def built_fmus():
    """Build every FMU once (a no-op when they are up to date)."""
    return build_all()


_LANE_CASE = """
name = "{name}"
description = "The own ship at {own_speed} m/s and a tug at {tug_speed} m/s in the outbound lane"
[own]
start = [0.0, -75.0, 180.0]
speed = {own_speed}
goal = "offshore_south"
[[cases]]
index = 1
name = "{tug}"
vessel = "tug"
ships = 1
keep_clear = {keep_clear}
start = [{tug_north}, -75.0, 180.0]
goal = "offshore_south"
[[cases.events]]
index = 1
name = "channel"
waypoint = [-1400.0, -75.0]
actions = [{{ action = "Speed", speed = {tug_speed} }}]
"""


@pytest.fixture()
def lane_case(tmp_path):
    """Writes a case file outside the project's cases/ folder: the own ship and one tug
    (``<tug>_1``) on one track down the outbound lane."""
    def write(name: str, own_speed: float, tug: str, tug_north: float, tug_speed: float,
              keep_clear: bool = False):
        path = tmp_path / "elsewhere" / f"{name}.toml"
        path.parent.mkdir(exist_ok=True)
        path.write_text(_LANE_CASE.format(name=name, own_speed=own_speed, tug=tug,
                                          tug_north=tug_north, tug_speed=tug_speed,
                                          keep_clear=str(keep_clear).lower()))
        return path
    return write


@pytest.fixture()
def rear_end_case(lane_case):
    """The own ship, holding 3 m/s (policy ``keep``), runs into the stern of a tug doing
    1 m/s 250 m ahead: an overtaking collision."""
    return lane_case("rear_end", 3.0, "slow_tug", -250.0, 1.0)


@pytest.fixture()
def helm_order_weights(tmp_path):
    """Sailing weights of :func:`helm_orders_config`'s layout (untrained, seeded)."""
    import torch

    from ilfas_cosim.envs.observation import layout, obs_size
    from ilfas_cosim.models import checkpoint
    from ilfas_cosim.models.networks import SailingNet
    from tests.helm_orders import helm_orders_config

    plain = helm_orders_config()
    torch.manual_seed(1)
    net = SailingNet(obs_size(plain))
    path = tmp_path / "helm_orders.pt"
    checkpoint.save(path, {"layout": layout(plain), "hidden": net.hidden,
                           "model": net.state_dict()})
    return path
