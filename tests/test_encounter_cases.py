"""Encounter cases: targets placed by how they meet the own ship sail that meeting, maps
come from the case file, and a target that cannot be placed is one clear line."""

import math

import numpy as np
import pytest

from ilfas_cosim.cases.files import load_case_file, parse_case_file
from ilfas_cosim.cases.plan import realise
from ilfas_cosim.config import load_config
from ilfas_cosim.cosim.orders import KEEP
from ilfas_cosim.cosim.world import load_harbour
from ilfas_cosim.envs.traffic import CaseTraffic
from ilfas_cosim.errors import ConfigError

OWN = """
name = "{name}"
map = "open_sea.geojson"
[own]
start = [-2000.0, 0.0, 0.0]
speed = 3.0
goal = [1500.0, 0.0]
"""
TARGET = """
[[targets]]
name = "{name}"
vessel = "ferry"
{placement}
cpa = {cpa}
tcpa = {tcpa}
avoid = false
collide_with_targets = false
"""


@pytest.fixture(scope="module")
def harbour():
    return load_harbour(load_config().world.map)


def _case(tmp_path, harbour, targets, name="enc"):
    text = OWN.format(name=name) + "".join(TARGET.format(**t) for t in targets)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return load_case_file(path, harbour)


def _sail_keep(case_file, seed=0):
    """Every ship holds course and speed; (time, centre distance own-target) per decision."""
    cfg = load_config(overrides={"simulation": {"max_time": 1500.0}})
    traffic = CaseTraffic(case_file, cfg)
    sim = traffic.sim
    obs = traffic.reset(seed)
    times, dist = [0.0], [sim.geometry.distance[0, 1:].copy()]
    while sim.active[0]:
        actions = traffic.neighbour_actions(obs)
        actions[0] = KEEP
        obs, _, _ = sim.step(actions)
        times.append(sim.execution.time)
        dist.append(sim.geometry.distance[0, 1:].copy())
    sim.close()
    return np.array(times), np.array(dist)


@pytest.mark.parametrize("placement, cpa", [
    ('type = "head-on"\ncourse = 180.0\nspeed_ratio = 1.0', 400.0),
    ('type = "crossing from starboard"\ncourse = 270.0\nspeed_ratio = 1.0', 300.0),
    ('type = "crossing from port"\ncourse = 60.0\nspeed_ratio = 1.2', -300.0),
    ('type = "overtaking"\ncourse = 0.0\nspeed_ratio = 0.5', 250.0),
    ('type = "overtaken"\ncourse = 5.0\nspeed_ratio = 1.6', -250.0),
    ('bearing = 45.0\nspeed_ratio = 1.0', 300.0),
])
def test_a_target_held_on_course_meets_the_own_ship_at_the_cpa_and_tcpa_asked(
        tmp_path, harbour, placement, cpa):
    cf = _case(tmp_path, harbour, [{"name": "t", "placement": placement, "cpa": cpa,
                                    "tcpa": 500.0}])
    t, d = _sail_keep(cf)
    k = int(np.argmin(d[:, 0]))
    assert abs(d[k, 0] - abs(cpa)) <= 0.05 * abs(cpa), (d[k, 0], cpa)
    assert abs(t[k] - 500.0) <= 5.0 + 3.0, t[k]  # 5 s, plus half... one decision's sampling


def test_the_cpa_sign_says_on_which_side_the_target_passes(tmp_path, harbour):
    for cpa, side in ((300.0, 1), (-300.0, -1)):
        cf = _case(tmp_path, harbour, [{"name": "t", "placement": 'course = 270.0',
                                        "cpa": cpa, "tcpa": 500.0}])
        scenario, _ = realise(cf, np.random.default_rng(0))
        own, target = scenario.ships[0], scenario.ships[1]
        # at the TCPA, own is 1500 m north of its start; the target's course is due west
        at_cpa = np.array(target.start[:2]) + 500.0 * target.speed * np.array([0.0, -1.0])
        own_at = np.array(own.start[:2]) + np.array([1500.0, 0.0])
        assert np.sign(at_cpa[1] - own_at[1]) == side  # east of own: starboard


def test_ranges_are_drawn_per_episode_and_the_seed_repeats_them(tmp_path, harbour):
    cf = _case(tmp_path, harbour, [{"name": "t",
                                    "placement": 'type = ["head-on", "crossing from port"]',
                                    "cpa": "[-200.0, 200.0]", "tcpa": "[300.0, 600.0]"}])
    starts = [realise(cf, np.random.default_rng([s, 1]))[0].ships[1].start for s in range(8)]
    assert len({s for s in starts}) == 8
    again = realise(cf, np.random.default_rng([3, 1]))[0].ships[1].start
    assert again == starts[3]


def test_targets_that_do_not_collide_with_targets_pass_through_each_other(tmp_path, harbour):
    cf = _case(tmp_path, harbour, [
        {"name": "a", "placement": "course = 90.0", "cpa": 600.0, "tcpa": 500.0},
        {"name": "b", "placement": "course = 270.0", "cpa": 600.0, "tcpa": 500.0}])
    t, d = _sail_keep(cf)
    cfg = load_config(overrides={"simulation": {"max_time": 1500.0}})
    traffic = CaseTraffic(cf, cfg)
    # both targets meet at one point 600 m off own's track, crossing each other there
    traffic.reset(0)
    assert traffic.sim.outcome[1] is None and traffic.sim.outcome[2] is None
    traffic.sim.close()
    assert d[:, 0].min() > 500.0 and d[:, 1].min() > 500.0


def test_a_case_file_sails_on_the_map_it_names(tmp_path, harbour):
    cf = _case(tmp_path, harbour, [{"name": "t", "placement": "course = 180.0", "cpa": 300.0,
                                    "tcpa": 500.0}])
    assert cf.harbour.source.name == "open_sea.geojson"
    assert not cf.harbour.obstacles


@pytest.mark.parametrize("placement, cpa, tcpa, words", [
    ("course = 180.0", 9000.0, 500.0, "off the map"),
    ("course = 180.0\nspeed_ratio = 5.0", 0.0, 500.0, "more than a ferry makes"),
    ("course = 180.0", 0.0, 5000.0, "after the own ship reaches its goal"),
    ('type = "head-on"\ncourse = 90.0', 0.0, 500.0, "not head-on"),
    ("course = 0.0\nspeed_ratio = 1.0", 0.0, 500.0, "sail with the own ship"),
    ('type = "sideways"', 0.0, 500.0, "no encounter type"),
    ("speed = 2.0", 0.0, 500.0, "give a type, a course or a bearing"),
])
def test_a_target_that_cannot_be_placed_is_one_line_naming_case_ship_and_value(
        tmp_path, harbour, placement, cpa, tcpa, words):
    with pytest.raises(ConfigError) as e:
        _case(tmp_path, harbour, [{"name": "crosser", "placement": placement, "cpa": cpa,
                                   "tcpa": tcpa}])
    msg = str(e.value)
    assert "\n" not in msg and words in msg and "enc.toml" in msg and "crosser" in msg, msg


def test_an_own_ship_starting_away_from_its_goal_is_one_line(tmp_path, harbour):
    """Targets are placed against the own ship holding its start heading: one pointing away
    from the goal would meet them on a course it never sails."""
    text = OWN.format(name="backwards").replace("[-2000.0, 0.0, 0.0]", "[-2000.0, 0.0, 180.0]")
    text += TARGET.format(name="t", placement='type = "head-on"\ncourse = 180.0\n'
                          'speed_ratio = 1.0', cpa=300.0, tcpa=400.0)
    path = tmp_path / "backwards.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_case_file(path, harbour)
    msg = str(e.value)
    assert "\n" not in msg and "backwards.toml" in msg and "heading 180" in msg
    assert "goal lies at bearing 0" in msg


def test_a_target_starting_on_land_is_refused_on_the_harbour_chart(tmp_path, harbour):
    text = """
name = "land"
[own]
start = [-1000.0, 1000.0, 0.0]
speed = 3.0
goal = [300.0, 1000.0]
[[targets]]
name = "t"
course = 180.0
cpa = 0.0
tcpa = 300.0
"""
    with pytest.raises(ConfigError, match="on land"):
        parse_case_file(text, tmp_path / "land.toml", harbour)


def test_every_imazu_situation_places_its_targets_on_one_point(harbour):
    for k in range(1, 23):
        cf = load_case_file(f"imazu/imazu_{k:02d}", harbour)
        scenario, _ = realise(cf, np.random.default_rng(0))
        own = scenario.ships[0]
        meet = np.array(own.start[:2]) + 600.0 * own.speed * np.array(
            [math.cos(own.start[2]), math.sin(own.start[2])])
        for ship in scenario.ships[1:]:
            u = np.array([math.cos(ship.start[2]), math.sin(ship.start[2])])
            assert np.allclose(np.array(ship.start[:2]) + 600.0 * ship.speed * u, meet,
                               atol=1e-6)
        assert 1 <= len(scenario.ships) - 1 <= 3


def test_an_imazu_situation_runs_over_the_bus_on_open_sea_and_replays_bit_for_bit(
        tmp_path, capsys):
    from ilfas_cosim.cli import main

    config = tmp_path / "config.toml"
    config.write_text(f'[simulation]\nmax_time = 300.0\n[recording]\ndir = '
                      f'"{tmp_path / "rec"}"\n')
    assert main(["run", "--case", "imazu/imazu_05", "--config", str(config),
                 "--policy", "keep"]) == 0
    f = next((tmp_path / "rec").glob("*-imazu_05-*/imazu_05-ep0000.mcap"))
    png = tmp_path / "ep.png"
    assert main(["replay", str(f), "--verify", "--render", str(png)]) == 0
    out = capsys.readouterr().out
    assert "verified: all 100 steps of 3 ships equal bit for bit" in out
    assert "target_1" in out and "target_2" in out and png.read_bytes()[:4] == b"\x89PNG"


def test_the_published_env_sails_an_encounter_case_on_its_map():
    import gymnasium as gym

    import ilfas_cosim  # noqa: F401  (registers the ids)

    env = gym.make("ilfas/HarbourSailing-v0", case="imazu/imazu_02")
    obs, info = env.reset(seed=0)
    sim = env.unwrapped.sim
    assert sim.harbour.source.name == "open_sea.geojson" and sim.ids == ["own", "target_1"]
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs.shape == env.observation_space.shape and not terminated
    env.close()


def test_targets_are_placed_against_the_own_mission_the_episode_drew(tmp_path, harbour):
    text = OWN.format(name="alt") + """
[[own.alternatives]]
start = [0.0, -2000.0, 90.0]
speed = 3.0
goal = [0.0, 1500.0]
""" + TARGET.format(name="t", placement='type = "head-on"\ncourse = 180.0', cpa=0.0,
                    tcpa=400.0)
    path = tmp_path / "alt.toml"
    path.write_text(text)
    cf = load_case_file(path, harbour)
    for mission in (0, 1):
        scenario, _ = realise(cf, np.random.default_rng(0), mission=mission)
        own, target = scenario.ships[0], scenario.ships[1]
        u = np.array([math.cos(own.start[2]), math.sin(own.start[2])])
        meet = np.array(own.start[:2]) + 400.0 * own.speed * u
        v = np.array([math.cos(target.start[2]), math.sin(target.start[2])])
        assert np.allclose(np.array(target.start[:2]) + 400.0 * target.speed * v, meet)
