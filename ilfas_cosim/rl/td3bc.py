"""TD3+BC (Fujimoto & Gu 2021): offline retraining of the Control layer from recordings.

The teach-student objective of Formula 5, computed from logged transitions: the reward of a
step is -||target - state reached||² (:func:`.control.tracking_reward`), and Control
maximises its discounted sum. TD3 learns two critics Q(o, a) from the logged steps and a
deterministic actor that climbs them; the behaviour-cloning term keeps the actor near
commands the logs contain, where the critics can be trusted, so it improves on the logging
Control instead of copying it:

    actor loss = -λ Q₁(o, π(o)) + (π(o) - a_logged)²,   λ = α / mean |Q₁(o, π(o))|

(the cloning term only on steps whose target is the logged one).

**Target relabelling.** A step taken towards one target says just as much about any other
target: the reward of (state, command, next state) for another target is computed exactly.
A share ``relabel`` of each minibatch swaps in a target drawn around the ship's state, so
the critics see commands and errors the logging Control never combined (a PID turning to
port while the new target lies to starboard). A relabelled propeller command that this
Control could not give is left with its logged target.

The actor is a :class:`.control.ControlNet` with a tanh-squashed mean, so the harbour's
:class:`.control.LearnedControl` runs it like a PPO-trained one.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from ..cosim.geometry import wrap_pi
from ..models.networks import mlp
from .control import CONTROL_FEATURES, Actuation, ControlNet, tracking_reward
from .transitions import ControlDataset


@dataclass
class TD3BCConfig:
    steps: int = 20_000  # gradient steps
    batch_size: int = 256
    learning_rate: float = 3e-4
    gamma: float = 0.95  # per recorded step: a horizon of about 20 steps
    tau: float = 0.005  # target networks' soft-update rate
    policy_noise: float = 0.2  # target policy smoothing
    noise_clip: float = 0.5
    policy_delay: int = 2  # critic updates per actor update
    alpha: float = 2.5  # weight of Q against behaviour cloning
    relabel: float = 0.5  # share of each minibatch with a relabelled target
    relabel_heading: float = math.radians(40.0)  # relabelled targets: up to this off the bow
    hidden: int = 64  # actor (ControlNet) width
    critic_hidden: int = 256
    validation: float = 0.1  # share of episodes held out
    eval_every: int = 1000
    seed: int = 0


class Critic(nn.Module):
    """Twin Q(o, a)."""

    def __init__(self, hidden: int) -> None:
        super().__init__()
        self.q1 = mlp(CONTROL_FEATURES + 2, hidden, 1, 1.0)
        self.q2 = mlp(CONTROL_FEATURES + 2, hidden, 1, 1.0)

    def forward(self, obs: torch.Tensor,
                action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([obs, action], -1)
        return self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)


class Batches:
    """Minibatches of (o, a, r, o') from a :class:`ControlDataset`, targets relabelled."""

    def __init__(self, data: ControlDataset, rows: np.ndarray, cfg: TD3BCConfig,
                 rng: np.random.Generator) -> None:
        self.a = {k: v[rows] for k, v in data.arrays.items()}
        self.base = Actuation(data.vessels)  # one row per vessel; rows taken per batch
        self.heading_step = np.array([v.heading_step for v in data.vessels])
        self.speed_step = np.array([v.speed_step for v in data.vessels])
        self.U = np.array([v.service_speed for v in data.vessels])
        self.cfg, self.rng, self.n = cfg, rng, len(rows)

    def sample(self, size: int | None = None, relabel: float | None = None,
               rows: np.ndarray | None = None) -> dict[str, torch.Tensor]:
        rng, a = self.rng, self.a
        i = rows if rows is not None else rng.integers(0, self.n, size)
        ship = a["vessel"][i]
        act = self.base.take(ship)
        s0, s1 = a["state"][i].astype(np.float64), a["next_state"][i].astype(np.float64)
        target, next_target = a["target"][i].astype(np.float64), a["next_target"][i].copy()
        command = a["command"][i].astype(np.float64)
        share = self.cfg.relabel if relabel is None else relabel
        swap = rng.random(len(i)) < share
        if swap.any():
            new = target.copy()
            new[swap, 1] = s0[swap, 2] + rng.uniform(-1, 1, swap.sum()) * \
                self.cfg.relabel_heading
            new[swap, 0] = np.clip(s0[swap, 3] + rng.uniform(-1.5, 1.5, swap.sum())
                                   * self.speed_step[ship][swap],
                                   0.25 * self.U[ship][swap], 1.3 * self.U[ship][swap])
            fits = np.abs(act.action_of(command, new[:, 0])[:, 1]) <= 1.0
            swap &= fits
            target[swap] = new[swap]
            next_target[swap] = new[swap]
        action = np.clip(act.action_of(command, target[:, 0]), -1.0, 1.0)
        obs = act.observe(s0, target, a["environment"][i]).copy()
        nobs = act.observe(s1, next_target, a["next_environment"][i]).copy()
        dh = wrap_pi(target[:, 1] - s1[:, 2])
        reward = tracking_reward(dh, target[:, 0] - s1[:, 3], self.heading_step[ship],
                                 self.speed_step[ship])
        return {"obs": torch.as_tensor(obs), "actions": torch.as_tensor(action),
                "logged": torch.as_tensor(~swap, dtype=torch.float32),
                "rewards": torch.as_tensor(reward, dtype=torch.float32),
                "next_obs": torch.as_tensor(nobs)}


def train_td3bc(data: ControlDataset, cfg: TD3BCConfig,
                log: Callable[[dict], None] | None = None) -> tuple[ControlNet, list]:
    """Train the actor for ``cfg.steps`` gradient steps; returns it and one stats row per
    ``eval_every`` steps (critic TD error, distance to the logged commands and the critic's
    estimate of the gain over them, on training and held-out episodes)."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)  # small networks: threads only contend
    rng = np.random.default_rng(cfg.seed)
    train_rows, val_rows = data.split(cfg.validation, cfg.seed)
    batches = Batches(data, train_rows, cfg, rng)
    val = Batches(data, val_rows, cfg, np.random.default_rng(cfg.seed + 1)) \
        if len(val_rows) else None
    actor = ControlNet(CONTROL_FEATURES, cfg.hidden, squash=True)
    actor_target = copy.deepcopy(actor)
    critic = Critic(cfg.critic_hidden)
    critic_target = copy.deepcopy(critic)
    actor_opt = torch.optim.Adam(actor.mean.parameters(), lr=cfg.learning_rate)
    critic_opt = torch.optim.Adam(critic.parameters(), lr=cfg.learning_rate)
    rows: list[dict] = []

    def td_target(b: dict[str, torch.Tensor]) -> torch.Tensor:
        with torch.no_grad():
            noise = (torch.randn_like(b["actions"]) * cfg.policy_noise).clamp(
                -cfg.noise_clip, cfg.noise_clip)
            a2 = (actor_target.command(b["next_obs"]) + noise).clamp(-1.0, 1.0)
            q1, q2 = critic_target(b["next_obs"], a2)
            return b["rewards"] + cfg.gamma * torch.min(q1, q2)

    def figures(b: dict[str, torch.Tensor]) -> dict:
        with torch.no_grad():
            y = td_target(b)
            q1, q2 = critic(b["obs"], b["actions"])
            pi = actor.command(b["obs"])
            return {"td_error": float(((q1 - y) ** 2).mean()),
                    "bc_distance": float(((pi - b["actions"]) ** 2).sum(-1).mean()),
                    "q_gain": float((critic(b["obs"], pi)[0] - q1).mean())}

    probe = None if val is None else val.sample(rows=np.arange(min(val.n, 4096)),
                                                relabel=0.0)
    for step in range(1, cfg.steps + 1):
        b = batches.sample(cfg.batch_size)
        y = td_target(b)
        q1, q2 = critic(b["obs"], b["actions"])
        critic_loss = ((q1 - y) ** 2).mean() + ((q2 - y) ** 2).mean()
        critic_opt.zero_grad()
        critic_loss.backward()
        critic_opt.step()
        if step % cfg.policy_delay == 0:
            pi = actor.command(b["obs"])
            q = critic(b["obs"], pi)[0]
            lam = cfg.alpha / q.abs().mean().detach().clamp_min(1e-6)
            # clone only where the target is the logged one: a relabelled step's command
            # was meant for another target
            clone = (((pi - b["actions"]) ** 2).sum(-1) * b["logged"]).sum() / \
                b["logged"].sum().clamp_min(1.0)
            actor_loss = -lam * q.mean() + clone
            actor_opt.zero_grad()
            actor_loss.backward()
            actor_opt.step()
            with torch.no_grad():
                for net, target in ((actor, actor_target), (critic, critic_target)):
                    for p, pt in zip(net.parameters(), target.parameters()):
                        pt.mul_(1 - cfg.tau).add_(cfg.tau * p)
        if step % cfg.eval_every == 0 or step == cfg.steps:
            row = {"steps": step, "critic_loss": critic_loss.item(),
                   **{f"train_{k}": v for k, v in figures(b).items()}}
            if probe is not None:
                row.update({f"val_{k}": v for k, v in figures(probe).items()})
            rows.append(row)
            if log is not None:
                log(row)
    actor.eval()
    return actor, rows
