"""The case system: every shipped case runs to its end with the scripted follower, the
orchestrator's events, curricula promote and replay, and case files are validated."""

import math
import re

import numpy as np
import pytest

from ilfas_cosim.cases.curriculum import list_curricula, load_curriculum
from ilfas_cosim.cases.curriculum_run import CurriculumRun, Episode
from ilfas_cosim.cases.files import case_name, list_case_files, load_case_file
from ilfas_cosim.config import load_config
from ilfas_cosim.cosim.world import load_harbour
from ilfas_cosim.envs import HarbourSailingEnv
from ilfas_cosim.envs.traffic import CaseTraffic
from ilfas_cosim.errors import ConfigError

SLOW_DOWN = (2, 1)  # the own ship brakes and stays out of the way


@pytest.fixture(scope="module")
def harbour():
    return load_harbour(load_config().world.map)


def _run_case(name, harbour, seed=3, max_time=4000.0):
    cfg = load_config(overrides={"simulation": {"max_time": max_time}})
    traffic = CaseTraffic(load_case_file(name, harbour), cfg)
    sim = traffic.sim
    obs = traffic.reset(seed)
    track = [sim.execution.states.copy()]
    while sim.active[1:].any():
        actions = traffic.neighbour_actions(obs)
        actions[0] = SLOW_DOWN
        obs, _, _ = sim.step(actions)
        track.append(sim.execution.states.copy())
    return traffic, np.array(track)


def _window(events, ship, start_kind, end_kind):
    starts = [e.time for e in events if e.ship == ship and e.kind == start_kind]
    ends = [e.time for e in events if e.ship == ship and e.kind == end_kind]
    return list(zip(starts, ends))


# the harbour's case library: every case file whose neighbours follow cases (encounter
# targets sail straight past their meeting: tests/test_encounter_cases.py)
NEIGHBOUR_CASES = [case_name(p) for p in list_case_files()
                   if p.stem != "route_only" and "[[targets]]" not in p.read_text()]


@pytest.mark.parametrize("name", NEIGHBOUR_CASES)
def test_every_shipped_case_runs_to_its_end_with_the_follower(name, harbour):
    traffic, track = _run_case(name, harbour)
    sim, events = traffic.sim, traffic.orchestrator.events
    dt = sim.config.simulation.decision_period
    for plan in traffic.plans:
        k = sim.ids.index(plan.ship)
        assert sim.outcome[k] == "arrival", (plan.ship, sim.outcome[k])
        # waypoints visited in order, then the case's end
        reached = [e.event for e in events if e.ship == plan.ship and e.kind == "reached"]
        expected = [leg.event.index if leg.event else 0 for leg in plan.legs]
        assert reached == expected, plan.ship
        kinds = [e.kind for e in events if e.ship == plan.ship]
        assert kinds[0] == "start" and kinds[-1] == "finished"
        # Stay holds position within a few metres for its whole duration
        for t0, t1 in _window(events, plan.ship, "stay_start", "stay_end"):
            rows = track[round(t0 / dt):round(t1 / dt) + 1, k, :2]
            assert t1 - t0 >= min(s.duration for leg in plan.legs for s in leg.scripts) - 1e-6
            assert np.hypot(*(rows - rows[0]).T).max() < 3.0, plan.ship
        # Cycle stays within its bound (10 m) of its waypoint
        cycling = [leg for leg in plan.legs for s in leg.scripts if type(s).__name__ == "Cycle"]
        for (t0, t1), leg in zip(_window(events, plan.ship, "cycle_start", "cycle_end"), cycling):
            rows = track[round(t0 / dt):round(t1 / dt) + 1, k, :2]
            assert np.hypot(*(rows - leg.waypoint).T).max() <= leg.scripts[0].within, plan.ship
            swept = np.unwrap(np.arctan2(*(rows - leg.waypoint).T[::-1]))
            assert abs(swept[-1] - swept[0]) > 4 * math.pi  # it really circles
        # ships that use the channel keep to the starboard lane
        m = sim.metrics.summary(k)
        if m["channel_time"] > 30 and plan.case.start != "random" \
                and plan.case.vessel_name != "speedboat":
            assert m["lane_compliance"] >= 0.95, (plan.ship, m)
    # nobody touched anybody: every neighbour arrived, none collided or grounded
    assert all(o in (None, "arrival", "timeout") for o in sim.outcome)


def test_stay_and_cycle_events_are_reported(harbour):
    traffic, _ = _run_case("recreation_zone", harbour)
    kinds = {e.kind for e in traffic.orchestrator.events}
    assert {"start", "subgoal", "reached", "cycle_start", "cycle_end", "finished"} <= kinds
    traffic, _ = _run_case("inward_2", harbour)
    ev = [e for e in traffic.orchestrator.events if e.ship == "inbound_ferry_1"]
    assert [e.kind for e in ev if e.kind.startswith("stay")] == ["stay_start", "stay_end"]
    assert ev[-1].as_dict()["kind"] == "finished" and ev[-1].name == "berth"


def test_neighbour_observations_carry_their_sub_goal(harbour):
    # self-play: a neighbour's goal features point at its current waypoint, not its final goal
    cfg = load_config()
    traffic = CaseTraffic(load_case_file("inward_2", harbour), cfg)
    traffic.reset(0)
    k = traffic.sim.ids.index("inbound_ferry_1")
    np.testing.assert_allclose(traffic.sim.goals[k], [300.0, 75.0])
    assert traffic.sim.scripted.tolist() == [False, True, True]


def test_random_traffic_draws_new_ships_each_episode_and_replays_a_seed(harbour):
    cfg = load_config()
    traffic = CaseTraffic(load_case_file("random_4", harbour), cfg)
    def starts(seed):
        traffic.reset(seed)
        return [s.start for s in traffic.sim.scenario.ships]

    a, b, c = starts(1), starts(2), starts(1)
    assert a[1:] != b[1:] and a == c
    assert a[0] == b[0]  # the own ship's mission does not change
    for spec in traffic.sim.scenario.ships[1:]:
        assert not harbour.on_obstacle(np.array([spec.start[0]]), np.array([spec.start[1]]))[0]


def test_gym_env_on_a_case_drives_neighbours_with_the_follower():
    env = HarbourSailingEnv(case="inward_2")
    obs, _ = env.reset(seed=0)
    start = env.sim.execution.states[1:, :2].copy()
    for _ in range(60):
        obs, reward, terminated, truncated, info = env.step([1, 1])
    moved = np.hypot(*(env.sim.execution.states[1:, :2] - start).T)
    assert (moved > 150).all()  # the inward ships sail their case
    env.close()


# --------------------------------------------------------------------------- curricula


def test_shipped_curricula_load_and_name_existing_cases():
    names = {p.stem for p in list_curricula()}
    assert {"ilfas", "random"} <= names
    ilfas = load_curriculum("ilfas")
    assert [s.kind for s in ilfas.stages][:3] == ["global"] * 3
    assert "local" in [s.kind for s in ilfas.stages]
    assert ilfas.stages[0].window == 100 and ilfas.stages[0].threshold == 1.0
    assert load_curriculum("random").case_names() == ["random_4"]
    # sections 4.4 and 4.5 test traffic that no stage trains on
    assert not {"outward_4", "complex_8"} & set(ilfas.case_names())
    for name in names - {"ilfas_on_tests"}:  # nor in any curriculum but the one named so
        assert not {"outward_4", "complex_8"} & set(load_curriculum(name).case_names())


def test_curriculum_promotes_stage_by_stage_and_replays_at_its_share(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("""
name = "test"
[promotion]
window = 50
threshold = 0.9
replay = 0.25
[[stages]]
name = "a"
cases = { route_only = 1.0 }
replay = 0.0
[[stages]]
name = "b"
cases = { inward_2 = 1.0, outward_4 = 3.0 }
[[stages]]
name = "c"
kind = "local"
cases = { dock_standby = 1.0 }
""")
    run = CurriculumRun(load_curriculum(path), seed=4)
    # a fake learner that fails the first 400 episodes of every stage, then always succeeds
    while not run.finished:
        ep = run.next_episode()
        run.record(ep, success=run.stage_episodes >= 400)
    # it promoted exactly when a full window of successes followed the 400 failures:
    # stage a had no replays, stage b's count includes its replays
    assert len(run.promotions) == 3
    stage_a = [h for h in run.history if h[1] == 0]
    assert len(stage_a) == 400 + 45  # 90% of a 50-window after the failures
    own_b = [h for h in run.history if h[1] == 1 and not h[2]]
    assert len(own_b) == 445
    replays = [h for h in run.history if h[2]]
    later = [h for h in run.history if h[1] > 0]
    share = len(replays) / len(later)
    assert abs(share - 0.25) < 0.04, share
    # replays draw only from earlier stages' cases
    assert {h[0] for h in replays if h[1] == 1} == {"route_only"}
    assert {h[0] for h in replays if h[1] == 2} <= {"route_only", "inward_2", "outward_4"}
    # weights: outward_4 three times as often as inward_2 in stage b
    b = [h[0] for h in own_b]
    assert 2.2 < b.count("outward_4") / b.count("inward_2") < 4.0
    # replayed or later episodes never count for an earlier stage's window
    assert all(not h[2] for h in stage_a)


def _capped(tmp_path):
    """A curriculum whose first stage (window 10) gives up after 30 of its episodes."""
    path = tmp_path / "c.toml"
    path.write_text('[[stages]]\nname = "a"\ncases = { route_only = 1.0 }\nwindow = 10\n'
                    'max_episodes = 30\n[[stages]]\nname = "b"\ncases = { inward_2 = 1.0 }\n')
    return path


def test_curriculum_max_episodes_gives_up_on_a_stage(tmp_path):
    path = _capped(tmp_path)
    run = CurriculumRun(load_curriculum(path))
    for _ in range(30):
        run.record(run.next_episode(), success=False)
    assert run.stage == 1 and run.promotions == [30] and run.given_up == [0]
    # a resumed run still knows the stage was given up, not passed
    again = CurriculumRun(load_curriculum(path))
    again.load_state_dict(run.state_dict())
    assert again.given_up == [0] and again.stage == 1


def test_a_stage_that_passes_is_not_given_up(tmp_path):
    run = CurriculumRun(load_curriculum(_capped(tmp_path)))
    for _ in range(10):
        run.record(run.next_episode(), success=True)
    assert run.stage == 1 and run.promotions == [10] and run.given_up == []


def test_a_speed_range_is_drawn_per_episode_once_for_a_whole_column(tmp_path):
    from ilfas_cosim.cases.plan import realise

    config = load_config()
    harbour = load_harbour(config.world.map)
    fixed = load_case_file("outward_4", harbour)
    text = fixed.source.read_text().replace('{ action = "Speed", speed = 3.0 }',
                                            '{ action = "Speed", speed = 1.5, up_to = 3.5 }')
    assert "up_to" in text
    ranged = tmp_path / "outward_4_ranged.toml"
    ranged.write_text(text)
    cf = load_case_file(str(ranged), harbour)
    entrance = []
    for seed in range(30):
        scenario, plans = realise(cf, np.random.default_rng([seed, 1]))
        rear = [p for p in plans if p.case.name == "rear_pair"]
        assert len(rear) == 2
        first, second = (p.legs[0].speed for p in rear)
        assert first == second  # one draw for the case: the column keeps its spacing
        assert [s.speed for s in scenario.ships if s.id.startswith("rear_pair")] == [first] * 2
        assert rear[0].legs[1].speed == 2.0  # the next event's fixed Speed follows
        entrance.append(first)
    assert 1.5 <= min(entrance) < 2.0 and 3.0 < max(entrance) <= 3.5
    again, plans = realise(cf, np.random.default_rng([7, 1]))
    assert next(p for p in plans if p.case.name == "rear_pair").legs[0].speed == entrance[7]
    # a fixed speed draws nothing, so the shipped cases' episodes are what they were
    from ilfas_cosim.cases.actions import Speed

    rng = np.random.default_rng(3)
    state = rng.bit_generator.state
    assert Speed(speed=3.0).draw(rng) == 3.0 and rng.bit_generator.state == state


def test_the_own_ship_draws_one_of_its_missions_per_episode_and_the_seed_fixes_it():
    from ilfas_cosim.cases.plan import realise

    config = load_config()
    harbour = load_harbour(config.world.map)
    cf = load_case_file("route_only", harbour)
    assert len(cf.own.alternatives) >= 5
    drawn = {}
    for seed in range(40):
        scenario, _ = realise(cf, np.random.default_rng([seed, 1]))
        own = scenario.ships[0]
        drawn[seed] = (tuple(own.start), tuple(own.goal))
    assert len(set(drawn.values())) == 1 + len(cf.own.alternatives)  # every mission comes up
    again, _ = realise(cf, np.random.default_rng([7, 1]))
    assert (tuple(again.ships[0].start), tuple(again.ships[0].goal)) == drawn[7]


def test_with_exams_only_the_greedy_exams_judge_promotion(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[promotion]\nexams = 0.25\n[[stages]]\nname = "a"\n'
                    'cases = { route_only = 1.0 }\nwindow = 10\n[[stages]]\nname = "b"\n'
                    'cases = { inward_2 = 1.0 }\n')
    run = CurriculumRun(load_curriculum(path), seed=3)
    dealt = [run.next_episode() for _ in range(400)]
    assert 0.18 < sum(e.exam for e in dealt) / len(dealt) < 0.32
    for e in dealt:  # training episodes all succeed, exams all fail: no promotion
        run.record(e, success=not e.exam)
    assert run.stage == 0 and run.success_rate == 0.0
    exams = 0
    while run.stage == 0:  # ten exams passed in a row promote, whatever training does
        e = run.next_episode()
        exams += e.exam
        run.record(e, success=e.exam)
    assert exams == 10


def test_a_final_exam_begins_after_n_passed_exams_examines_earlier_cases_and_fails_fast(
        tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[promotion]\nexams = 0.25\nreplay = 0.3\nfinal_exam_after = 4\n'
                    '[[stages]]\nname = "a"\ncases = { route_only = 1.0 }\n'
                    '[[stages]]\nname = "b"\ncases = { inward_2 = 1.0 }\nwindow = 10\n')
    run = CurriculumRun(load_curriculum(path), seed=4)
    run.start_at("b")
    passed = 0
    while not run.in_final:  # replays and training do not count; four passed exams do
        e = run.next_episode()
        assert e.final == 0
        passed += e.exam and not e.replay
        run.record(e, success=e.exam or e.replay)
        if passed and not run.in_final:  # the progress shown: the exams that decide it
            assert run.success_rate == 1.0
    assert passed == 4 and run.finals == 1 and run.success_rate == 0.0
    stale = Episode("inward_2", 1, False, exam=True)  # an exam dealt before the final
    run.record(stale, success=False)
    assert run.in_final  # ... does not count in it
    dealt = [run.next_episode() for _ in range(30)]
    assert all(e.exam and e.final == 1 for e in dealt)
    replays = [e for e in dealt if e.replay]  # at the replay share: what earlier stages taught
    assert 3 <= len(replays) <= 16 and {e.case for e in replays} == {"route_only"}
    own = [e for e in dealt if not e.replay]
    run.record(replays[0], success=True)
    for e in own[:5]:
        run.record(e, success=True)
    assert len(run._window) == 6  # a replay counts in a final like the stage's own cases
    assert run.success_rate == 1.0  # the final's record, while it is on
    run.record(replays[1], success=False)  # a forgotten route fails the final
    assert not run.in_final and run.stage == 1
    run.record(own[5], success=True)  # the failed final's leftovers count for nothing
    assert not run.in_final and len(run._ready) == 0 and run.success_rate == 0.0
    state = run.state_dict()
    while not run.in_final:
        e = run.next_episode()
        run.record(e, success=True)
    assert run.finals == 2
    resumed = CurriculumRun(load_curriculum(path), seed=4)
    resumed.load_state_dict(state)
    while not resumed.in_final:
        resumed.record(resumed.next_episode(), success=True)
    assert resumed.finals == 2 and resumed.next_episode().final == 2
    for _ in range(10):  # ten exams of the final passed promote
        assert run.stage == 1
        run.record(run.next_episode(), success=True)
    assert run.finished and not run.in_final


def test_final_exam_after_must_be_a_whole_number(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[promotion]\nfinal_exam_after = 2.5\n'
                    '[[stages]]\nname = "a"\ncases = { route_only = 1.0 }\n')
    with pytest.raises(ConfigError, match=r"promotion.final_exam_after must be a whole"):
        load_curriculum(path)


def test_a_run_can_start_at_a_later_stage_and_still_replays_the_earlier_ones(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[promotion]\nreplay = 0.3\nwindow = 10\n'
                    '[[stages]]\nname = "a"\ncases = { route_only = 1.0 }\n'
                    '[[stages]]\nname = "b"\ncases = { inward_2 = 1.0 }\n'
                    '[[stages]]\nname = "c"\ncases = { outward_4 = 1.0 }\n')
    run = CurriculumRun(load_curriculum(path), seed=5)
    run.start_at("c")
    dealt = [run.next_episode() for _ in range(300)]
    assert {e.case for e in dealt if not e.replay} == {"outward_4"}
    assert {e.case for e in dealt if e.replay} == {"route_only", "inward_2"}
    assert 0.2 < sum(e.replay for e in dealt) / len(dealt) < 0.4
    while not run.finished:  # ten own-stage successes in a row finish it
        run.record(run.next_episode(), success=True)
    assert run.promotions and run.stage == 3
    with pytest.raises(ConfigError, match="no stage 'd'"):
        CurriculumRun(load_curriculum(path)).start_at("d")


def test_failure_weighted_replay_goes_where_forgetting_shows_and_survives_a_resume(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[promotion]\nreplay = 0.5\nwindow = 10\n'
                    '[[stages]]\nname = "a"\ncases = { route_only = 1.0, inward_2 = 1.0 }\n'
                    '[[stages]]\nname = "b"\ncases = { outward_4 = 1.0 }\n'
                    'replay_by = "failures"\n')
    run = CurriculumRun(load_curriculum(path), seed=2)
    run.start_at("b")
    assert run.replay_failure_rate("route_only") == 0.5  # unseen: no evidence either way
    dealt = []
    for _ in range(2000):  # forgot route_only, still sails inward_2, never passes outward_4
        e = run.next_episode()
        run.record(e, success=e.case == "inward_2")
        dealt.append(e)
    late = [e.case for e in dealt[1000:] if e.replay]
    assert late.count("route_only") > 5 * late.count("inward_2") > 0  # the floor keeps it
    assert run.replay_failure_rate("route_only") > 0.9 > 0.1 > run.replay_failure_rate("inward_2")
    resumed = CurriculumRun(load_curriculum(path), seed=2)
    resumed.load_state_dict(run.state_dict())
    assert resumed.replay_failure_rate("route_only") == run.replay_failure_rate("route_only")
    assert [resumed.next_episode() for _ in range(50)] == [run.next_episode() for _ in range(50)]
    path.write_text(path.read_text().replace('"failures"', '"worst"'))
    with pytest.raises(ConfigError, match=r"stages\[1\].replay_by must be 'weight' or 'failures'"):
        load_curriculum(path)


def test_failure_weighted_missions_practise_the_approach_that_fails(tmp_path):
    from ilfas_cosim.cases.plan import realise

    path = tmp_path / "c.toml"
    path.write_text('[promotion]\nexams = 0.25\nwindow = 10\nreplay = 0.0\n'
                    '[[stages]]\nname = "a"\ncases = { route_only = 1.0, inward_2 = 1.0 }\n'
                    'missions_by = "failures"\n')
    cur = load_curriculum(path)
    plain = tmp_path / "plain.toml"
    plain.write_text(path.read_text().replace('missions_by = "failures"\n', ""))
    assert cur.digest() != load_curriculum(plain).digest()  # a resume sees the change
    run = CurriculumRun(cur, seed=5)
    run.missions = {"route_only": 6, "inward_2": 1}
    assert run.mission_failure_rate("route_only", 3) == 0.5  # unseen: no evidence either way
    dealt = []
    for _ in range(3000):  # the ship keeps missing mission 3 of route_only, and only that
        e = run.next_episode()
        run.record(e, success=not (e.case == "route_only" and e.mission == 3))
        dealt.append(e)
    assert all(e.mission is None for e in dealt if e.exam or e.case == "inward_2")
    late = [e.mission for e in dealt[1500:] if e.case == "route_only" and not e.exam]
    assert late.count(3) > 0.6 * len(late) and len(set(late)) == 6  # the floor keeps the rest
    assert run.mission_failure_rate("route_only", 3) > 0.9 > 0.1 > \
        run.mission_failure_rate("route_only", 0)
    resumed = CurriculumRun(cur, seed=5)
    resumed.missions = run.missions
    resumed.load_state_dict(run.state_dict())
    assert [resumed.next_episode() for _ in range(50)] == [run.next_episode() for _ in range(50)]
    uniform = CurriculumRun(load_curriculum(plain), seed=5)
    uniform.missions = run.missions
    assert all(uniform.next_episode().mission is None for _ in range(50))  # the default
    # ilfas deals route_only's missions by failures in every stage (its [promotion] says so)
    assert {s.missions_by for s in load_curriculum("ilfas").stages} == {"failures"}

    harbour = load_harbour(load_config().world.map)
    cf = load_case_file("route_only", harbour)
    scenario, _ = realise(cf, np.random.default_rng(0), mission=3)
    assert tuple(scenario.ships[0].start) == tuple(cf.own.choices[3][0])
    with pytest.raises(ConfigError, match="route_only has 6 own mission"):
        realise(cf, np.random.default_rng(0), mission=6)
    path.write_text(path.read_text().replace('missions_by = "failures"', 'missions_by = "worst"'))
    with pytest.raises(ConfigError, match=r"stages\[0\].missions_by must be 'uniform' or"):
        load_curriculum(path)


@pytest.mark.parametrize("text, words", [
    ('[promotion]\nreplayby = 0.2\n', "promotion: unknown field(s) replayby"),
    ('promotion = 3\n', "promotion must be a table"),
])
def test_a_misspelt_promotion_key_is_one_clear_error(tmp_path, text, words):
    path = tmp_path / "c.toml"
    path.write_text(text + '[[stages]]\nname = "a"\ncases = { route_only = 1.0 }\n')
    with pytest.raises(ConfigError, match=re.escape(words)):
        load_curriculum(path)


def test_dealing_by_weight_repeats_the_draws_the_shipped_weights_were_trained_on():
    """The ``ilfas`` global stages deal by weight. Their draws must not move when dealing
    changes elsewhere, or the shipped weights' command no longer repeats (sailing.json)."""
    run = CurriculumRun(load_curriculum("ilfas"), seed=7)
    run.start_at("dynamic_obstacles")
    dealt = []
    for _ in range(12):
        e = run.next_episode()
        dealt.append((e.case, e.replay, e.exam))
        run.record(e, False)
    i, r = "inward_2", "route_only"
    assert dealt == [(i, False, False), (r, True, False), (i, False, True), (i, False, False),
                     (r, True, False), (i, False, False), (i, False, False), (i, False, True),
                     (i, False, True), (i, False, False), (i, False, False), (r, True, False)]


@pytest.mark.parametrize("keep_clear", [False, True])
def test_a_keep_clear_case_ship_falls_in_astern_instead_of_running_into_it(
        keep_clear, harbour, lane_case):
    """By default a case ship follows its script into whatever lies ahead (the paper's
    cases); with keep_clear it gives way as the overtaking ship (rule 13) and follows."""
    from ilfas_cosim.rl.evaluate import evaluate

    # a tug at 3 m/s comes up 300 m behind the own ship doing 1 m/s
    case = lane_case("overtaken", 1.0, "fast_tug", 300.0, 3.0, keep_clear)
    assert load_case_file(case, harbour).cases[0].keep_clear is keep_clear
    cfg = load_config(overrides={"simulation": {"max_time": 600.0}})
    r = evaluate(cfg, str(case), "keep", 1)  # the own ship holds 1 m/s down the lane
    if keep_clear:
        assert r["collisions"] == 0.0 and r["timeouts"] == 1.0
        assert 60.0 < r["min_distance"] < 200.0  # it fell in astern and stayed there
    else:
        assert r["collisions_by"] == {"overtaken": {"episodes": 1, "with": {"fast_tug_1": 1}}}


def test_keep_clear_gives_way_only_where_the_rules_say_so():
    from ilfas_cosim.cases.follower import CLEAR_CPA, FOLLOW_TIME, give_way_speed, over_ground
    from ilfas_cosim.cases.orchestrator import Command

    def ships(*rows):  # (north, east, heading deg, surge m/s) per ship
        st = np.zeros((len(rows), 8))
        for k, (n, e, h, u) in enumerate(rows):
            st[k, :4] = n, e, math.radians(h), u
        return st

    def limit(st):
        return give_way_speed(0, st, over_ground(st))

    # ship 0 steams north at 3 m/s
    assert limit(ships((0, 0, 0, 3), (400, 0, 0, 1))) == pytest.approx(
        1.0 + (400 - CLEAR_CPA) / FOLLOW_TIME)  # a slower ship ahead: fall in astern
    assert limit(ships((0, 0, 0, 3), (400, 300, 0, 1))) == math.inf  # ahead, but far abeam
    assert limit(ships((0, 0, 0, 3), (200, 200, 270, 3))) == 0.0  # crossing from starboard
    assert limit(ships((0, 0, 0, 3), (200, -200, 90, 3))) == math.inf  # from port: stand on
    assert limit(ships((0, 0, 0, 3), (300, 0, 180, 3))) == math.inf  # head-on: the lanes'
    assert limit(ships((0, 0, 0, 1), (-200, 0, 0, 3))) == math.inf  # overtaken: stand on
    # the flag crosses the bus with the rest of the command
    cmd = Command("transit", np.array([1.0, 2.0]), 3.0, keep_clear=True)
    assert Command.from_dict(cmd.as_dict()).keep_clear is True


def test_a_stage_pays_its_own_rewards_in_every_episode_it_deals(tmp_path):
    from ilfas_cosim.rl.rollout import Collector

    path = tmp_path / "c.toml"
    path.write_text('[promotion]\nreplay = 0.5\nexams = 0.25\nwindow = 10\n'
                    '[[stages]]\nname = "a"\ncases = { route_only = 1.0 }\n'
                    '[[stages]]\nname = "b"\ncases = { inward_2 = 1.0 }\n'
                    'rewards = { step = -1.0, close_quarters = -0.5 }\n')
    cur = load_curriculum(path)
    plain = tmp_path / "plain.toml"
    plain.write_text(path.read_text().replace("rewards = { step = -1.0, close_quarters = -0.5 }\n",
                                              ""))
    assert cur.digest() != load_curriculum(plain).digest()  # a resume sees the change
    assert load_curriculum(plain).stages[1].rewards == {}
    run = CurriculumRun(cur, seed=3)
    assert all(e.rewards == {} for e in (run.next_episode() for _ in range(20)))  # stage a
    run.start_at("b")
    dealt = [run.next_episode() for _ in range(200)]
    assert any(e.replay for e in dealt) and any(e.exam for e in dealt)
    assert all(e.rewards == {"step": -1.0, "close_quarters": -0.5} for e in dealt)

    config = load_config(None)  # the same episode and actions, under both reward sets
    collector = Collector(config, self_play=False, max_agents=1, seed=0)
    try:
        collector._new_episode(0, [dealt[0]])  # a worker hands the dealt overrides on
        assert collector.task.traffic.sim.rewards.close_quarters == -0.5
        assert collector.task.traffic.sim.rewards.step == -1.0
        task, paid = collector.task, {}
        for rewards in ({}, {"step": -1.0}):
            task.reset("inward_2", 11, rewards=rewards)
            paid[len(rewards)] = [task.step(np.array([[1, 1]]))[1][0] for _ in range(5)]
        assert np.allclose(np.subtract(paid[1], paid[0]), -1.0 - config.rewards.step)
        task.reset("inward_2", 11)
        assert task.traffic.sim.rewards == config.rewards  # the next stage's episode: the config's
    finally:
        collector.close()


@pytest.mark.parametrize("table, message", [
    ("{ closeness = -0.5 }", r"stages\[0\].rewards: unknown key 'closeness'; known: arrival"),
    ('{ step = "more" }', r"stages\[0\].rewards.step must be a number"),
    ("{ tcpa_limit = 0.0 }", r"stages\[0\].rewards.tcpa_limit must be > 0"),
    ("{ cpa_between_hulls = 2.0 }", r"rewards.cpa_between_hulls must be between 0"),
    ("{ arrival_radius = 500.0 }", r"arrival_radius decides what counts as an arrival"),
    ("-0.5", r"stages\[0\].rewards must be a table of \[rewards\] keys"),
])
def test_a_bad_stage_reward_is_one_line_naming_it(tmp_path, table, message):
    path = tmp_path / "c.toml"
    path.write_text(f'[[stages]]\nname = "a"\ncases = {{ route_only = 1.0 }}\nrewards = {table}\n')
    with pytest.raises(ConfigError, match=message):
        load_curriculum(path)
