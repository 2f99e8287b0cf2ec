"""PPO for the Sailing layer (paper Formula 16), in the manner of CleanRL's ``ppo.py``.

Every hyper-parameter is in :class:`PPOConfig`. A batch is a rollout of T decision steps ×
A agent rows (the autonomous ship, and with self-play the case-driven neighbours, which
share the network). ``valid`` masks the rows of agents whose episode had already ended.
Advantages are GAE(γ, λ) per row. The loss is the clipped surrogate on the probability ratio
r(θ) = π_θ(a|o) / π_old(a|o), the value loss (clipped only if ``value_clip`` is set), and an
entropy bonus.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from .networks import SailingNet


@dataclass
class PPOConfig:
    learning_rate: float = 1e-3  # small MLPs; 3e-4 learnt the test leg 2x slower
    anneal_lr: bool = True  # linearly to 0 over the step budget, as CleanRL does
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    value_clip: float | None = None  # CleanRL clips V by `clip`: too tight for raw returns
    epochs: int = 10
    minibatches: int = 4
    entropy_coef: float = 0.001  # 0.01 kept sampled episodes failing at random
    value_coef: float = 0.5
    max_grad_norm: float = 0.5
    rollout_steps: int = 512  # decision steps per worker per iteration
    hidden: int = 128

    def as_dict(self) -> dict:
        return asdict(self)


def gae(rewards: np.ndarray, values: np.ndarray, dones: np.ndarray, valid: np.ndarray,
        last_values: np.ndarray, gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Advantages and returns, (T, A) each. ``dones[t]``: the row's episode ended at step t
    (no bootstrap past it); ``last_values``: V of each row's next observation after T."""
    T = len(rewards)
    adv = np.zeros_like(rewards)
    last = np.zeros(rewards.shape[1])
    next_value = last_values
    for t in reversed(range(T)):
        alive = 1.0 - dones[t]
        delta = rewards[t] + gamma * next_value * alive - values[t]
        last = delta + gamma * lam * alive * last
        last = np.where(valid[t], last, 0.0)
        adv[t] = last
        next_value = np.where(valid[t], values[t], next_value * 0.0)
    return adv, adv + values


def update(net: SailingNet, optimizer: torch.optim.Optimizer, batch: dict[str, np.ndarray],
           cfg: PPOConfig, rng: np.random.Generator) -> dict[str, float]:
    """Some epochs of minibatch updates on one flattened batch of valid rows."""
    obs = torch.as_tensor(batch["obs"])
    actions = torch.as_tensor(batch["actions"])
    old_logp = torch.as_tensor(batch["logp"])
    adv_all = torch.as_tensor(batch["advantages"])
    returns = torch.as_tensor(batch["returns"])
    old_values = torch.as_tensor(batch["values"])
    n = len(obs)
    size = max(1, n // cfg.minibatches)
    stats = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "approx_kl": 0.0,
             "clip_fraction": 0.0}
    count = 0
    for _ in range(cfg.epochs):
        order = rng.permutation(n)
        for start in range(0, n, size):
            idx = torch.as_tensor(order[start:start + size])
            _, logp, entropy, value = net.act(obs[idx], actions[idx])
            log_ratio = logp - old_logp[idx]
            ratio = log_ratio.exp()
            adv = adv_all[idx]
            adv = (adv - adv.mean()) / (adv.std() + 1e-8) if len(idx) > 1 else adv
            pg = torch.max(-adv * ratio, -adv * ratio.clamp(1 - cfg.clip, 1 + cfg.clip)).mean()
            v_loss = (value - returns[idx]) ** 2
            if cfg.value_clip is not None:
                v_clipped = old_values[idx] + (value - old_values[idx]).clamp(-cfg.value_clip,
                                                                              cfg.value_clip)
                v_loss = torch.max(v_loss, (v_clipped - returns[idx]) ** 2)
            v_loss = 0.5 * v_loss.mean()
            ent = entropy.mean()
            loss = pg - cfg.entropy_coef * ent + cfg.value_coef * v_loss
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
            optimizer.step()
            with torch.no_grad():
                stats["policy_loss"] += float(pg)
                stats["value_loss"] += float(v_loss)
                stats["entropy"] += float(ent)
                stats["approx_kl"] += float(((ratio - 1) - log_ratio).mean())
                stats["clip_fraction"] += float(((ratio - 1).abs() > cfg.clip).float().mean())
            count += 1
    return {k: v / max(count, 1) for k, v in stats.items()}
