"""COMA for the Sailing layer: a centralised critic with a counterfactual baseline.

Foerster et al., "Counterfactual Multi-Agent Policy Gradients" (AAAI 2018). The agents (the
autonomous ship and the self-play neighbours) share one actor, :class:`.SailingNet`, and
each acts on its own observation. The critic sees everything: all agents' observations,
the other agents' actions, and which agent it speaks for. It outputs Q(s, (u_-a, u'_a))
for each of agent a's 9 joint (speed, heading) actions u'_a at once. Agent a's advantage
marginalises its own action under its policy while the others' actions stay as taken:

    A_a(s, u) = Q(s, u) - sum_{u'_a} π(u'_a | o_a) Q(s, (u_-a, u'_a))

The critic learns TD(λ) targets, computed from its own Q values before each iteration's
update (a frozen copy for the iteration). The actor takes the clipped-ratio
step of PPO on these advantages ("COMA / PPO"): COMA's credit assignment, with PPO's
stability on the long harbour episodes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import nn

from ..models.networks import SailingNet, mlp
from .ppo import PPOConfig, anchor_loss, clipped_surrogate, descend, mean_stats, minibatches

if TYPE_CHECKING:
    from .rollout import Batch

JOINT = 9  # 3 speed x 3 heading


def joint_index(actions: torch.Tensor) -> torch.Tensor:
    """(…, 2) (speed, heading) -> (…,) index into the 9 joint actions, speed-major."""
    return actions[..., 0] * 3 + actions[..., 1]


def coma_advantage(q: torch.Tensor, pi: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """Q(s, u) - Σ_u' π(u') Q(s, (u_-a, u')) for a batch: q, pi (B, 9), action (B,) ints."""
    taken = q.gather(-1, action.long().unsqueeze(-1)).squeeze(-1)
    baseline = (pi * q).sum(-1)
    return taken - baseline


class ComaCritic(nn.Module):
    """Q(s, u_-a, a, ·) over agent a's 9 joint actions."""

    def __init__(self, obs_size: int, agents: int, hidden: int = 128) -> None:
        super().__init__()
        self.obs_size, self.agents = obs_size, agents
        n_in = agents * obs_size + agents * JOINT + agents + obs_size
        self.q = mlp(n_in, 2 * hidden, JOINT, 1.0)

    def inputs(self, obs: torch.Tensor, actions: torch.Tensor,
               valid: torch.Tensor) -> torch.Tensor:
        """(B, A, obs), (B, A, 2), (B, A) -> (B, A, critic input): one row per agent."""
        B, A, _ = obs.shape
        state = (obs * valid[..., None]).reshape(B, 1, A * self.obs_size).expand(B, A, -1)
        onehot = nn.functional.one_hot(joint_index(actions), JOINT).float() * valid[..., None]
        others = onehot.reshape(B, 1, A, JOINT).expand(B, A, A, JOINT).clone()
        eye = torch.eye(A, dtype=torch.bool)
        others[:, eye] = 0.0  # an agent's own action is what the critic marginalises
        ident = torch.eye(A).expand(B, A, A)
        return torch.cat([state, others.reshape(B, A, A * JOINT), ident, obs], -1)

    def forward(self, obs: torch.Tensor, actions: torch.Tensor,
                valid: torch.Tensor) -> torch.Tensor:
        return self.q(self.inputs(obs, actions, valid))


def _lambda_returns(rewards: np.ndarray, q_taken: np.ndarray, dones: np.ndarray,
                    valid: np.ndarray, last_q: np.ndarray, gamma: float,
                    lam: float) -> np.ndarray:
    """TD(λ) targets for Q(s_t, u_t), (T, A), bootstrapped from ``last_q``."""
    T = len(rewards)
    out = np.zeros_like(rewards)
    g, next_q = last_q, last_q
    for t in reversed(range(T)):
        alive = 1.0 - dones[t]
        g = rewards[t] + gamma * alive * ((1 - lam) * next_q + lam * g)
        g = np.where(valid[t], g, 0.0)
        out[t] = g
        next_q = np.where(valid[t], q_taken[t], 0.0)
    return out


def coma_update(net: SailingNet, optimizer: torch.optim.Optimizer, critic: ComaCritic,
                critic_opt: torch.optim.Optimizer, batches: list[Batch], cfg: PPOConfig,
                rng: np.random.Generator, teacher: SailingNet | None = None) -> dict[str, float]:
    """One COMA iteration over the workers' batches (each (T, A, …)); with ``teacher``, rows
    with an anchor weight are also pulled towards it, as in :func:`.ppo.update`."""
    rows = {k: [] for k in ("obs", "actions", "logp", "adv", "anchor")}
    crit_in, crit_target, crit_action = [], [], []
    for b in batches:
        obs = torch.as_tensor(b.obs)
        act = torch.as_tensor(b.actions)
        valid = torch.as_tensor(b.valid).float()
        with torch.no_grad():
            x = critic.inputs(obs, act, valid)
            q = critic.q(x)  # (T, A, 9)
            u = joint_index(act)
            q_taken = q.gather(-1, u.unsqueeze(-1)).squeeze(-1).numpy()
            # bootstrap: the value of the last state under the current policy
            last_q = np.where(b.valid[-1], q_taken[-1], 0.0) * (1 - b.dones[-1])
            target = _lambda_returns(b.rewards, q_taken, b.dones, b.valid, last_q,
                                     cfg.gamma, cfg.gae_lambda)
            pi = net.joint_probs(obs)
            adv = coma_advantage(q.reshape(-1, JOINT), pi.reshape(-1, JOINT),
                                 u.reshape(-1)).reshape(u.shape)
        m = b.valid
        crit_in.append(x[torch.as_tensor(m)])
        crit_target.append(torch.as_tensor(target[m], dtype=torch.float32))
        crit_action.append(u[torch.as_tensor(m)])
        rows["obs"].append(obs[torch.as_tensor(m)])
        rows["actions"].append(act[torch.as_tensor(m)])
        rows["logp"].append(torch.as_tensor(b.logp[m]))
        rows["adv"].append(adv[torch.as_tensor(m)])
        rows["anchor"].append(torch.as_tensor(b.anchor[m]))
    X, Y, U = torch.cat(crit_in), torch.cat(crit_target), torch.cat(crit_action)
    obs_all, act_all, LP, ADV, W = (torch.cat(rows[k])
                                    for k in ("obs", "actions", "logp", "adv", "anchor"))
    anchored = teacher is not None and bool((W > 0).any())
    if anchored:
        with torch.no_grad():
            taught = teacher.log_pmf(obs_all)
    rows_out = []
    for idx in minibatches(len(obs_all), cfg, rng):
        q = critic.q(X[idx]).gather(-1, U[idx].unsqueeze(-1)).squeeze(-1)
        v_loss = 0.5 * ((q - Y[idx]) ** 2).mean()
        descend(critic_opt, v_loss, critic, cfg.max_grad_norm)
        _, logp, entropy, _ = net.act(obs_all[idx], act_all[idx])
        pg, diag = clipped_surrogate(logp, LP[idx], ADV[idx], cfg.clip)
        ent = entropy.mean()
        kl = torch.zeros(())
        if anchored:
            kl = anchor_loss(net, obs_all[idx], taught[idx], W[idx])
        descend(optimizer, pg - cfg.entropy_coef * ent + kl, net, cfg.max_grad_norm)
        rows_out.append({"policy_loss": pg.item(), "value_loss": v_loss.item(),
                         "entropy": ent.item(), "anchor_kl": kl.item(), **diag})
    return mean_stats(rows_out)
