"""The networks of the Sailing layer: one actor-critic for the MultiDiscrete action.

The actor outputs two categorical heads (speed: up / keep / down; heading: left / keep /
right, paper Formula 2) from the observation (Formula 1). The critic is a separate MLP, as
in CleanRL's ``ppo.py``: shared layers let the value loss disturb the policy. Orthogonal
initialisation, with a small gain on the policy head, so the untrained policy is close to
uniform.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical
from torch.nn import functional as F

HEADS = (3, 3)  # speed, heading: as many choices each, so both fit one (..., 2, 3) tensor


def layer(n_in: int, n_out: int, gain: float = float(np.sqrt(2))) -> nn.Linear:
    lin = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(lin.weight, gain)
    nn.init.constant_(lin.bias, 0.0)
    return lin


def mlp(n_in: int, hidden: int, n_out: int, out_gain: float) -> nn.Sequential:
    return nn.Sequential(layer(n_in, hidden), nn.Tanh(), layer(hidden, hidden), nn.Tanh(),
                         layer(hidden, n_out, out_gain))


def forward(layers: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """``layers(x)`` without ``nn.Module``'s call machinery (no hooks are used here), the same
    floats: at a batch of one, the calls cost more than the arithmetic."""
    for m in layers:
        if isinstance(m, nn.Linear):
            x = F.linear(x, m.weight, m.bias)
        elif isinstance(m, nn.Tanh):
            x = torch.tanh(x)
        else:
            x = m(x)
    return x


class SailingNet(nn.Module):
    """π(a | o) over ``HEADS`` and V(o)."""

    def __init__(self, obs_size: int, hidden: int = 128) -> None:
        super().__init__()
        self.obs_size, self.hidden = obs_size, hidden
        self.actor = mlp(obs_size, hidden, sum(HEADS), 0.01)
        self.critic = mlp(obs_size, hidden, 1, 1.0)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return forward(self.critic, obs).squeeze(-1)

    def heads(self, obs: torch.Tensor) -> list[Categorical]:
        logits = self.actor(obs)
        return [Categorical(logits=part) for part in torch.split(logits, HEADS, dim=-1)]

    def log_pmf(self, obs: torch.Tensor) -> torch.Tensor:
        """(..., 2, 3) log-probabilities of the speed and heading heads."""
        logits = forward(self.actor, obs).unflatten(-1, (len(HEADS), HEADS[0]))
        return logits - logits.logsumexp(dim=-1, keepdim=True)

    def act(self, obs: torch.Tensor, action: torch.Tensor | None = None,
            greedy: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(action (..., 2), log π(action), entropy, V(o)); samples unless ``action`` given.

        The hot path of every rollout step and PPO minibatch. It does what :meth:`heads`'
        ``Categorical`` objects do, float for float and with the same random draws (a test
        holds it to them), but both heads in one tensor (..., 2, 3): a dozen small torch
        calls per step instead of two dozen and the distributions' argument checks."""
        log_pmf = self.log_pmf(obs)
        probs = torch.softmax(log_pmf, dim=-1)
        if action is None and greedy:
            action = probs.argmax(-1)
        elif action is None:  # one draw per row, the speed heads' rows before the heading's
            rows = probs.movedim(-2, 0)
            action = (torch.multinomial(rows.reshape(-1, HEADS[0]), 1, True)
                      .reshape(rows.shape[:-1]).movedim(0, -1))
        logp = log_pmf.gather(-1, action.long().unsqueeze(-1)).squeeze(-1).sum(-1)
        floor = torch.finfo(log_pmf.dtype).min
        entropy = -(torch.clamp(log_pmf, min=floor) * probs).sum(-1).sum(-1)
        return action, logp, entropy, self.value(obs)

    def joint_probs(self, obs: torch.Tensor) -> torch.Tensor:
        """(B, 9) probabilities of the joint (speed, heading) action, speed-major."""
        speed, heading = (d.probs for d in self.heads(obs))
        return (speed[..., :, None] * heading[..., None, :]).flatten(-2)
