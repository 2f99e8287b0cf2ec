"""The Gymnasium and PettingZoo environments: API conformance, seeding, plug-in swap."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test

import ilfas_cosim.envs  # noqa: F401 - registers the id
from ilfas_cosim.config import load_config
from ilfas_cosim.envs import HarbourSailingEnv, parallel_env
from ilfas_cosim.errors import ConfigError
from ilfas_cosim.paths import project_root


def test_gymnasium_env_passes_check_env():
    env = gym.make("ilfas/HarbourSailing-v0").unwrapped
    check_env(env, skip_render_check=True)
    env.close()


def test_parallel_env_passes_pettingzoo_api_and_seed_tests():
    env = parallel_env(case="demo_traffic")
    parallel_api_test(env, num_cycles=30)
    parallel_seed_test(lambda: parallel_env(case="demo_traffic"))


def _trajectory(env_kwargs, seed, actions):
    env = HarbourSailingEnv(**env_kwargs)
    obs, _ = env.reset(seed=seed)
    rows = [obs]
    for a in actions:
        obs, *_ = env.step(a)
        rows.append(obs)
    states = env.sim.execution.states.copy()
    env.close()
    return np.array(rows), states


def test_same_seed_and_actions_give_identical_trajectories():
    actions = np.random.default_rng(0).integers(0, 3, (40, 2))
    a, sa = _trajectory({}, 5, actions)
    b, sb = _trajectory({}, 5, actions)
    assert a.tobytes() == b.tobytes() and sa.tobytes() == sb.tobytes()


def test_swapping_calm_for_tide_in_the_config_alone_changes_the_drift(tmp_path):
    text = (project_root() / "config.toml").read_text()
    tide = tmp_path / "tide.toml"
    tide.write_text(text.replace('fmu = "plugins/calm.fmu"', 'fmu = "plugins/tide.fmu"')
                    .replace("[environment.parameters]",
                             "[environment.parameters]\namplitude = 1.0\nflood_towards = 1.5708"))
    keep = np.ones((30, 2), int)
    _, calm_states = _trajectory({"config": load_config()}, 1, keep)
    _, tide_states = _trajectory({"config": load_config(tide)}, 1, keep)
    drift_east = tide_states[:, 1] - calm_states[:, 1]
    assert (drift_east > 20.0).all()  # ~1 m/s towards east for 30 s


def test_render_gives_an_rgb_picture():
    env = HarbourSailingEnv(render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    env.close()
    assert img.ndim == 3 and img.shape[2] == 3 and img.std() > 0


def test_bad_config_and_scenario_are_one_line_errors(tmp_path):
    bad = tmp_path / "c.toml"
    bad.write_text('[environment]\nfmu = "plugins/nothing.fmu"\n')
    from ilfas_cosim.errors import ModelError
    with pytest.raises(ModelError, match="nothing.fmu does not exist"):
        HarbourSailingEnv(config=load_config(bad))
    bad.write_text('[environment]\nfmu = "plugins/calm.fmu"\n[environment.map]\n'
                   'current_north = "Current.vN"\n')
    with pytest.raises(ConfigError, match="no output 'Current.vN'"):
        HarbourSailingEnv(config=load_config(bad))
    bad.write_text('[simulation]\nstepp = 0.1\n')
    with pytest.raises(ConfigError, match="unknown key 'stepp'"):
        load_config(bad)
    case = tmp_path / "land.toml"
    case.write_text('[[ships]]\nid = "own"\nstart = [2000.0, 0.0, 0.0]\ngoal = "berth_1"\n')
    with pytest.raises(ConfigError, match="on land or a structure"):
        HarbourSailingEnv(case=case)


def _hold_course(env, decisions: int):
    """Keep speed and heading (seed 0) until the episode ends or ``decisions`` pass; the last
    step's reward, whether it terminated, and its info."""
    env.reset(seed=0)
    for _ in range(decisions):
        _, reward, terminated, truncated, info = env.step([1, 1])
        if terminated or truncated:
            break
    env.close()
    return reward, terminated, info


def _paying_only(tmp_path, case, **terms) -> HarbourSailingEnv:
    """An env on ``case`` whose reward is ``terms`` alone (``[rewards]`` of a config written
    for the test; progress and the step cost off), so one term's pay reads off each step."""
    cfg = tmp_path / "rewards.toml"
    cfg.write_text("[rewards]\n" + "".join(
        f"{k} = {v!r}\n" for k, v in ({"progress": 0.0, "step": 0.0} | terms).items()))
    return HarbourSailingEnv(case=case, config=str(cfg))


def test_leaving_the_map_is_paid_as_a_failure_not_a_free_way_out(tmp_path):
    case = tmp_path / "off.toml"  # 60 m inside the southern edge, steaming south at 3 m/s
    case.write_text('[[ships]]\nid = "own"\nstart = [-1940.0, 0.0, 180.0]\nspeed = 3.0\n'
                    'goal = "berth_1"\n')
    reward, terminated, info = _hold_course(_paying_only(tmp_path, case, close_quarters=0.0),
                                            20)
    assert terminated and info["outcome"] == "left_map"
    assert reward == pytest.approx(-10.0)  # the collision penalty of the default config


def test_observation_tracks_the_nearest_ships_in_the_body_frame():
    from ilfas_cosim.cosim.geometry import TRACK_FEATURES
    from ilfas_cosim.envs.observation import TRACKS_START

    env = HarbourSailingEnv(case="demo_traffic")
    env.reset(seed=2)
    sim = env.sim
    for _ in range(5):
        obs, *_ = sim.step(np.ones((len(sim.ids), 2), int))
    assert np.abs(sim.geometry.velocity).max() > 1.0  # ships are moving
    st, tracks = sim.execution.states, sim.tracker.estimates
    o = TRACKS_START
    for i in range(len(sim.ids)):
        rel = tracks[:, :2] - st[i, :2]
        d = np.hypot(rel[:, 0], rel[:, 1])
        d[i] = np.inf
        h = st[i, 2]
        for slot, j in enumerate(np.argsort(d)[:min(sim.k, len(sim.ids) - 1)]):
            f = obs[i, o + slot * TRACK_FEATURES: o + (slot + 1) * TRACK_FEATURES]
            ahead = rel[j, 0] * np.cos(h) + rel[j, 1] * np.sin(h)
            starboard = -rel[j, 0] * np.sin(h) + rel[j, 1] * np.cos(h)
            np.testing.assert_allclose(f[:2], [ahead / 1000, starboard / 1000], atol=1e-6)
            c, s = np.cos(st[i, 2]), np.sin(st[i, 2])
            own_v = np.array([st[i, 3] * c - st[i, 4] * s, st[i, 3] * s + st[i, 4] * c])
            rv = tracks[j, 2:] - own_v  # calm water: over ground = through the water
            np.testing.assert_allclose(f[2:4], [rv[0] * c + rv[1] * s, -rv[0] * s + rv[1] * c],
                                       atol=1e-4)
            assert f[4] * 1000 <= d[j] + 1e-3  # CPA never exceeds the present distance
            assert f[6] == 1.0
    env.close()


def test_control_actions_are_changed_orders_counted_and_penalised(tmp_path):
    env = _paying_only(tmp_path, "route_only", control_action=-1.0)
    env.reset(seed=0)
    rewards = [env.step(a)[1] for a in ([1, 1], [0, 1], [0, 2])]
    assert rewards == [0.0, -1.0, -2.0]
    sim = env.sim
    m, top = sim.metrics, float(sim.max_speed[0])
    assert (m.speed_actions[0], m.steering_actions[0]) == (2, 1)
    for _ in range(100):  # order full speed
        if sim.target_speed[0] >= top:
            break
        env.step([0, 1])
    assert sim.target_speed[0] == top
    counted = int(m.speed_actions[0])
    # "speed up" at full speed changes no order: no control action, no penalty
    assert [env.step(a)[1] for a in ([0, 1], [0, 1], [0, 0])] == [0.0, 0.0, -1.0]
    assert (m.speed_actions[0], m.steering_actions[0]) == (counted, 2)
    assert env.step([2, 1])[1] == -1.0 and m.speed_actions[0] == counted + 1
    env.close()


def test_a_helm_order_the_other_way_from_the_last_one_is_a_reversal_and_paid_for(tmp_path):
    env = _paying_only(tmp_path, "route_only", helm_reversal=-1.0, route_heading=0.0,
                       close_quarters=0.0)
    env.reset(seed=0)
    # port, port, keep, starboard (reversal, over a kept heading), port (reversal), speed
    # up (no turn), port (the same way as the last turn)
    orders = ([1, 0], [1, 0], [1, 1], [1, 2], [1, 0], [0, 1], [1, 0])
    assert [env.step(a)[1] for a in orders] == [0.0, 0.0, 0.0, -1.0, -1.0, 0.0, 0.0]
    m = env.sim.metrics.summary(0)
    assert (m["steering_actions"], m["helm_reversals"]) == (5, 2)  # eval reports both
    env.reset(seed=1)  # a new episode has no last order
    assert env.step([1, 2])[1] == 0.0
    env.close()


def test_collision_risk_is_the_cpa_tcpa_alarm_of_the_worst_encounter():
    from ilfas_cosim.envs.risk import collision_risk

    # ship 0 steams north at 2 m/s; ship 1 meets it head-on 200 m ahead at 2 m/s (TCPA 50 s,
    # CPA 0); ship 2 lies 50 m abroad of ship 3, both stopped; ship 4 passes 150 m off
    position = np.array([[0.0, 0.0], [200.0, 0.0], [5000.0, 0.0], [5000.0, 50.0],
                         [-3000.0, 150.0]])
    velocity = np.array([[2.0, 0.0], [-2.0, 0.0], [0.0, 0.0], [0.0, 0.0], [-3.0, 0.0]])
    risk = collision_risk(position, velocity, cpa_limit=100.0, tcpa_limit=60.0)
    np.testing.assert_allclose(risk, [1.0 - 50.0 / 60.0, 1.0 - 50.0 / 60.0, 0.5, 0.5, 0.0])
    # further off, the same meeting is beyond the TCPA limit; drawing apart, no risk ahead
    position[1, 0] = 400.0
    assert collision_risk(position, velocity, 100.0, 60.0)[0] == 0.0
    velocity[1] = [3.0, 0.0]
    assert collision_risk(position, velocity, 100.0, 60.0)[0] == 0.0


def test_measured_between_hulls_a_long_ship_close_astern_of_a_tug_is_near_touching():
    from ilfas_cosim.envs.risk import collision_risk

    # a 72.4 m ship 55 m (centres) astern of a 22.8 m tug, same course and speed: 7.4 m of
    # water between circles of half a length round each
    position = np.array([[0.0, 0.0], [55.0, 0.0]])
    velocity = np.array([[2.0, 0.0], [2.0, 0.0]])
    centres = collision_risk(position, velocity, 100.0, 60.0)
    hulls = collision_risk(position, velocity, 100.0, 60.0, np.array([36.2, 11.4]))
    np.testing.assert_allclose(centres, [0.45, 0.45])
    np.testing.assert_allclose(hulls, [1 - 7.4 / 100, 1 - 7.4 / 100])
    # and the CPA too: closing at 1 m/s from 300 m, she will pass 60 m (centres) abeam of it
    position, velocity = np.array([[0.0, 0.0], [300.0, 60.0]]), np.array([[1.0, 0.0], [0.0, 0.0]])
    assert collision_risk(position, velocity, 100.0, 600.0)[0] == pytest.approx(0.4 * 0.5)
    assert collision_risk(position, velocity, 100.0, 600.0, np.array([36.2, 11.4]))[0] \
        == pytest.approx((1 - 12.4 / 100) * 0.5)


def test_a_slow_merge_into_a_ships_side_is_no_less_risky_than_sailing_alongside():
    from ilfas_cosim.envs.risk import collision_risk

    # both steam north at 2 m/s, 30 m abeam; in the second, ship 1 closes at 0.2 m/s
    # (CPA 0, TCPA 150 s: beyond the TCPA limit, so the alarm alone would call it safe)
    position = np.array([[0.0, 0.0], [0.0, 30.0]])
    parallel = collision_risk(position, np.array([[2.0, 0.0], [2.0, 0.0]]), 100.0, 60.0)
    merging = collision_risk(position, np.array([[2.0, 0.0], [2.0, -0.2]]), 100.0, 60.0)
    np.testing.assert_allclose(parallel, [0.7, 0.7])
    np.testing.assert_allclose(merging, [0.7, 0.7])
    # nearer, the same merge scores more: 10 m abeam, 1 - 10 / 100
    position[1, 1] = 10.0
    assert collision_risk(position, np.array([[2.0, 0.0], [2.0, -0.2]]), 100.0, 60.0)[0] \
        == pytest.approx(0.9)


def test_the_close_quarters_penalty_is_the_collision_risk_each_decision(tmp_path):
    from ilfas_cosim.envs.risk import collision_risk

    alarm = {"close_quarters": -1.0, "cpa_limit": 400.0, "tcpa_limit": 600.0}
    env = _paying_only(tmp_path, "inward_2", **alarm)
    env.reset(seed=0)
    sim, seen = env.sim, []
    for _ in range(40):
        reward = env.step([1, 1])[1]
        risk = collision_risk(sim.execution.states[:, :2],
                              np.stack([sim._vn, sim._ve], -1), 400.0, 600.0)[0]
        assert reward == pytest.approx(-risk, abs=1e-9)
        seen.append(risk)
    env.close()
    assert max(seen) > 0.0  # the inward ships did come within the alarm
    # measured between the hulls, the same decisions cost more
    env = _paying_only(tmp_path, "inward_2", **alarm, cpa_between_hulls=1.0)
    env.reset(seed=0)
    sim = env.sim
    for centres in seen:
        reward = env.step([1, 1])[1]
        hulls = collision_risk(sim.execution.states[:, :2], np.stack([sim._vn, sim._ve], -1),
                               400.0, 600.0, 0.5 * sim.length)[0]
        assert reward == pytest.approx(-hulls, abs=1e-9)
        assert hulls >= centres - 1e-9
    env.close()
    bad = tmp_path / "bad.toml"
    bad.write_text("[rewards]\ncpa_limit = 0.0\n")
    with pytest.raises(ConfigError, match=r"\[rewards\] cpa_limit = 0.0 must be > 0"):
        load_config(bad)
    bad.write_text("[rewards]\ncpa_between_hulls = -1.0\n")
    with pytest.raises(ConfigError, match=r"cpa_between_hulls = -1.0 must be between 0"):
        load_config(bad)


def test_an_encounter_is_named_as_the_collision_regulations_name_it():
    from ilfas_cosim.cosim.encounters import ENCOUNTERS, encounter

    north, east, south, west = (math.radians(a) for a in (0, 90, 180, 270))
    own = (0.0, 0.0)
    cases = [  # (other's position, own course, own speed, other's course, other's speed)
        ((100.0, 0.0), north, 3.0, north, 1.0, "overtaking"),  # a slower ship dead ahead
        ((80.0, 30.0), north, 3.0, math.radians(10), 1.0, "overtaking"),
        ((-100.0, 0.0), north, 1.0, north, 3.0, "overtaken"),  # coming up from astern
        ((-60.0, -60.0), north, 1.0, math.radians(20), 3.0, "overtaken"),  # abaft the beam
        ((100.0, 0.0), north, 2.0, south, 2.0, "head-on"),
        ((100.0, 10.0), north, 2.0, math.radians(190), 2.0, "head-on"),
        ((50.0, 50.0), north, 2.0, west, 2.0, "crossing from starboard"),  # own gives way
        ((50.0, -50.0), north, 2.0, east, 2.0, "crossing from port"),
        ((30.0, 60.0), north, 2.0, math.radians(300), 2.0, "crossing from starboard"),
        ((100.0, 0.0), north, 2.0, south, 0.1, "other stopped"),  # a ship lying still
        ((-100.0, 0.0), north, 0.0, north, 3.0, "own stopped"),
    ]
    for other, own_course, own_speed, course, speed, expected in cases:
        got = encounter(own, own_course, own_speed, other, course, speed)
        assert got == expected, (other, math.degrees(course), got)
        assert got in ENCOUNTERS
    # the same meeting seen from the other ship: overtaking <-> overtaken, sides swap
    assert encounter((100.0, 0.0), north, 1.0, own, north, 3.0) == "overtaken"
    assert encounter((50.0, 50.0), west, 2.0, own, north, 2.0) == "crossing from port"


def test_a_collision_tells_each_ship_how_it_came_about(rear_end_case):
    """The own ship holds 3 m/s into the stern of a tug doing 1 m/s: the Gym env's info says
    overtaking; the PettingZoo env tells the tug it was overtaken."""
    reward, _, info = _hold_course(HarbourSailingEnv(case=rear_end_case), 200)
    assert info["outcome"] == "collision" and reward < -5.0
    assert info["contact"]["with"] == "slow_tug_1"
    assert info["contact"]["encounter"] == "overtaking"
    penv = parallel_env(case=rear_end_case)
    penv.reset(seed=0)
    for _ in range(200):
        _, _, term, _, infos = penv.step({a: np.array([1, 1]) for a in penv.agents})
        if term.get("own"):
            break
    penv.close()
    assert infos["own"]["contact"]["encounter"] == "overtaking"
    tug = infos["slow_tug_1"]["contact"]
    assert (tug["with"], tug["encounter"]) == ("own", "overtaken")


def test_give_way_pays_a_starboard_order_and_charges_a_port_one_when_the_rules_ask(tmp_path):
    # Imazu 2: a ship crossing from starboard on a collision course, 10 minutes out; with
    # tcpa_limit 900 s the own ship is the give-way ship at risk from the first decision
    env = _paying_only(tmp_path, "imazu/imazu_02", give_way=1.0, close_quarters=0.0,
                       route_heading=0.0, tcpa_limit=900.0)
    env.reset(seed=0)
    assert [env.step(a)[1] for a in ([1, 2], [1, 1], [1, 0])] == [1.0, 0.0, -1.0]
    env.close()
    # Imazu 4: crossing from port, the own ship stands on: every order costs
    env = _paying_only(tmp_path, "imazu/imazu_04", stand_on=-1.0, close_quarters=0.0,
                       route_heading=0.0, tcpa_limit=900.0)
    env.reset(seed=0)
    assert [env.step(a)[1] for a in ([1, 1], [1, 2], [0, 1])] == [0.0, -1.0, -1.0]
    env.close()


def test_rule_breach_pays_each_encounter_the_judge_fails_at_the_episodes_end(tmp_path):
    from ilfas_cosim.envs.sailing import make_route_env

    case = tmp_path / "cross.toml"  # a crossing from starboard 150 m off: action is needed
    case.write_text('name = "cross"\nmap = "open_sea.geojson"\n[own]\nstart = [-600.0, 0.0, '
                    '0.0]\nspeed = 3.09\ngoal = [600.0, 0.0]\n[[targets]]\nname = "t"\n'
                    'vessel = "ferry"\ncourse = 270.0\ncpa = 150.0\ntcpa = 200.0\n'
                    'avoid = false\n')
    paid = {}
    for weight in (0.0, -1.0):
        cfg = tmp_path / f"rules{weight}.toml"
        cfg.write_text(f"[rewards]\nrule_breach = {weight}\n")
        env = make_route_env(case=str(case), config=str(cfg))
        env.reset(seed=0)
        rewards, info = [], {}
        while not info.get("outcome"):
            _, r, terminated, truncated, info = env.step([1, 1])  # hold course and speed
            rewards.append(r)
        paid[weight] = rewards[-1]
        env.close()
        assert info["outcome"] == "arrival"
    assert info["rule_breaches"] == 1  # rule 16: no substantial action (and inside the domain)
    assert paid[-1.0] == pytest.approx(paid[0.0] - 1.0)


@pytest.mark.parametrize("old, new", [("ilfas/HarborSailing-v0", "ilfas/HarbourSailing-v0"),
                                      ("ilfas/HarborSailingRoute-v0",
                                       "ilfas/HarbourSailingRoute-v0")])
def test_the_first_spelling_still_makes_the_environment_and_says_the_new_one(old, new):
    with pytest.warns(DeprecationWarning, match=new):
        env = gym.make(old, case="route_only")
    with gym.make(new, case="route_only") as same:
        first, _ = env.reset(seed=4)
        np.testing.assert_array_equal(first, same.reset(seed=4)[0])
        assert type(env.unwrapped) is type(same.unwrapped)
    env.close()
    with pytest.warns(DeprecationWarning, match=new):
        gym.make_vec(old, num_envs=2, case="route_only").close()


def test_the_first_spelling_of_the_class_is_the_class():
    with pytest.warns(DeprecationWarning, match="HarbourSailingEnv"):
        from ilfas_cosim.envs import HarborSailingEnv
    assert HarborSailingEnv is HarbourSailingEnv
    with pytest.raises(AttributeError):
        ilfas_cosim.envs.NoSuchEnv  # noqa: B018


def test_the_geometry_and_the_rule_metrics_observe_the_execution_once_a_decision():
    env = HarbourSailingEnv(case="inward_2")
    sim = env.sim
    ex = sim.execution
    assert ex.observers[:2] == [sim.geometry, sim.metrics]  # the geometry first: metrics read it
    env.reset(seed=3)
    assert np.isfinite(sim.metrics.min_distance[0, 1:]).all()  # sampled at the reset
    # one decision stepped in blocks, as a learned Control does: sampled at its end only
    env.step([1, 1])
    before = sim.metrics.channel_time.copy()
    third = sim.config.steps_per_decision // 3
    ex.step(third)
    ex.step(third)
    assert (sim.metrics.channel_time == before).all()  # mid-decision: nothing sampled
    ex.step(sim.config.steps_per_decision - 2 * third)
    grown = sim.metrics.channel_time - before
    in_lane = sim.metrics.in_channel & sim.active
    assert in_lane.any()  # ships in the channel: a sample mid-decision would have counted
    assert np.allclose(grown[in_lane], sim.config.simulation.decision_period)
    assert (grown[~in_lane] == 0).all()
    d = np.hypot(*(ex.states[0, :2] - ex.states[1, :2]))
    assert sim.geometry.distance[0, 1] == pytest.approx(d)  # the decision's end, sensed
    assert sim.metrics.min_distance[0, 1] <= d
    env.close()
