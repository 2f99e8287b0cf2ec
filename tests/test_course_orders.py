"""[simulation] course_orders: Sailing's heading choice names a course off the track, the
helmsman steers for it, training and the learned pilot go through it, and weights trained
without the course feature are widened to it."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from ilfas_cosim.config import load_config
from ilfas_cosim.cosim.orders import KEEP
from ilfas_cosim.cosim.world import load_harbour
from ilfas_cosim.envs.episode import SailingEpisode
from ilfas_cosim.envs.helmsman import CourseOrders, Helmsman
from ilfas_cosim.envs.observation import GOAL_SLICE, course_column, layout, obs_size
from ilfas_cosim.models import checkpoint
from ilfas_cosim.models.networks import SailingNet
from ilfas_cosim.policies import LearnedPilot
from ilfas_cosim.rl.rollout import Collector
from tests.helm_orders import helm_orders_config

PORT, STARBOARD = KEEP - 1, KEEP + 1
STEP = math.radians(5.0)


def course_config() -> object:
    return load_config(overrides={"simulation": {"course_orders": True}})


def plain_config() -> object:
    return helm_orders_config()


def _layers(env: gym.Env) -> list[gym.Env]:
    out = [env]
    while hasattr(out[-1], "env"):
        out.append(out[-1].env)
    return out


def rows(bearings_deg: list[float], width: int = 30) -> np.ndarray:
    """Observation rows whose goal block puts the look-ahead point at these bearings off
    the target heading."""
    obs = np.zeros((len(bearings_deg), width), np.float32)
    b = np.radians(bearings_deg)
    obs[:, GOAL_SLICE.start + 1], obs[:, GOAL_SLICE.start + 2] = np.sin(b), np.cos(b)
    return obs


def test_a_kept_course_wanders_a_step_before_the_helm_corrects_it():
    h = Helmsman(np.full(4, STEP), column=29)
    obs = rows([0.0, 4.0, -6.0, 7.0])
    helm = h.orders(np.array([[KEEP, KEEP]] * 4), obs)
    assert helm[:, 1].tolist() == [KEEP, KEEP, PORT, STARBOARD]
    assert h.offset.tolist() == [0, 0, 0, 0]  # keeping names no new course


def test_a_named_course_is_steered_for_at_once_and_held():
    h = Helmsman(np.array([STEP]), column=29)
    obs = rows([0.0])
    assert h.orders(np.array([[KEEP, STARBOARD]]), obs)[0, 1] == STARBOARD
    assert h.offset[0] == 1
    h.observe(obs)
    assert obs[0, 29] == pytest.approx(STEP / math.pi)
    # the target heading now 5 degrees to starboard of the track: the course is kept
    settled = rows([-5.0])
    assert h.orders(np.array([[KEEP, KEEP]]), settled)[0, 1] == KEEP
    # back to the track: one port choice, one port order
    assert h.orders(np.array([[KEEP, PORT]]), settled)[0, 1] == PORT
    assert h.offset[0] == 0
    # the speed choice passes through
    assert h.orders(np.array([[0, KEEP]]), rows([0.0]))[0, 0] == 0


def test_the_offset_is_bounded_and_reset():
    h = Helmsman(np.array([STEP, 2 * STEP]), column=29)
    for _ in range(40):
        h.orders(np.array([[KEEP, STARBOARD], [KEEP, PORT]]), rows([0.0, 0.0]))
    assert h.offset.tolist() == [18, -9]  # 90 degrees each
    h.reset(1)
    assert h.offset.tolist() == [18, 0]


def test_a_teachers_helm_orders_become_the_course_choices_that_give_them():
    h = Helmsman(np.full(3, STEP), column=29)
    h.offset[:] = [0, 2, -1]
    settled = rows([0.0, -10.0, 5.0])  # each target heading on its named course
    for t in (PORT, KEEP, STARBOARD):
        taught = h.taught(np.array([[1, t]] * 3), settled)
        assert taught[:, 1].tolist() == [t] * 3 and taught[:, 0].tolist() == [1] * 3
        # and the student's choice gives the teacher's order
        g = Helmsman(np.full(3, STEP), column=29)
        g.offset[:] = h.offset
        assert g.orders(taught, settled)[:, 1].tolist() == [t] * 3


def test_teacher_labels_give_the_teachers_order_off_a_settled_course_too():
    """Every (track, offset, teacher order) on a grid: the label's order is the teacher's
    whenever any choice gives it, and "keep" is the label whenever keep serves."""
    tracks = np.arange(-20.0, 20.5, 1.0)
    for offset in range(-3, 4):
        for t in (PORT, KEEP, STARBOARD):
            h = Helmsman(np.full(len(tracks), STEP), column=29)
            h.offset[:] = offset
            obs = rows(list(tracks))
            label = h.taught(np.array([[1, t]] * len(tracks)), obs)[:, 1]
            gives = {}
            for c in (PORT, KEEP, STARBOARD):
                g = Helmsman(np.full(len(tracks), STEP), column=29)
                g.offset[:] = offset
                gives[c] = g.orders(np.array([[1, c]] * len(tracks)), obs)[:, 1]
            got = np.array([gives[c][i] for i, c in enumerate(label)])
            some = np.any([gives[c] == t for c in gives], axis=0)
            assert np.all(got[some] == t), (offset, t, tracks[some][got[some] != t])
            assert np.all(label[gives[KEEP] == t] == KEEP)


def test_courses_wrap_and_a_choice_at_the_bound_is_a_kept_course():
    h = Helmsman(np.array([STEP]), column=29)
    h.offset[:] = 4  # 20 degrees to starboard of a track 170 degrees off: 190 = -170
    assert h.orders(np.array([[KEEP, KEEP]]), rows([170.0]))[0, 1] == PORT
    h.offset[:] = 18  # at the bound a starboard choice moves nothing: the kept band holds
    assert h.orders(np.array([[KEEP, STARBOARD]]), rows([-90.0 + 4.0]))[0, 1] == KEEP
    assert h.offset[0] == 18


def test_the_vector_and_parallel_envs_take_course_orders():
    from ilfas_cosim.envs.sailing import parallel_env
    from ilfas_cosim.envs.vector import HarbourSailingVectorEnv

    cfg = course_config()
    col = course_column(cfg)
    env = HarbourSailingVectorEnv(num_envs=2, config=cfg)
    obs, _ = env.reset(seed=0)
    assert np.all(obs[:, col] == 0)  # every slot starts on its track
    obs, *_ = env.step(np.array([[KEEP, STARBOARD], [KEEP, KEEP]]))
    assert obs[0, col] == pytest.approx(STEP / math.pi) and obs[1, col] == 0
    env.close()
    par = parallel_env(config=cfg)
    obs, _ = par.reset(seed=0)
    first, second = par.agents[0], par.agents[1]
    assert all(o[col] == 0 for o in obs.values())
    orders = {a: np.array([KEEP, KEEP]) for a in par.agents}
    orders[second] = np.array([KEEP, PORT])
    obs, *_ = par.step(orders)
    assert obs[first][col] == 0
    assert obs[second][col] == pytest.approx(-par.sim.heading_step[1] / math.pi)
    par.close()


def sail_keeping(config, case: str) -> tuple[str, dict, int]:
    """The own ship with every course choice 'keep' (speed up to 3 m/s): the helmsman alone.
    Its outcome, metrics and decisions."""
    ep = SailingEpisode(config, load_harbour(config.world.map))
    obs = ep.reset(case, 0)
    h = Helmsman(ep.heading_steps, course_column(config))
    done = False
    while not done:
        h.observe(obs)
        speed = 0 if obs[0, 7] < 3.0 else KEEP
        obs, _, term, trunc, _ = ep.step(h.orders(np.array([[speed, KEEP]]), obs))
        done = bool(term[0] or trunc[0])
    return ep.sim.outcome[0], ep.sim.metrics.summary(0), ep.sim.decisions


def test_the_helmsman_alone_keeps_the_track_with_few_orders():
    outcome, m, decisions = sail_keeping(course_config(), "inward_2")
    assert outcome == "arrival"
    assert m["steering_actions"] <= 60  # the bound for inward_2 (3x the script)
    assert m["helm_reversals"] / (decisions * 3.0 / 60.0) <= 1.0


def test_the_layout_has_the_course_column_and_helm_order_weights_widen_to_it(helm_order_weights):
    cfg, plain = course_config(), plain_config()
    assert obs_size(cfg) == obs_size(plain) + 1 and layout(cfg)["course_orders"] is True
    assert course_column(cfg) == obs_size(cfg) - 1 and course_column(plain) is None
    old = SailingNet(obs_size(plain))
    old.load_state_dict(checkpoint.load(helm_order_weights)["model"])
    wide = checkpoint.load_widened(helm_order_weights, layout(cfg))
    new = SailingNet(obs_size(cfg))
    new.load_state_dict(wide["model"])
    x = torch.randn(16, obs_size(cfg))
    torch.testing.assert_close(new.log_pmf(x), old.log_pmf(x[:, :old.obs_size]))
    with pytest.raises(checkpoint.CheckpointError, match="observation layout"):
        checkpoint.load(helm_order_weights, layout(cfg))  # sailing them unwidened is refused


def test_training_rollouts_choose_courses_and_the_batch_gets_helm_orders():
    cfg = course_config()
    collector = Collector(cfg, self_play=False, max_agents=1, seed=3, num_envs=2)
    net = SailingNet(obs_size(cfg))
    torch.manual_seed(0)
    batches = collector.collect(net, 256, ["inward_2", "inward_2"])
    col = course_column(cfg)
    offsets = np.concatenate([b.obs[:, 0, col] for b in batches])
    # an untrained policy wanders off the track; what it saw is the offset it had named
    assert np.abs(offsets).max() > 0 and np.abs(offsets).max() <= 0.5 + 1e-6
    assert np.allclose(offsets * math.pi / STEP, np.rint(offsets * math.pi / STEP), atol=1e-4)
    for b in batches:  # the offset moves by the recorded choice, one step at most
        steps = np.rint(b.obs[:, 0, col] * math.pi / STEP)
        assert steps[0] == 0  # a slot's first episode starts on its track
        assert np.all(steps[1:][b.dones[:-1, 0] == 1] == 0)  # and so does every next one
        moved = np.diff(steps)
        chosen = b.actions[:-1, 0, 1] - KEEP
        same_episode = b.dones[:-1, 0] == 0
        assert np.all((moved == chosen)[same_episode] | (np.abs(steps[1:]) == 18)[same_episode])
    collector.close()


def test_the_learned_pilot_sails_course_weights_through_its_helmsman(tmp_path, helm_order_weights):
    cfg = course_config()
    path = tmp_path / "course.pt"
    checkpoint.save(path, checkpoint.load_widened(helm_order_weights, layout(cfg)))
    ep = SailingEpisode(cfg, load_harbour(cfg.world.map))
    obs = ep.reset("inward_2", 0)
    sim = ep.sim
    pilot = LearnedPilot(str(path), sim.harbour, sim.scenario.ships[0], cfg)
    assert pilot.helmsman is not None
    for _ in range(40):
        a = pilot.act(obs, sim.execution.states, sim.execution.targets)
        assert a.shape == (2,) and set(a.tolist()) <= {0, 1, 2}
        obs, *_ = ep.step(a[None, :])
    assert np.abs(pilot.helmsman.offset).max() <= 18


def test_gym_make_puts_the_helmsman_on_under_course_orders():
    cfg = course_config()
    env = gym.make("ilfas/HarbourSailingRoute-v0", case="inward_2", config=cfg)
    assert any(isinstance(w, CourseOrders) for w in _layers(env))  # gym.make puts it on
    obs, _ = env.reset(seed=0)
    col = course_column(cfg)
    obs, *_ = env.step(np.array([KEEP, STARBOARD]))
    assert obs[col] == pytest.approx(STEP / math.pi)
    env.close()
    with pytest.raises(ValueError, match="course_orders = true"):
        CourseOrders(gym.make("ilfas/HarbourSailingRoute-v0", case="inward_2",
                              config=plain_config()))
