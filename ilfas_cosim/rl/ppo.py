"""PPO for the Sailing layer (paper Formula 16), in the manner of CleanRL's ``ppo.py``.

Every hyper-parameter is in :class:`PPOConfig`. A batch is a rollout of T decision steps ×
A agent rows (the autonomous ship, and with self-play the case-driven neighbours, which
share the network). ``valid`` masks the rows of agents whose episode had already ended.
Advantages are GAE(γ, λ) per row. The loss is the clipped surrogate on the probability ratio
r(θ) = π_θ(a|o) / π_old(a|o), the value loss (clipped only if ``value_clip`` is set), and an
entropy bonus. Given a frozen ``teacher`` network and a batch whose ``anchor`` weights a row,
the loss adds weight × KL(teacher || π_θ) there: the curriculum's guard on replayed episodes
against forgetting.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from ..models.networks import SailingNet
from . import NUM_ENVS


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
    rollout_steps: int = 512  # decision steps per worker per iteration, over its episodes
    num_envs: int = NUM_ENVS  # episodes a worker sails at once (its vector env's slots)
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


def ppo_batch(batches: list, cfg: PPOConfig) -> dict[str, np.ndarray]:
    """The workers' rollouts (``rollout.Batch``, untyped here: rollout imports this
    module) as one flat batch of their valid rows, with each row's GAE advantage and
    return: what :func:`update` learns from."""
    parts: dict[str, list[np.ndarray]] = {}
    for b in batches:
        adv, ret = gae(b.rewards, b.values, b.dones, b.valid, b.last_values, cfg.gamma,
                       cfg.gae_lambda)
        fields = {"obs": b.obs, "actions": b.actions, "logp": b.logp, "advantages": adv,
                  "returns": ret, "values": b.values, "anchor": b.anchor,
                  "teacher": b.teacher, "imitation": b.imitation}
        for k, v in fields.items():
            parts.setdefault(k, []).append(v[b.valid])
    return {k: np.concatenate(v).astype(np.int64 if k in ("actions", "teacher") else np.float32)
            for k, v in parts.items()}


def clipped_surrogate(logp: torch.Tensor, old_logp: torch.Tensor, adv: torch.Tensor,
                      clip: float) -> tuple[torch.Tensor, dict[str, float]]:
    """Formula 16's clipped policy loss on minibatch-normalised advantages, and its
    diagnostics (approximate KL, clip fraction). PPO and COMA share it."""
    log_ratio = logp - old_logp
    ratio = log_ratio.exp()
    adv = (adv - adv.mean()) / (adv.std() + 1e-8) if len(adv) > 1 else adv
    pg = torch.max(-adv * ratio, -adv * ratio.clamp(1 - clip, 1 + clip)).mean()
    with torch.no_grad():
        diag = {"approx_kl": float(((ratio - 1) - log_ratio).mean()),
                "clip_fraction": float(((ratio - 1).abs() > clip).float().mean())}
    return pg, diag


def anchor_kl(log_pmf: torch.Tensor, teacher_log_pmf: torch.Tensor) -> torch.Tensor:
    """KL(teacher || π) per row, summed over the heads: (..., 2, 3) log-pmfs -> (...)."""
    return (teacher_log_pmf.exp() * (teacher_log_pmf - log_pmf)).sum(-1).sum(-1)


def anchor_loss(net: SailingNet, obs: torch.Tensor, teacher_log_pmf: torch.Tensor,
                weight: torch.Tensor) -> torch.Tensor:
    """The anchor term of a minibatch: weight x KL, averaged over its anchored rows."""
    kl = anchor_kl(net.log_pmf(obs), teacher_log_pmf)
    return (weight * kl).sum() / max(float((weight > 0).sum()), 1.0)


def imitation_loss(net: SailingNet, obs: torch.Tensor, teacher: torch.Tensor,
                   weight: torch.Tensor) -> torch.Tensor:
    """Teach-student on a minibatch: weight x -log π(the teacher's speed and helm orders),
    averaged over its taught rows (DAgger: the student's own states, the teacher's labels)."""
    log_pmf = net.log_pmf(obs)  # (B, 2, 3)
    nll = -log_pmf.gather(-1, teacher[..., None]).squeeze(-1).sum(-1)
    return (weight * nll).sum() / max(float((weight > 0).sum()), 1.0)


def descend(optimizer: torch.optim.Optimizer, loss: torch.Tensor, module: nn.Module,
            max_grad_norm: float) -> None:
    """One gradient step with the gradient norm clipped."""
    optimizer.zero_grad()
    loss.backward()
    nn.utils.clip_grad_norm_(module.parameters(), max_grad_norm)
    optimizer.step()


def minibatches(n: int, cfg: PPOConfig, rng: np.random.Generator) -> Iterator[torch.Tensor]:
    """Index tensors of ``cfg.epochs`` shuffled passes over n rows."""
    size = max(1, n // cfg.minibatches)
    for _ in range(cfg.epochs):
        order = rng.permutation(n)
        for start in range(0, n, size):
            yield torch.as_tensor(order[start:start + size])


def mean_stats(rows: list[dict[str, float]]) -> dict[str, float]:
    keys = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "anchor_kl",
            "imitation")
    return {k: sum(r.get(k, 0.0) for r in rows) / max(len(rows), 1) for k in keys}


def update(net: SailingNet, optimizer: torch.optim.Optimizer, batch: dict[str, np.ndarray],
           cfg: PPOConfig, rng: np.random.Generator,
           teacher: SailingNet | None = None) -> dict[str, float]:
    """Some epochs of minibatch updates on one flattened batch of valid rows; with
    ``teacher``, rows with an ``anchor`` weight are also pulled towards it, and rows with an
    ``imitation`` weight learn the scripted teacher's orders in ``batch["teacher"]``."""
    obs = torch.as_tensor(batch["obs"])
    actions = torch.as_tensor(batch["actions"])
    old_logp = torch.as_tensor(batch["logp"])
    adv_all = torch.as_tensor(batch["advantages"])
    returns = torch.as_tensor(batch["returns"])
    old_values = torch.as_tensor(batch["values"])
    anchored = teacher is not None and bool(np.any(batch["anchor"] > 0))
    if anchored:
        weight = torch.as_tensor(batch["anchor"])
        with torch.no_grad():
            taught = teacher.log_pmf(obs)
    taught_rows = "imitation" in batch and bool(np.any(batch["imitation"] > 0))
    if taught_rows:
        orders = torch.as_tensor(batch["teacher"])
        imitation = torch.as_tensor(batch["imitation"])
    rows = []
    for idx in minibatches(len(obs), cfg, rng):
        _, logp, entropy, value = net.act(obs[idx], actions[idx])
        pg, diag = clipped_surrogate(logp, old_logp[idx], adv_all[idx], cfg.clip)
        v_loss = (value - returns[idx]) ** 2
        if cfg.value_clip is not None:
            v_clipped = old_values[idx] + (value - old_values[idx]).clamp(-cfg.value_clip,
                                                                          cfg.value_clip)
            v_loss = torch.max(v_loss, (v_clipped - returns[idx]) ** 2)
        v_loss = 0.5 * v_loss.mean()
        ent = entropy.mean()
        loss = pg - cfg.entropy_coef * ent + cfg.value_coef * v_loss
        kl = torch.zeros(())
        if anchored:
            kl = anchor_loss(net, obs[idx], taught[idx], weight[idx])
            loss = loss + kl
        nll = torch.zeros(())
        if taught_rows:
            nll = imitation_loss(net, obs[idx], orders[idx], imitation[idx])
            loss = loss + nll
        descend(optimizer, loss, net, cfg.max_grad_norm)
        rows.append({"policy_loss": pg.item(), "value_loss": v_loss.item(),
                     "entropy": ent.item(), "anchor_kl": kl.item(), "imitation": nll.item(),
                     **diag})
    return mean_stats(rows)
