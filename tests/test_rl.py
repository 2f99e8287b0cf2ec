"""The learning layers: Mission routes, PPO and COMA pieces, training, checkpoints, eval."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from ilfas_cosim.cli import main
from ilfas_cosim.config import load_config
from ilfas_cosim.cosim.orders import KEEP
from ilfas_cosim.cosim.world import load_harbour
from ilfas_cosim.envs.mission import RoutePlanner
from ilfas_cosim.envs.observation import obs_size
from ilfas_cosim.models import checkpoint
from ilfas_cosim.models.networks import SailingNet
from ilfas_cosim.rl.coma import JOINT, ComaCritic, coma_advantage, joint_index
from ilfas_cosim.rl.ppo import PPOConfig, gae
from ilfas_cosim.rl.train import TrainConfig, Trainer

# open water east of the channel: the goal 420 m away, 45 degrees to starboard of the bow
OPEN_WATER = """
name = "open_water"
description = "A short leg in open water (tests)"
neighbours = 0
[own]
preset = "autonomous_ship"
start = [-900.0, 800.0, 0.0]
speed = 2.0
goal = [-600.0, 1100.0]
"""


@pytest.fixture(scope="module")
def harbour():
    return load_harbour(load_config().world.map)


@pytest.fixture()
def tiny(tmp_path):
    case = tmp_path / "open_water.toml"
    case.write_text(OPEN_WATER)
    cur = tmp_path / "tiny.toml"
    cur.write_text(f'name = "tiny"\ndescription = "tests"\n[promotion]\nwindow = 20\n'
                   f'threshold = 0.9\nreplay = 0.0\n[[stages]]\nname = "leg"\nkind = "global"\n'
                   f'cases = {{ "{case}" = 1.0 }}\n')
    cfg = tmp_path / "config.toml"
    cfg.write_text('[simulation]\nmax_time = 400.0\n')
    return cur, cfg, case


# --------------------------------------------------------------------------- Mission layer
def test_routes_keep_to_the_starboard_lane_and_clear_of_structures(harbour):
    planner = RoutePlanner(harbour)
    out = planner.path(np.array([1000.0, -300.0]), harbour.point("offshore_south"))
    inn = planner.path(np.array([-1800.0, 0.0]), harbour.point("berth_1"))
    lane = {a.name: a for a in harbour.of_kind("channel_lane")}
    for route, name in ((out, "outbound_lane"), (inn, "inbound_lane")):
        pts = np.array(route)
        assert not harbour.on_obstacle(pts[:, 0], pts[:, 1]).any()
        in_channel = (pts[:, 0] < 350) & (pts[:, 0] > -1450)
        assert in_channel.sum() >= 5
        assert lane[name].contains(pts[in_channel, 0], pts[in_channel, 1]).all()
    # a connected path of grid moves, ending at the destination
    assert np.allclose(out[-1], harbour.point("offshore_south"))
    gaps = np.hypot(*np.diff(np.array(out[1:-1]), axis=0).T)
    assert gaps.max() < 25.0 * 1.5


def _move_cost(planner, c, nb):
    """The cost of the grid move c -> nb by the planner's rule, written out again."""
    dn, de = nb[0] - c[0], nb[1] - c[1]
    step = math.hypot(dn, de)
    lane = planner.lane_heading[nb]
    off = (math.atan2(de, dn) - lane + math.pi) % (2 * math.pi) - math.pi
    if not math.isnan(lane) and abs(off) > math.pi / 2:
        step *= planner.wrong_lane_cost
    elif planner.divider[nb]:
        step *= 1.5
    if planner.recreation[nb]:
        step *= planner.recreation_cost
    return step * planner.room[nb]


def _astar_cost(planner, s, g):
    """The cheapest cost from cell s to cell g: the A* search the planner used to run."""
    import heapq

    shape = planner.blocked.shape
    cost = {s: 0.0}
    frontier = [(0.0, s)]
    while frontier:
        _, c = heapq.heappop(frontier)
        if c == g:
            return cost[g]
        for dn in (-1, 0, 1):
            for de in (-1, 0, 1):
                nb = (c[0] + dn, c[1] + de)
                if (nb == c or not (0 <= nb[0] < shape[0] and 0 <= nb[1] < shape[1])
                        or planner.blocked[nb]):
                    continue
                new = cost[c] + _move_cost(planner, c, nb)
                if new < cost.get(nb, math.inf):
                    cost[nb] = new
                    heapq.heappush(frontier, (new + math.hypot(g[0] - nb[0], g[1] - nb[1]), nb))
    return math.inf


def test_route_planner_paths_cost_what_a_star_finds_and_each_goal_is_searched_once(
        harbour, monkeypatch):
    import time

    import scipy.sparse.csgraph

    planner = RoutePlanner(harbour)
    searches = []
    dijkstra = scipy.sparse.csgraph.dijkstra
    monkeypatch.setattr(scipy.sparse.csgraph, "dijkstra",
                        lambda *a, **k: (searches.append(1), dijkstra(*a, **k))[1])
    rng = np.random.default_rng(7)
    n0, n1, e0, e1 = harbour.bounds
    starts = []
    while len(starts) < 12:
        p = rng.uniform([n0, e0], [n1, e1])
        if not planner.blocked[planner.cell_of(p)]:
            starts.append(p)
    goals = [harbour.point(d) for d in ("offshore_south", "berth_1", "offshore_southeast")]
    origin = np.array([planner.n[0], planner.e[0]])
    old, first, later = [], [], []
    for k, goal in enumerate(goals):
        g = planner._free_near(planner.cell_of(goal))
        for n, start in enumerate(starts):
            t = time.perf_counter()
            route = planner.path(start, goal)
            (first if n == 0 else later).append(time.perf_counter() - t)
            assert len(searches) == k + 1 and len(planner._fields) == k + 1  # once per goal
            assert np.array_equal(route[0], start) and np.array_equal(route[-1], goal)
            s = planner._free_near(planner.cell_of(start))
            inner = [tuple(np.round((q - origin) / planner.cell).astype(int).tolist())
                     for q in route[1:-1]]  # the cells whose centres the path passes
            cells = [s, *inner, g]
            for c, nb in zip(cells, cells[1:]):
                assert max(abs(nb[0] - c[0]), abs(nb[1] - c[1])) == 1 and not planner.blocked[nb]
            cost = sum(_move_cost(planner, c, nb) for c, nb in zip(cells, cells[1:]))
            t = time.perf_counter()
            want = _astar_cost(planner, s, g)
            old.append(time.perf_counter() - t)
            assert cost == pytest.approx(want, rel=1e-9, abs=1e-12)
            assert planner.field(g)[0][s[0] * planner.blocked.shape[1] + s[1]] == pytest.approx(
                want, rel=1e-9)
    print(f"\nA* per path: {np.mean(old) * 1e3:.1f} ms; first path to each goal (its search; "
          f"the first builds the move graph too): "
          f"{', '.join(f'{t * 1e3:.1f}' for t in first)} ms; later paths: "
          f"{np.mean(later) * 1e3:.3f} ms")
    # a cell walled in (before the first search, which builds the move graph) has no way out
    walled = RoutePlanner(harbour)
    c = walled.cell_of(np.array([-1000.0, 800.0]))
    assert not walled.blocked[c]
    walled.blocked[c[0] - 2:c[0] + 3, c[1] - 2:c[1] + 3] = True
    walled.blocked[c[0] - 1:c[0] + 2, c[1] - 1:c[1] + 2] = False
    assert walled.path(np.array([-1000.0, 800.0]), goals[0]) == []
    assert walled.path(starts[0], goals[0])  # the rest of the harbour still routes


# --------------------------------------------------------------------------- COMA, PPO parts
def test_coma_advantage_matches_the_counterfactual_baseline_by_hand():
    q = torch.tensor([[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]])
    pi = torch.tensor([[0.5, 0.0, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0, 0.25]])
    # baseline = 0.5*1 + 0.25*5 + 0.25*9 = 4.0; the agent took joint action 5 (Q = 6)
    assert coma_advantage(q, pi, torch.tensor([5])).item() == pytest.approx(2.0)
    assert joint_index(torch.tensor([[1, 2]])).item() == 5  # speed keep, heading right


def test_coma_critic_hides_an_agents_own_action_from_its_row():
    critic = ComaCritic(obs_size=4, agents=2, hidden=8)
    obs = torch.randn(1, 2, 4)
    valid = torch.ones(1, 2)
    a1 = torch.tensor([[[0, 0], [1, 1]]])
    a2 = torch.tensor([[[2, 2], [1, 1]]])  # only agent 0's own action differs
    x1, x2 = critic.inputs(obs, a1, valid), critic.inputs(obs, a2, valid)
    assert torch.equal(x1[0, 0], x2[0, 0])  # agent 0's row does not see its own action
    assert not torch.equal(x1[0, 1], x2[0, 1])  # agent 1's row sees agent 0's action
    assert critic(obs, a1, valid).shape == (1, 2, JOINT)


def test_the_fast_policy_step_is_the_categorical_heads_float_for_float_and_draw_for_draw():
    net = SailingNet(40, 16)
    torch.manual_seed(0)
    for shape in [(1, 40), (9, 40), (64, 3, 40)]:  # a step, a self-play step, a minibatch
        obs = 3.0 * torch.randn(*shape)
        torch.manual_seed(11)
        fast = net.act(obs)
        after_fast = torch.rand(4)
        torch.manual_seed(11)
        speed, heading = net.heads(obs)
        action = torch.stack([speed.sample(), heading.sample()], -1)
        after_slow = torch.rand(4)
        slow = (action, speed.log_prob(action[..., 0]) + heading.log_prob(action[..., 1]),
                speed.entropy() + heading.entropy(), net.critic(obs).squeeze(-1))
        for a, b in zip(fast, slow):
            assert torch.equal(a, b)
        assert torch.equal(after_fast, after_slow)  # the same random draws were used
        given = net.act(obs, action)
        for a, b in zip(given, slow):
            assert torch.equal(a, b)
        greedy = net.act(obs, greedy=True)[0]
        assert torch.equal(greedy, torch.stack([speed.probs.argmax(-1),
                                                heading.probs.argmax(-1)], -1))


def test_gae_stops_at_episode_ends_and_masks_invalid_rows():
    rewards = np.array([[1.0], [1.0], [1.0]])
    values = np.zeros((3, 1))
    dones = np.array([[0.0], [1.0], [0.0]])
    valid = np.ones((3, 1), bool)
    adv, ret = gae(rewards, values, dones, valid, np.array([10.0]), gamma=0.5, lam=1.0)
    assert ret[:, 0] == pytest.approx([1.5, 1.0, 1.0 + 0.5 * 10.0])
    valid[2] = False
    adv, _ = gae(rewards, values, dones, valid, np.array([10.0]), 0.5, 1.0)
    assert adv[2, 0] == 0.0


# --------------------------------------------------------------------------- learning
def _arrivals(trainer_out, case, cfg, policy, episodes=10):
    from ilfas_cosim.rl.evaluate import evaluate

    return evaluate(load_config(cfg), str(case), policy, episodes)["success"]


def test_ppo_learns_the_leg_far_better_than_random(tiny, tmp_path):
    cur, cfg, case = tiny
    config = load_config(cfg)
    tc = TrainConfig(curriculum=str(cur), out=tmp_path / "run", workers=0, seed=1,
                     max_env_steps=40_000, max_minutes=5, ppo=PPOConfig(rollout_steps=1024))
    trainer = Trainer(config, tc, log=lambda m: None)
    untrained = SailingNet(trainer.layout["obs_size"])
    checkpoint.save(tmp_path / "random.pt", {"layout": trainer.layout, "hidden": 128,
                                            "model": untrained.state_dict(), "train": {}})
    summary = trainer.train(progress=False)
    random_rate = _sampled_success(tmp_path / "random.pt", config, case)
    learned = _sampled_success(tmp_path / "run" / "sailing.pt", config, case)
    assert learned >= 0.5 and learned >= random_rate + 0.4, (learned, random_rate, summary)
    # everything a run leaves behind
    for name in ("checkpoint.pt", "sailing.pt", "metrics.csv", "curves.png", "train.json"):
        assert (tmp_path / "run" / name).stat().st_size > 0


def _sampled_success(path, config, case, episodes=10):
    """Arrival rate of the policy's sampled actions in the training task."""
    from ilfas_cosim.envs.episode import SailingEpisode
    from ilfas_cosim.envs.helmsman import helmsman_for

    data = checkpoint.load(path)
    net = SailingNet(data["layout"]["obs_size"], int(data["hidden"]))
    net.load_state_dict(data["model"])
    task = SailingEpisode(config, load_harbour(config.world.map))
    wins = 0
    torch.manual_seed(0)
    try:
        for ep in range(episodes):
            obs = task.reset(str(case), 5000 + ep)
            helm = helmsman_for(config, task.heading_steps)  # course orders -> helm orders
            while True:
                if helm is not None:
                    helm.observe(obs)
                with torch.no_grad():
                    a, *_ = net.act(torch.as_tensor(obs))
                orders = a.numpy() if helm is None else helm.orders(a.numpy(), obs)
                obs, _, _, _, result = task.step(orders)
                if result is not None:
                    wins += result.outcome == "arrival"
                    break
    finally:
        task.close()
    return wins / episodes


def test_training_resumes_from_its_checkpoint(tiny, tmp_path):
    cur, cfg, _ = tiny
    out = tmp_path / "run"
    args = ["train", "--curriculum", str(cur), "--config", str(cfg), "--out", str(out),
            "--workers", "0", "--rollout", "256", "--quiet"]
    lr = PPOConfig().learning_rate

    def last_lr(ckpt: dict) -> float:
        return ckpt["optimizer"]["param_groups"][0]["lr"]

    assert main([*args, "--steps", "512"]) == 0
    first = checkpoint.load(out / "checkpoint.pt")
    assert first["train"]["env_steps"] == 512
    assert last_lr(first) == pytest.approx(lr * (1 - 256 / 512))  # annealed over 512
    assert main([*args, "--steps", "1024"]) == 0  # carries on, does not start over
    second = checkpoint.load(out / "checkpoint.pt")
    assert second["train"]["env_steps"] == 1024
    assert second["train"]["iteration"] == 4
    assert last_lr(second) == pytest.approx(lr * (1 - 768 / 1024))  # now over the new total
    rows = (out / "metrics.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 4  # header + one row per iteration, across both runs


def test_training_into_a_log_writes_status_lines_not_a_progress_bar(tiny, tmp_path, capsys,
                                                                     monkeypatch):
    """stderr a file (``nohup``, ``> log``): no bar redrawn with carriage returns, but a
    line of where the run stands at its start and every few minutes."""
    from ilfas_cosim.rl import train_log

    cur, cfg, _ = tiny
    monkeypatch.setattr(train_log, "STATUS_EVERY_S", 0.0)  # a line per update, here
    assert main(["train", "--curriculum", str(cur), "--config", str(cfg), "--out",
                 str(tmp_path / "run"), "--workers", "0", "--rollout", "256",
                 "--steps", "512"]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err and "step/s" not in err
    status = [line for line in err.splitlines() if " of 512 env steps, " in line]
    assert [line.split()[0] for line in status] == ["256", "512"]
    assert all("success" in line and "stage" in line for line in status)


def test_training_keeps_its_weights_every_so_many_steps_across_a_resume(tiny, tmp_path):
    cur, cfg, case = tiny
    out = tmp_path / "run"
    args = ["train", "--curriculum", str(cur), "--config", str(cfg), "--out", str(out),
            "--workers", "0", "--rollout", "256", "--quiet", "--keep-every", "500"]
    assert main([*args, "--steps", "768"]) == 0  # crosses 500 at 512
    assert main([*args, "--steps", "1280"]) == 0  # 1,024 crosses 1,000; 1,280 does not cross 1,500
    kept = sorted((out / "weights").glob("sailing-*.pt"))
    assert [k.name for k in kept] == ["sailing-000000512.pt", "sailing-000001024.pt"]
    first, second = (checkpoint.load(k, checkpoint.layout(load_config(cfg))) for k in kept)
    assert (first["train"]["env_steps"], second["train"]["env_steps"]) == (512, 1024)
    assert not torch.equal(first["model"]["actor.0.weight"], second["model"]["actor.0.weight"])
    last = checkpoint.load(out / "sailing.pt")
    assert last["train"]["env_steps"] == 1280  # sailing.pt stays the last weights
    assert main(["eval", "--case", str(case), "--config", str(cfg), "--policy",
                 str(kept[0]), "--episodes", "1", "--workers", "0", "--quiet"]) == 0


def test_eval_of_a_run_folder_sails_every_kept_weight_and_tables_them(tiny, tmp_path, capsys,
                                                                      monkeypatch):
    import json
    import shutil

    cur, cfg, case = tiny
    out = tmp_path / "run"
    assert main(["train", "--curriculum", str(cur), "--config", str(cfg), "--out", str(out),
                 "--workers", "0", "--rollout", "256", "--quiet", "--keep-every", "500",
                 "--steps", "1280"]) == 0
    other = tmp_path / "other_case.toml"  # the same traffic under another name: a 2nd column
    other.write_text(OPEN_WATER.replace('name = "open_water"', 'name = "other_case"'))
    capsys.readouterr()
    ev = ["eval", "--case", str(case), str(other), "--config", str(cfg), "--episodes", "1",
          "--workers", "0", "--quiet"]
    assert main([*ev, "--policy", str(out), "--json", str(tmp_path / "e.json")]) == 0
    printed = capsys.readouterr().out
    rows = json.loads((tmp_path / "e.json").read_text())
    assert [(r["policy"].rpartition("/")[2], r["case"].rpartition("/")[2]) for r in rows] == [
        (name, c) for name in ("sailing-000000512.pt", "sailing-000001024.pt", "sailing.pt")
        for c in ("open_water.toml", "other_case.toml")]
    assert [r["label"] for r in rows[::2]] == ["512 steps", "1,024 steps",
                                                "sailing.pt, 1,280 steps"]
    table = printed[printed.index("success / collisions"):].splitlines()
    assert "other_case" in table[1]
    assert [line.split("  ")[1].strip() for line in table[2:]] == [
        "512 steps", "1,024 steps", "sailing.pt, 1,280 steps"]
    # the weights folder, even as ".", is the same run, and a case named twice sails once
    monkeypatch.chdir(out / "weights")
    ev1 = ["eval", "--case", str(case), str(case), "--config", str(cfg), "--episodes", "1",
           "--workers", "0", "--quiet"]
    assert main([*ev1, "--policy", "."]) == 0
    assert capsys.readouterr().out.count(" with policy ") == 3
    # any folder of kept weights; a named policy wins over a folder of its name
    (tmp_path / "best").mkdir()
    shutil.copy(out / "weights" / "sailing-000001024.pt", tmp_path / "best")
    (tmp_path / "scripted").mkdir()
    monkeypatch.chdir(tmp_path)
    assert main([*ev1, "--policy", "best"]) == 0
    assert capsys.readouterr().out.count(" with policy ") == 1
    assert main([*ev1, "--policy", "scripted"]) == 0
    assert " with policy scripted " in capsys.readouterr().out
    # a folder without weights, or a --json that cannot be written: one line, nothing sailed
    (tmp_path / "empty").mkdir()
    for bad, why in ((["--policy", "empty"], "--keep-every"),
                     (["--policy", "best", "--json", "nowhere/e.json"], "no folder nowhere")):
        assert main([*ev1, *bad]) == 2
        captured = capsys.readouterr()
        assert captured.err.count("\n") == 1 and why in captured.err and not captured.out


def test_reuse_sailing_starts_from_trained_weights_and_bad_reuse_is_one_line(tiny, tmp_path,
                                                                              capsys):
    import json

    cur, cfg, _ = tiny
    base = ["train", "--curriculum", str(cur), "--config", str(cfg), "--workers", "0",
            "--rollout", "256", "--quiet", "--steps", "256"]
    assert main([*base, "--out", str(tmp_path / "a")]) == 0
    trained = checkpoint.load(tmp_path / "a" / "sailing.pt")["model"]
    # after one update it is still far nearer the weights it started from than a fresh net
    fresh = SailingNet(checkpoint.layout(load_config(cfg))["obs_size"]).state_dict()
    assert main([*base, "--out", str(tmp_path / "b"), "--reuse",
                 f"sailing={tmp_path / 'a' / 'sailing.pt'}"]) == 0
    reused = checkpoint.load(tmp_path / "b" / "sailing.pt")["model"]
    key = "actor.0.weight"
    assert (reused[key] - trained[key]).abs().max() < (reused[key] - fresh[key]).abs().max()
    summary = json.loads((tmp_path / "b" / "train.json").read_text())
    assert summary["sailing_from"].endswith("sailing.pt")
    capsys.readouterr()
    assert main([*base, "--out", str(tmp_path / "c"), "--reuse", "mission=x.pt"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--reuse control=PATH" in err


def test_a_resume_refuses_a_changed_curriculum_or_changed_starting_weights(tiny, tmp_path,
                                                                            capsys):
    import json
    import shutil

    cur, cfg, _ = tiny
    base = ["train", "--config", str(cfg), "--workers", "0", "--rollout", "256", "--quiet",
            "--steps", "256"]
    assert main([*base, "--curriculum", str(cur), "--out", str(tmp_path / "a")]) == 0
    start = tmp_path / "start.pt"
    shutil.copy(tmp_path / "a" / "sailing.pt", start)
    run_b = [*base, "--curriculum", str(cur), "--out", str(tmp_path / "b"),
             "--reuse", f"sailing={start}"]
    assert main(run_b) == 0
    made = json.loads((tmp_path / "b" / "train.json").read_text())
    assert len(made["sailing_from_sha256"]) == 64
    shutil.copy(tmp_path / "b" / "sailing.pt", start)  # the weights it began from change
    capsys.readouterr()
    assert main([*run_b, "--steps", "512"]) == 2  # the last --steps counts
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "started from other weights" in err
    # a comment does not change a curriculum; a threshold does
    text = cur.read_text()
    cur.write_text("# reworded\n" + text)
    assert main([*base, "--curriculum", str(cur), "--out", str(tmp_path / "a"),
                 "--steps", "512"]) == 0
    cur.write_text(text.replace("threshold = ", "threshold = 0.5 #", 1))
    capsys.readouterr()
    assert main([*base, "--curriculum", str(cur), "--out", str(tmp_path / "a"),
                 "--steps", "768"]) == 2
    assert "has changed" in capsys.readouterr().err


def _training_under_way(tiny, tmp_path):
    """A ``train`` process with one rollout worker, a few updates into a long budget;
    returns it, its arguments after the interpreter and its run folder."""
    import subprocess
    import sys
    import time

    cur, cfg, _ = tiny
    out = tmp_path / "run"
    args = [sys.executable, "-m", "ilfas_cosim", "train", "--curriculum", str(cur), "--config",
            str(cfg), "--out", str(out), "--workers", "1", "--rollout", "128", "--quiet"]
    proc = subprocess.Popen([*args, "--steps", "1000000"], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # until a few updates are in the metrics
        rows = (out / "metrics.csv").read_text().splitlines() if (out / "metrics.csv").exists() \
            else []
        if len(rows) > 3:
            break
        time.sleep(0.5)
    return proc, args[3:], out


def _resumes_from_its_checkpoint(args, out) -> None:
    saved = checkpoint.load(out / "checkpoint.pt")["train"]["env_steps"]
    assert saved >= 3 * 128
    assert main([*args, "--steps", str(saved + 256)]) == 0
    assert checkpoint.load(out / "checkpoint.pt")["train"]["env_steps"] == saved + 256


def test_an_interrupted_training_keeps_its_checkpoint_and_resumes(tiny, tmp_path):
    import signal

    proc, args, out = _training_under_way(tiny, tmp_path)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "run the same command to resume" in err, err
    assert "Traceback" not in err
    _resumes_from_its_checkpoint(args, out)


def _children(pid: int) -> list[tuple[int, str]]:
    """(pid, command line) of ``pid``'s child processes, from /proc."""
    from pathlib import Path

    out = []
    for p in Path("/proc").iterdir():
        try:
            if p.name.isdigit() and int((p / "stat").read_text().rsplit(")", 1)[1].split()[1]) \
                    == pid:
                out.append((int(p.name), (p / "cmdline").read_bytes().replace(b"\0", b" ")
                            .decode()))
        except (OSError, IndexError, ValueError):
            continue  # ended meanwhile
    return out


def test_a_rollout_worker_lost_mid_run_is_one_line_and_the_run_resumes(tiny, tmp_path):
    import os
    import signal

    proc, args, out = _training_under_way(tiny, tmp_path)
    workers = [pid for pid, cmd in _children(proc.pid) if "spawn_main" in cmd]
    assert len(workers) == 1
    os.kill(workers[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    lines = err.strip().splitlines()
    assert proc.returncode == 2 and "Traceback" not in err, err
    assert lines[-1].startswith("error: rollout worker rollout-0 died (exit code -9)")
    assert "run the same command to resume" in lines[-1]
    _resumes_from_its_checkpoint(args, out)


def test_a_worker_that_died_between_batches_is_one_line_at_the_next_batch():
    from ilfas_cosim.errors import CosimError
    from ilfas_cosim.rl.rollout import WorkerPool

    config = load_config()
    size = checkpoint.layout(config)["obs_size"]
    pool = WorkerPool(1, config, False, 1, 0, size, 16)
    try:
        pool.procs[0].kill()
        pool.procs[0].join(10)
        with pytest.raises(CosimError, match=r"rollout worker rollout-0 died \(exit code -9\); "
                                             r"the checkpoint is kept"):
            pool.collect(SailingNet(size, 16), 8, [["route_only"]])
    finally:
        pool.close()


def test_waiting_for_a_worker_does_not_count_time_spent_suspended():
    from ilfas_cosim.errors import CosimError
    from ilfas_cosim.rl.rollout import await_answer

    class Silent:  # a worker that never answers
        name, exitcode = "rollout-0", None

        def __init__(self, alive=True):
            self.alive = alive

        def poll(self, timeout):
            return False

        def is_alive(self):
            return self.alive

    # each poll is a one-second slice, but the first three took 100 s each: the machine
    # was suspended (Ctrl-Z, say), so only the slices after them count towards the timeout
    times = iter([0.0, 100.0, 200.0, 300.0, 301.0, 302.0, 303.0, 304.0, 305.0])
    ticks = []

    def clock():
        ticks.append(next(times))
        return ticks[-1]

    with pytest.raises(CosimError, match=r"rollout worker rollout-0 did not answer in 3 s; "
                                         r"the checkpoint is kept"):
        await_answer(Silent(), Silent(), timeout=3.0, clock=clock)
    assert ticks[-1] == 303.0
    with pytest.raises(CosimError, match="rollout worker rollout-0 died"):
        await_answer(Silent(), Silent(alive=False), timeout=3.0, clock=iter(range(99)).__next__)


def test_coma_trains_with_self_play_neighbours(tmp_path):
    cur = tmp_path / "c.toml"
    cur.write_text('name = "sp"\ndescription = "t"\n[promotion]\nwindow = 5\nthreshold = 1.0\n'
                   'replay = 0.0\n[[stages]]\nname = "in"\nkind = "global"\n'
                   'cases = { inward_2 = 1.0 }\n')
    tc = TrainConfig(curriculum=str(cur), out=tmp_path / "run", workers=0, algo="coma",
                     self_play=True, max_env_steps=512, ppo=PPOConfig(rollout_steps=256))
    trainer = Trainer(load_config(), tc, log=lambda m: None)
    assert trainer.max_agents == 3
    before = [p.clone() for p in trainer.net.parameters()]
    s = trainer.train(progress=False)
    assert s["agent_steps"] > s["env_steps"]  # the neighbours learned alongside
    assert any(not torch.equal(a, b) for a, b in zip(before, trainer.net.parameters()))
    import csv

    with open(tmp_path / "run" / "metrics.csv") as fh:
        row = list(csv.DictReader(fh))[-1]
    for key in ("value", "policy_loss", "value_loss", "entropy", "approx_kl"):
        assert math.isfinite(float(row[key])), key


# --------------------------------------------------------------------------- bad input
def test_a_checkpoint_from_another_observation_layout_is_one_line(tmp_path, capsys):
    net = SailingNet(10)
    path = tmp_path / "other.pt"
    checkpoint.save(path, {"layout": {"obs_size": 10, "lidar_rays": 2, "tracked_ships": 0},
                           "hidden": 128, "model": net.state_dict(), "train": {}})
    assert main(["eval", "--case", "route_only", "--policy", str(path), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "observation layout" in err


def test_a_corrupt_checkpoint_is_one_line(tmp_path, capsys):
    path = tmp_path / "bad.pt"
    path.write_bytes(b"definitely not a checkpoint")
    assert main(["run", "--case", "inward_2", "--policy", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "corrupt" in err


def test_a_curriculum_naming_unknown_cases_is_one_line(tmp_path, capsys):
    cur = tmp_path / "c.toml"
    cur.write_text('name = "x"\ndescription = "t"\n[[stages]]\nname = "a"\nkind = "global"\n'
                   'cases = { nowhere_9 = 1.0 }\n')
    assert main(["train", "--curriculum", str(cur), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nowhere_9" in err


def test_a_checkpoint_sails_the_own_ship_over_the_bus_and_in_eval(tmp_path, capsys):
    config = load_config()
    layout = checkpoint.layout(config)
    path = tmp_path / "sailing.pt"
    checkpoint.save(path, {"layout": layout, "hidden": 128, "train": {},
                           "model": SailingNet(layout["obs_size"]).state_dict()})
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[simulation]\nmax_time = 60.0\n[recording]\ndir = "{tmp_path / "rec"}"\n')
    assert main(["run", "--case", "inward_2", "--policy", str(path), "--config", str(cfg)]) == 0
    assert "episode 0:" in capsys.readouterr().out
    assert main(["eval", "--case", "inward_2", "--policy", str(path), "--episodes", "2",
                 "--config", str(cfg), "--quiet", "--json", str(tmp_path / "e.json")]) == 0
    out = capsys.readouterr().out
    assert "2 episodes" in out and "success" in out
    import json

    r = json.loads((tmp_path / "e.json").read_text())
    assert r["episodes"] == 2 and 0.0 <= r["success"] <= 1.0


def test_control_trained_briefly_tracks_a_heading_step_better_than_untrained(tmp_path,
                                                                             capsys):
    out = tmp_path / "ctl"
    assert main(["control", "train", "--steps", "30000", "--out", str(out), "--quiet",
                 "--eval-seeds", "3"]) == 0
    import json

    table = json.loads((out / "control.json").read_text())["tracking"]
    learned, untrained = table["learned Control"], table["untrained Control"]
    assert learned["heading_rms_deg"] < untrained["heading_rms_deg"] - 2.0, table
    assert learned["rudder_rms_deg"] > 1.0  # it steers (the untrained one barely does)
    assert "PID autopilot" in capsys.readouterr().out
    data = checkpoint.load(out / "control.pt", fmt=checkpoint.CONTROL_FORMAT)
    assert data["vessel"] == "autonomous_ship"
    with pytest.raises(checkpoint.CheckpointError, match="not an ilfas-cosim Sailing"):
        checkpoint.load(out / "control.pt")


def test_the_mission_goal_leads_the_ship_along_its_route(harbour):
    from ilfas_cosim.envs.mission import Mission, MissionLayer

    layer = MissionLayer(harbour)
    survey = (-100.0, 800.0)
    route = layer.start(0, np.array([-900.0, 800.0]),
                        Mission("survey", (survey, (-900.0, 800.0))), reach=50.0,
                        lookahead=150.0)
    ship = np.array([[-900.0, 800.0, 0.0]])
    goal = route.waypoint
    assert abs(np.hypot(*(goal - ship[0, :2])) - 150.0) < 30.0  # a look-ahead on
    # 120 m abeam of the path, 200 m on: its place on the path is its projection
    ship[0, :2] = route.point_at(200.0) + np.array([0.0, 120.0])
    gained = layer.update(ship)[0]
    # it gained 200 m along the path but is 120 m off it
    assert 50.0 < gained < 110.0 and abs(route.s - 200.0) < 30.0
    # the goal stops at the survey point until the ship gets there, then goes on
    for s in np.arange(250.0, route.stops[0] - 79.0, 50.0):  # sail on along it
        ship[0, :2] = route.point_at(s)
        layer.update(ship)
    assert np.allclose(route.waypoint, survey, atol=1.0)
    ship[0, :2] = survey
    layer.update(ship)
    assert route.stop == 1 and np.hypot(*(route.waypoint - np.array(survey))) > 100.0


def test_an_exam_episode_is_sailed_greedily_and_not_trained_on(tiny):
    from ilfas_cosim.cases.curriculum_run import Episode
    from ilfas_cosim.rl.rollout import Collector

    _, cfg, case = tiny
    collector = Collector(load_config(cfg), False, 1, seed=0)
    net = SailingNet(checkpoint.layout(load_config(cfg))["obs_size"])
    [exam] = collector.collect(net, 20, [Episode(str(case), 0, False, exam=True)])
    assert not exam.valid.any()  # counted as steps, masked from PPO
    with torch.no_grad():  # and each action is the network's most likely one
        greedy, *_ = net.act(torch.as_tensor(exam.obs[:, 0]), greedy=True)
    assert np.array_equal(exam.actions[:, 0], greedy.numpy())
    collector.tags = [Episode(str(case), 0, False)]  # the next episode trains
    collector.obs = None
    [train] = collector.collect(net, 20, [Episode(str(case), 0, False)])
    assert train.valid.all()
    collector.close()


def test_no_update_is_made_while_a_final_exam_is_dealt(tiny, tmp_path):
    cur, cfg, _ = tiny
    text = cur.read_text().replace("replay = 0.0\n", "replay = 0.0\nexams = 0.25\n"
                                   "final_exam_after = 3\n")
    cur.write_text(text)
    tc = TrainConfig(curriculum=str(cur), out=tmp_path / "run", workers=0, seed=0,
                     max_env_steps=10_000, ppo=PPOConfig(rollout_steps=64))
    trainer = Trainer(load_config(cfg), tc, log=lambda m: None)
    pool = trainer.make_pool()

    def weights():
        return torch.cat([p.detach().flatten().clone() for p in trainer.net.parameters()])

    try:
        before = weights()
        trainer.iterate(pool)
        assert not torch.equal(before, weights())  # training: an update
        trainer.run.in_final, trainer.run.finals = True, 1  # a final begins
        before = weights()
        row = trainer.iterate(pool)
        assert torch.equal(before, weights()) and "policy_loss" not in row
    finally:
        pool.close()


def test_a_stage_given_up_is_not_reported_as_passed(tiny, tmp_path):
    cur, cfg, case = tiny
    capped = cur.read_text().replace('kind = "global"\n', 'kind = "global"\nmax_episodes = 20\n')
    cur.write_text(capped
                   + f'[[stages]]\nname = "again"\ncases = {{ "{case}" = 1.0 }}\n'
                   + f'[[stages]]\nname = "last"\ncases = {{ "{case}" = 1.0 }}\n')
    tc = TrainConfig(curriculum=str(cur), out=tmp_path / "run", workers=0, seed=0)
    trainer = Trainer(load_config(cfg), tc, log=lambda m: None)
    for _ in range(20):  # the first stage fails every one of its episodes
        trainer.run.record(trainer.run.next_episode(), success=False)
    for _ in range(20):  # the second passes its window
        e = trainer.run.next_episode()
        trainer.run.record(e, success=e.stage == 1)
    s = trainer.summary("test")
    assert trainer.run.stage == 2
    assert s["stages_passed"] == ["again"] and s["stages_given_up"] == ["leg"]


def test_the_second_harbour_gives_every_mission_a_route_in_its_starboard_lanes():
    from ilfas_cosim.cases.files import load_case_file
    from ilfas_cosim.paths import project_root

    config = load_config(project_root() / "cases" / "second_harbour" / "config.toml")
    harbour = load_harbour(config.world.map)
    assert harbour.name != load_harbour(load_config().world.map).name
    own = load_case_file("second_harbour/route_only_b", harbour).own
    planner = RoutePlanner(harbour)
    missions = ((own.start, own.goal), *((s, g) for s, g, _ in own.alternatives))
    assert len(missions) == 6
    for start, goal in missions:
        path = np.array(planner.path(np.asarray(start[:2]), np.asarray(goal)))
        assert len(path) > 20 and np.allclose(path[-1], goal)
        assert not harbour.on_obstacle(path[:, 0], path[:, 1]).any()
        mid, step = 0.5 * (path[1:] + path[:-1]), np.diff(path, axis=0)
        for lane in harbour.of_kind("channel_lane"):  # never against a lane's direction
            h = math.radians(float(lane.properties["heading_deg"]))
            inside = lane.contains(mid[:, 0], mid[:, 1])
            along = step[inside] @ np.array([math.cos(h), math.sin(h)])
            assert (along >= -1e-6).all(), lane.name


def test_learned_control_commands_every_control_period_of_a_longer_decision(tmp_path, harbour):
    from ilfas_cosim.cases.files import load_case_file
    from ilfas_cosim.envs.traffic import CaseTraffic
    from ilfas_cosim.rl.control import ControlNet
    from ilfas_cosim.rl.control_layer import control_layer

    path = tmp_path / "control.pt"
    checkpoint.save(path, {"model": ControlNet().state_dict(), "hidden": 64,
                           "vessel": "autonomous_ship", "control_period": 1.0},
                    checkpoint.CONTROL_FORMAT)
    config = load_config()
    assert config.simulation.decision_period == 3.0
    traffic = CaseTraffic(load_case_file("route_only", harbour), config,
                          control=control_layer(path, config))
    sim = traffic.sim
    calls = []
    act = sim.control.before_step
    sim.control.before_step = lambda ex: (calls.append(ex.step_count), act(ex))
    traffic.reset(0)
    for _ in range(4):
        sim.step(np.ones((len(sim.ids), 2), int))
    assert np.diff(calls).tolist() == [10] * 11  # every 1 s (10 communication steps)
    traffic.sim.close()
    bad = tmp_path / "slow.pt"
    checkpoint.save(bad, {"model": ControlNet().state_dict(), "hidden": 64,
                          "vessel": "autonomous_ship", "control_period": 2.0},
                    checkpoint.CONTROL_FORMAT)
    with pytest.raises(checkpoint.CheckpointError, match="does not divide"):
        CaseTraffic(load_case_file("route_only", harbour), config,
                    control=control_layer(bad, config))


def test_the_same_training_command_repeats_exactly_with_parallel_workers(tmp_path):
    """Each rollout worker seeds its own sampling, so a run can be repeated (a spawned
    process would otherwise seed torch from the OS)."""
    rows = []
    for name in ("a", "b"):
        out = tmp_path / name
        assert main(["train", "--curriculum", "ilfas", "--out", str(out), "--steps", "1024",
                     "--rollout", "256", "--workers", "2", "--seed", "3", "--quiet"]) == 0
        rows.append((out / "metrics.csv").read_text().splitlines())
    keep = [i for i, h in enumerate(rows[0][0].split(",")) if h not in ("wall_time",
                                                                          "steps_per_s")]
    a, b = ([[r.split(",")[i] for i in keep] for r in rs] for rs in rows)
    assert len(a) >= 3 and a == b


def test_eval_breaks_a_many_mission_case_down_by_mission(tmp_path):
    from ilfas_cosim.rl.evaluate import evaluate, report

    cfg = tmp_path / "c.toml"
    cfg.write_text("[simulation]\nmax_time = 30.0\n")
    r = evaluate(load_config(cfg), "route_only", "keep", 8)
    missions = r["by_mission"]
    assert 1 < len(missions) <= 6  # route_only has six; eight episodes draw several
    assert sum(m["episodes"] for m in missions.values()) == 8
    assert all(m["failures"] == {"timeout": m["episodes"]} and m["success"] == 0.0
               for m in missions.values())  # 30 s reaches no goal
    assert {name.split(" from ")[0] for name in missions} <= {
        "berth_1", "berth_5", "offshore_south", "offshore_southeast", "offshore_southwest"}
    text = report(r)
    for name, m in missions.items():
        assert f"  {name}: 0/{m['episodes']} arrived, timeout {m['episodes']}" in text
    assert evaluate(load_config(cfg), "inward_2", "keep", 1)["by_mission"] == {}


def test_eval_in_worker_processes_gives_the_figures_of_one_process(tmp_path, capsys):
    """Each episode depends on its seed alone, so sailing them side by side changes no
    figure; the learned pilot, its routes and the control-action counts included."""
    from ilfas_cosim.rl.evaluate import evaluate

    cfg = tmp_path / "c.toml"
    cfg.write_text("[simulation]\nmax_time = 120.0\n")
    config = load_config(cfg)
    one = evaluate(config, "route_only", "learned", 4, seed=10_003)
    seen = []
    two = evaluate(config, "route_only", "learned", 4, seed=10_003, workers=2,
                   progress=lambda ep, s: seen.append(ep))
    assert one == two and sorted(seen) == list(range(4))
    assert one["speed_actions"] + one["steering_actions"] > 0
    assert len(one["by_mission"]) > 1
    out = tmp_path / "e.json"
    assert main(["eval", "--case", "route_only", "--episodes", "2", "--config", str(cfg),
                 "--workers", "2", "--json", str(out), "--quiet"]) == 0
    assert json.loads(out.read_text())["episodes"] == 2
    capsys.readouterr()
    assert main(["eval", "--case", "route_only", "--workers", "-1"]) == 2
    assert capsys.readouterr().err.strip() == "error: --workers must be >= 0, got -1"


def test_the_trainer_deals_each_training_episode_its_mission_under_missions_by(tmp_path):
    from ilfas_cosim.cases.files import load_case_file

    cur = tmp_path / "m.toml"
    cur.write_text('name = "m"\n[promotion]\nwindow = 20\nreplay = 0.0\n'
                   'missions_by = "failures"\n[[stages]]\nname = "route"\n'
                   'cases = { route_only = 1.0 }\n')
    cfg = tmp_path / "config.toml"
    cfg.write_text("[simulation]\nmax_time = 30.0\n")  # ten decisions: no goal is reached
    tc = TrainConfig(curriculum=str(cur), out=tmp_path / "run", workers=0, seed=0,
                     max_env_steps=10_000, ppo=PPOConfig(rollout_steps=160))  # 2 a slot
    trainer = Trainer(load_config(cfg), tc, log=lambda m: None)
    assert trainer.run.missions == {"route_only": 6}
    pool = trainer.make_pool()
    try:
        trainer.iterate(pool)
    finally:
        pool.close()
    harbour = load_harbour(load_config(cfg).world.map)
    choices = load_case_file("route_only", harbour).own.choices
    results = list(trainer.results)
    assert len(results) >= 10
    for r in results:  # the episode sailed the mission it was dealt
        start, goal, _ = choices[r.tag.mission]
        assert r.mission_name == f"{harbour.name_of(goal)} from ({start[0]:.0f}, {start[1]:.0f})"
    assert len({r.tag.mission for r in results}) > 1


def test_eval_counts_collisions_by_encounter_and_ship_struck(rear_end_case):
    from ilfas_cosim.rl.evaluate import evaluate, report

    r = evaluate(load_config(None), str(rear_end_case), "keep", 2)
    assert r["collisions"] == 1.0
    assert r["collisions_by"] == {"overtaking": {"episodes": 2, "with": {"slow_tug_1": 2}}}
    assert "  collisions overtaking: 2 (slow_tug_1 2)" in report(r)
    quiet = evaluate(load_config(None), "inward_2", "scripted", 1)
    assert quiet["success"] == 1.0 and quiet["collisions_by"] == {}


# --------------------------------------------------------------------------- replay anchor
def _metrics(run: Path) -> list[dict]:
    import csv

    with open(run / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_the_anchor_pulls_the_policy_to_its_teacher_only_where_rows_are_anchored():
    """With no advantage to follow, an update moves π towards the teacher on the states of
    anchored rows; the same update without anchor weights leaves it where it was."""
    from ilfas_cosim.rl.ppo import anchor_kl, update

    torch.manual_seed(0)
    start, teacher = SailingNet(8, 16), SailingNet(8, 16)
    with torch.no_grad():  # a teacher far from uniform
        teacher.actor[-1].weight.mul_(300.0)
    obs = torch.randn(256, 8)
    with torch.no_grad():
        action, logp, _, value = start.act(obs)
    anchored = (torch.arange(len(obs)) < 64).numpy()

    def kl_after(weight: np.ndarray) -> tuple[float, dict]:
        student = SailingNet(8, 16)
        student.load_state_dict(start.state_dict())
        batch = {"obs": obs.numpy(), "actions": action.numpy(), "logp": logp.numpy(),
                 "advantages": np.zeros(len(obs), np.float32), "returns": value.numpy(),
                 "values": value.numpy(), "anchor": weight.astype(np.float32)}
        opt = torch.optim.Adam(student.parameters(), lr=3e-3)
        stats = update(student, opt, batch, PPOConfig(epochs=20), np.random.default_rng(0),
                       teacher)
        with torch.no_grad():
            rows = torch.as_tensor(anchored)
            return float(anchor_kl(student.log_pmf(obs[rows]),
                                   teacher.log_pmf(obs[rows])).mean()), stats

    with torch.no_grad():
        before = float(anchor_kl(start.log_pmf(obs[torch.as_tensor(anchored)]),
                                 teacher.log_pmf(obs[torch.as_tensor(anchored)])).mean())
    pulled, stats = kl_after(np.where(anchored, 1.0, 0.0))
    free, free_stats = kl_after(np.zeros(len(obs)))
    assert stats["anchor_kl"] > 0 and free_stats["anchor_kl"] == 0
    assert pulled < 0.5 * before  # towards the teacher
    assert free == pytest.approx(before, rel=0.1)  # no anchor, no pull


def test_anchored_replays_carry_their_weight_and_the_checkpoint_keeps_the_teacher(
        tiny, tmp_path, capsys):
    cur, cfg, case = tiny
    text = cur.read_text().replace("replay = 0.0\n", "replay = 0.5\n") + (
        f'[[stages]]\nname = "again"\nkind = "local"\ncases = {{ "{case}" = 1.0 }}\n'
        "anchor = 2.0\n")
    cur.write_text(text)
    from ilfas_cosim.cases.curriculum import load_curriculum
    from ilfas_cosim.cases.curriculum_run import CurriculumRun

    run = CurriculumRun(load_curriculum(cur), seed=0)
    run.start_at("again")
    dealt = [run.next_episode() for _ in range(40)]
    assert {e.anchor for e in dealt if e.replay} == {2.0}
    assert {e.anchor for e in dealt if not e.replay} == {0.0}
    # a run from other weights at the anchored stage: the teacher is where it began
    first = tmp_path / "first"
    base = ["train", "--curriculum", str(cur), "--config", str(cfg), "--workers", "0",
            "--rollout", "128", "--quiet"]
    assert main([*base, "--out", str(first), "--steps", "256", "--until", "leg"]) in (0, 1)
    out = tmp_path / "run"
    args = [*base, "--out", str(out), "--from-stage", "again", "--reuse",
            f"sailing={first / 'sailing.pt'}"]
    assert main([*args, "--steps", "512"]) == 0
    ck = checkpoint.load(out / "checkpoint.pt")
    began = checkpoint.load(first / "sailing.pt")["model"]
    assert all(torch.equal(ck["anchor"][k], began[k]) for k in began)
    assert not all(torch.equal(ck["model"][k], began[k]) for k in began)  # it trained on
    assert any(float(r["anchor_kl"]) > 0 for r in _metrics(out))
    assert main([*args, "--steps", "768"]) == 0  # resumed: the same teacher
    again = checkpoint.load(out / "checkpoint.pt")
    assert all(torch.equal(again["anchor"][k], began[k]) for k in began)
    # COMA is anchored the same way
    coma = [*args[:-1], f"sailing={first / 'sailing.pt'}", "--algo", "coma", "--self-play"]
    coma[coma.index(str(out))] = str(tmp_path / "coma")
    assert main([*coma, "--steps", "512"]) == 0
    assert any(float(r["anchor_kl"]) > 0 for r in _metrics(tmp_path / "coma"))
    # an anchored stage needs the weights it began with; a negative anchor is a slip
    capsys.readouterr()
    assert main([*base, "--out", str(tmp_path / "no"), "--from-stage", "again",
                 "--steps", "128"]) == 2
    assert "give them with --reuse sailing=PATH" in capsys.readouterr().err
    cur.write_text(text.replace("anchor = 2.0", "anchor = -1.0"))
    assert main([*base, "--out", str(tmp_path / "bad"), "--steps", "128"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "stages[1].anchor must be >= 0" in err


# ------------------------------------------------------------------ teach-student (teacher)
def test_imitation_teaches_the_teachers_orders_only_on_taught_rows():
    """With no advantage to follow, an update makes the taught rows' greedy orders the
    teacher's; rows with no imitation weight are not pulled."""
    from ilfas_cosim.rl.ppo import update

    torch.manual_seed(0)
    start = SailingNet(8, 16)
    obs = torch.randn(256, 8)
    with torch.no_grad():
        action, logp, _, value = start.act(obs)
    orders = np.where(obs[:, :1].numpy() > 0, [[0, 2]], [[2, 0]]).astype(np.int64)
    taught = (torch.arange(len(obs)) < 128).numpy()

    def greedy_after(weight: np.ndarray) -> tuple[np.ndarray, dict]:
        student = SailingNet(8, 16)
        student.load_state_dict(start.state_dict())
        batch = {"obs": obs.numpy(), "actions": action.numpy(), "logp": logp.numpy(),
                 "advantages": np.zeros(len(obs), np.float32), "returns": value.numpy(),
                 "values": value.numpy(), "anchor": np.zeros(len(obs), np.float32),
                 "teacher": orders, "imitation": weight.astype(np.float32)}
        opt = torch.optim.Adam(student.parameters(), lr=3e-3)
        stats = update(student, opt, batch, PPOConfig(epochs=20), np.random.default_rng(0))
        with torch.no_grad():
            return student.log_pmf(obs).argmax(-1).numpy(), stats

    with torch.no_grad():
        before = start.log_pmf(obs).argmax(-1).numpy()
    after, stats = greedy_after(np.where(taught, 1.0, 0.0))
    free, free_stats = greedy_after(np.zeros(len(obs)))
    assert stats["imitation"] > 0 and free_stats["imitation"] == 0
    agree = (after == orders).all(-1)
    assert agree[taught].mean() > 0.9 > (before == orders).all(-1)[taught].mean()
    assert agree[~taught].mean() > 0.8  # the same rule, learnt on the taught half, holds
    assert (free == orders).all(-1).mean() < 0.5  # no imitation weight, no pull


def test_a_taught_stage_deals_its_teacher_and_the_rollout_carries_its_orders(tiny, tmp_path,
                                                                           capsys):
    from ilfas_cosim.cases.curriculum import load_curriculum
    from ilfas_cosim.cases.curriculum_run import CurriculumRun, Episode
    from ilfas_cosim.rl.rollout import Collector

    cur, cfg, case = tiny
    text = cur.read_text().replace("replay = 0.0\n", "replay = 0.5\n") + (
        f'[[stages]]\nname = "taught"\nkind = "local"\ncases = {{ "{case}" = 1.0 }}\n'
        'teacher = "colreg"\nimitation = 0.5\n')
    cur.write_text(text)
    run = CurriculumRun(load_curriculum(cur), seed=0)
    run.start_at("taught")
    dealt = [run.next_episode() for _ in range(40)]
    assert {(e.teacher, e.imitation) for e in dealt if not e.replay} == {("colreg", 0.5)}
    assert {(e.teacher, e.imitation) for e in dealt if e.replay} == {(None, 0.0)}
    # the collector asks the teacher for the own ship's orders on the student's own states
    collector = Collector(load_config(cfg), False, 1, seed=0, num_envs=2)
    try:
        taught, untaught = collector.collect(
            SailingNet(obs_size(load_config(cfg)), 16), 128,
            [Episode(str(case), 0, False, teacher="colreg", imitation=0.5),
             Episode(str(case), 0, False)])
    finally:
        collector.close()
    assert (taught.imitation[taught.valid] == 0.5).all()
    assert (untaught.imitation == 0).all() and (untaught.teacher == 0).all()
    orders = taught.teacher[taught.valid]
    assert orders.min() >= 0 and orders.max() <= 2 and (orders != KEEP).any()
    # a teacher that is not a scripted pilot, or a weight without one, is one line
    base = ["train", "--curriculum", str(cur), "--config", str(cfg), "--workers", "0",
            "--rollout", "128", "--quiet", "--steps", "128"]
    for bad, words in (
            (text.replace('teacher = "colreg"', 'teacher = "learned"'), "teacher must be one of"),
            (text.replace('teacher = "colreg"', "teacher = 5"), "teacher must be one of colreg"),
            (text.replace("imitation = 0.5", "imitation = -1"), "imitation must be a number > 0"),
            (text.replace('teacher = "colreg"\n', ""), "imitation needs a teacher")):
        cur.write_text(bad)
        capsys.readouterr()
        assert main([*base, "--out", str(tmp_path / "bad")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"stages[1].{words}" in err
    cur.write_text(text)
    assert main([*base, "--out", str(tmp_path / "coma"), "--algo", "coma"]) == 2
    assert "which --algo ppo learns from" in capsys.readouterr().err


def test_train_validate_sails_every_kept_set_on_the_suite_and_keeps_the_best(tiny, tmp_path,
                                                                             capsys):
    import csv
    import json

    cur, cfg, case = tiny
    suite = tmp_path / "val.toml"
    suite.write_text(f'name = "val"\nseed = 2_000_000_000_000\n[[cases]]\ncase = "{case}"\n'
                     'episodes = 2\n')
    out = tmp_path / "run"
    assert main(["train", "--curriculum", str(cur), "--config", str(cfg), "--out", str(out),
                 "--workers", "0", "--rollout", "256", "--steps", "1024", "--keep-every",
                 "500", "--validate", str(suite)]) == 0
    rows = list(csv.DictReader(open(out / "validation.csv")))
    assert [int(r["env_steps"]) for r in rows] == [512, 1024]
    assert all(0.0 <= float(r["score"]) <= 1.0 for r in rows)
    best = max(reversed(rows), key=lambda r: float(r["score"]))
    kept = checkpoint.load(out / "best.pt")
    assert kept["train"]["env_steps"] == int(best["env_steps"])
    assert json.loads((out / "train.json").read_text())["validation"]["best"]["env_steps"] \
        == best["env_steps"]
    assert "validation (" in capsys.readouterr().err


@pytest.mark.parametrize("extra, words", [
    (["--validate", "imazu", "--keep-every", "500"], "'imazu' is a test suite"),
    (["--validate", "validation"], "give --keep-every STEPS too"),
])
def test_train_validate_refuses_a_test_suite_and_needs_kept_weights(tiny, tmp_path, capsys,
                                                                    extra, words):
    cur, cfg, _ = tiny
    assert main(["train", "--curriculum", str(cur), "--config", str(cfg), "--out",
                 str(tmp_path / "run"), "--steps", "256", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert not (tmp_path / "run").exists()
