"""One Sailing problem: the published ids, their wrappers, the vector env and the trainer's
slots give the same observations and rewards; the vector env follows Gymnasium's rules."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ilfas_cosim  # noqa: F401 - registers the ids, as `import ilfas_cosim` does for users
from ilfas_cosim.config import load_config
from ilfas_cosim.cosim.world import load_harbour
from ilfas_cosim.envs.episode import SailingEpisode
from ilfas_cosim.envs.vector import HarbourSailingVectorEnv, SailingBatch
from ilfas_cosim.errors import ConfigError

IDS = ("ilfas/HarbourSailing-v0", "ilfas/HarbourSailingRoute-v0")


@pytest.mark.parametrize("env_id", IDS)
def test_every_registered_id_passes_gymnasiums_checker(env_id):
    env = gym.make(env_id, case="inward_2")
    check_env(env.unwrapped, skip_render_check=True)
    check_env(env, skip_render_check=True)  # the wrapper stack as gym.make returns it
    env.close()


def _episode_seed(seed):
    """The episode seed HarbourSailingEnv.reset(seed=seed) draws (gymnasium seeds np_random
    with default_rng(seed)), and a one-slot vector env reset(seed=[seed]) too."""
    return int(np.random.default_rng(seed).integers(2**31))


def _helmsman(config, slot, first_obs):
    """The helmsman a trainer's slot sails through under course orders (the project's
    default; as rl.rollout's collector), its offset written into ``first_obs`` (1, width)."""
    from ilfas_cosim.envs.helmsman import helmsman_for

    h = helmsman_for(config, slot.heading_steps[:1])
    h.observe(np.atleast_2d(first_obs))  # a view: the offset lands in first_obs
    return h


def test_the_published_env_its_wrappers_the_vector_env_and_the_trainer_agree():
    """Same seed and actions: ilfas/HarbourSailingRoute-v0 (gym.make), the vector env and a
    slot of the trainer's batch (its neighbours on other cases, stepped in the same C call;
    its course orders through a helmsman, as the trainer's collector has them) give
    identical observations and rewards, float for float."""
    seed, case = 7, "inward_2"
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 3, (60, 2))
    published = gym.make("ilfas/HarbourSailingRoute-v0", case=case)
    vector = HarbourSailingVectorEnv(1, case=case)
    config = load_config()
    trainer = SailingBatch(config, load_harbour(config.world.map), 3)
    try:
        o_pub, _ = published.reset(seed=seed)
        o_vec, _ = vector.reset(seed=[seed])
        trainer.reset_slot(0, "route_only", 3)
        o_tr = trainer.reset_slot(1, case, _episode_seed(seed))[0]
        helm = _helmsman(config, trainer.slots[1], o_tr)
        trainer.reset_slot(2, "outward_4", 5)
        assert np.array_equal(o_pub, o_vec[0]) and np.array_equal(o_pub, o_tr)
        others = np.ones((3, 1, 2), int)
        ended = False
        steps = 0
        for a in actions:
            o_pub, r_pub, te, tr, info = published.step(a)
            o_vec, r_vec, te_v, tr_v, _ = vector.step(a[None])
            others[1, 0] = helm.orders(a[None], o_tr[None])[0]
            o_b, r_b, te_b, tr_b, results = trainer.step(others)
            o_tr = o_b[1, 0]
            helm.observe(o_b[1])
            assert np.array_equal(o_pub, o_vec[0]) and np.array_equal(o_pub, o_b[1, 0])
            assert r_pub == r_vec[0] == r_b[1, 0]
            assert te == te_v[0] == te_b[1, 0] and tr == tr_v[0] == tr_b[1, 0]
            steps += 1
            for i in (0, 2):  # the other slots sail on through new episodes
                if results[i] is not None:
                    trainer.reset_slot(i, "route_only", 100 + steps)
            if te or tr:
                ended = True
                assert results[1].outcome == info["outcome"]
                break
        assert steps >= 20 or ended
        # the route task's goal is not the straight-line goal of the plain id
        plain = gym.make("ilfas/HarbourSailing-v0", case=case)
        o_plain, _ = plain.reset(seed=seed)
        plain.close()
        o_pub, _ = published.reset(seed=seed)
        assert not np.array_equal(o_plain[19:22], o_pub[19:22])
        assert np.array_equal(np.delete(o_plain, range(19, 22)), np.delete(o_pub, range(19, 22)))
    finally:
        published.close()
        vector.close()
        trainer.close()


def _short(tmp_path):
    cfg = tmp_path / "short.toml"
    cfg.write_text('[simulation]\nmax_time = 60.0\n')
    return load_config(cfg)


def test_the_vector_env_autoresets_on_the_next_step_and_repeats_by_its_seed(tmp_path):
    config = _short(tmp_path)  # 20 decisions to a timeout

    def run(seed):
        env = gym.make_vec("ilfas/HarbourSailingRoute-v0", num_envs=3,
                           vectorization_mode="vector_entry_point", case="route_only",
                           config=config)
        assert env.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
        obs, _ = env.reset(seed=seed)
        assert obs.shape == (3, env.single_observation_space.shape[0])
        assert obs.dtype == np.float32 and env.observation_space.contains(obs)
        rng = np.random.default_rng(1)
        rows, ended_at = [obs], None
        for t in range(25):
            obs, reward, term, trunc, info = env.step(rng.integers(0, 3, (3, 2)))
            rows.append(obs)
            if ended_at is None and (term | trunc).any():
                ended_at = t
                done = term | trunc
                assert info["_outcome"][done].all() and (info["episode"]["l"][done] > 0).all()
            elif ended_at is not None and t == ended_at + 1:
                # the slots that ended were reset: no reward, no end, a first observation
                assert (reward[done] == 0).all() and not (term | trunc)[done].any()
        env.close()
        assert ended_at is not None and ended_at <= 20
        return np.array(rows)

    a, b, c = run(3), run(3), run(4)
    assert np.array_equal(a, b)  # bit for bit by the seed
    assert not np.array_equal(a, c)
    assert not np.array_equal(a[:, 0], a[:, 1])  # slots are seeded apart


def test_timeouts_are_truncations_and_the_collector_bootstraps_there(tmp_path):
    """A timeout truncates, and the collector adds γ V(last observation) to that reward
    only: two critics that differ by a constant change the rewards there by γ times it."""
    import torch

    from ilfas_cosim.models.networks import SailingNet
    from ilfas_cosim.rl.rollout import Collector

    config = _short(tmp_path)
    batches = []
    for bias in (0.0, 10.0):
        torch.manual_seed(0)
        net = SailingNet(ilfas_cosim.envs.observation.layout(config)["obs_size"])
        with torch.no_grad():
            net.critic[-1].weight.zero_()
            net.critic[-1].bias.fill_(bias)
        collector = Collector(config, False, 1, seed=0, num_envs=2)
        batches.append(collector.collect(net, 60, ["route_only"] * 8, gamma=0.9))
        collector.close()
    for b0, b1 in zip(*batches):
        assert b0.truncated.any() and np.array_equal(b0.truncated, b1.truncated)
        assert (b0.dones[b0.truncated] == 1).all()
        diff = b1.rewards - b0.rewards
        assert np.allclose(diff[b0.truncated], 9.0)
        assert np.allclose(diff[~b0.truncated], 0.0)


def test_bad_options_and_sizes_are_one_line_errors():
    with pytest.raises(ConfigError, match="has no option lidar_rays") as e:
        gym.make("ilfas/HarbourSailingRoute-v0", lidar_rays=8)
    assert "\n" not in str(e.value)
    for n in (0, -2):
        with pytest.raises(ConfigError, match="at least one episode") as e:
            gym.make_vec("ilfas/HarbourSailing-v0", num_envs=n,
                         vectorization_mode="vector_entry_point")
        assert "\n" not in str(e.value)
    env = HarbourSailingVectorEnv(2, case="route_only")
    with pytest.raises(ConfigError, match="gives 3 seeds for 2 episodes"):
        env.reset(seed=[1, 2, 3])
    env.close()


def test_a_trainer_slot_without_transforms_is_the_plain_id():
    """SailingEpisode(transforms=list) sails ilfas/HarbourSailing-v0's problem."""
    config = load_config()
    slot = SailingEpisode(config, load_harbour(config.world.map), transforms=list)
    env = gym.make("ilfas/HarbourSailing-v0", case="outward_4")
    try:
        o_env, _ = env.reset(seed=2)
        o_slot = slot.reset("outward_4", _episode_seed(2))[0]
        helm = _helmsman(config, slot, o_slot)
        assert np.array_equal(o_env, o_slot)
        for a in np.random.default_rng(2).integers(0, 3, (15, 2)):
            o_env, r_env, *_ = env.step(a)
            o_slot, r_slot, *_ = slot.step(helm.orders(a[None], np.atleast_2d(o_slot)[:1]))
            helm.observe(o_slot)
            assert np.array_equal(o_env, o_slot[0]) and r_env == r_slot[0]
    finally:
        env.close()
        slot.close()


@pytest.mark.parametrize("route", [True, False])
def test_the_vector_env_steps_as_gymnasiums_own_sync_vector_env_of_the_published_env(
        tmp_path, route):
    """Gymnasium has no checker for vector envs, so its reference implementation is the
    check: SyncVectorEnv over the published single env, same seeds and actions, through
    several next-step autoresets, gives the same arrays as our one-process batch."""
    from ilfas_cosim.envs.sailing import HarbourSailingEnv, with_helmsman
    from ilfas_cosim.envs.wrappers import route_task

    config = _short(tmp_path)

    def single():
        env = HarbourSailingEnv(case="route_only", config=config)
        return with_helmsman(route_task(env) if route else env)

    ours = HarbourSailingVectorEnv(3, case="route_only", config=config, route=route)
    theirs = gym.vector.SyncVectorEnv([single] * 3,
                                      autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP)
    try:
        seeds = [11, 12, 13]
        o1, _ = ours.reset(seed=seeds)
        o2, _ = theirs.reset(seed=seeds)
        assert np.array_equal(o1, o2)
        rng = np.random.default_rng(5)
        resets = 0
        for _ in range(50):  # 20 decisions per episode: two autoresets per slot
            a = rng.integers(0, 3, (3, 2))
            o1, r1, te1, tr1, _ = ours.step(a)
            o2, r2, te2, tr2, _ = theirs.step(a)
            assert np.array_equal(o1, o2) and np.array_equal(r1, r2)
            assert np.array_equal(te1, te2) and np.array_equal(tr1, tr2)
            resets += int((te1 | tr1).sum())
        assert resets >= 3
    finally:
        ours.close()
        theirs.close()


def test_eval_on_the_vector_env_sails_each_episode_as_run_does():
    """`eval` sails num_envs episodes at once; every episode's measures are those of the
    per-episode loop that `run` uses (run_episode), whatever the batch."""
    from ilfas_cosim.cases.files import load_case_file
    from ilfas_cosim.envs.traffic import CaseTraffic
    from ilfas_cosim.episodes import LocalAgents, run_episode
    from ilfas_cosim.rl.fleet import Fleet

    config = load_config()
    harbour = load_harbour(config.world.map)
    traffic = CaseTraffic(load_case_file("outward_4", harbour), config)
    agents = LocalAgents(traffic, "learned")
    fleet = Fleet(config, "outward_4", "learned", None, num_envs=2)
    try:
        jobs = [(0, 10_000), (1, 10_001), (2, 10_002)]
        rows = dict(fleet.sail(jobs))
        for ep, seed in jobs:
            s = run_episode(traffic, agents, ep, seed)
            r = rows[ep]  # the same record, completed with the judge's findings
            assert (r.outcome, r.steps, r.speed_actions, r.steering_actions) == \
                (s.outcome, s.steps, s.speed_actions, s.steering_actions)
            assert r.min_distance == s.min_distance and r.lane_compliance == s.lane_compliance
            assert r.contact == s.contact and r.helm_reversals == s.helm_reversals
            assert r.judgement is not None and s.judgement is None
    finally:
        fleet.close()
        traffic.sim.close()


def test_the_simulation_layers_never_import_the_learning_layer():
    """Data flows one way: fmi, cosim, cases and envs know nothing of rl (the Control
    layer comes in as a manipulator), so an env can be used without torch."""
    import ast

    from ilfas_cosim.paths import project_root

    package = project_root() / "ilfas_cosim"
    offenders = []
    for layer in ("fmi", "cosim", "cases", "envs"):
        for path in (package / layer).glob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom):
                    name = "." * node.level + (node.module or "")
                    if name.startswith("..rl") or name.startswith("ilfas_cosim.rl"):
                        offenders.append(f"{layer}/{path.name}: {name}")
                elif isinstance(node, ast.Import):
                    offenders += [f"{layer}/{path.name}: {a.name}" for a in node.names
                                  if a.name.startswith("ilfas_cosim.rl") or a.name == "torch"]
    assert offenders == []
