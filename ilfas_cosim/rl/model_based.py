"""Model-based offline retraining of the Control layer: a hull model learnt from the logs,
and Control optimised through it (``control retrain --method model``, the default).

1. **One-step model.** An ensemble of MLPs learns the hull's response over one recorded
   step from the logged transitions: the change of surge, sway, yaw rate, rudder angle,
   propeller revolutions and heading, from the state, the commands and the environment
   seen from the ship (current along and across it, wind and waves off the bow). Inputs
   are scaled by each vessel's size and limits, so ships of different sizes share it.
2. **Control through the model.** From logged states, Control flies ``horizon`` steps in
   the model towards targets drawn around the ship (the relabelling of :mod:`.td3bc`), and
   its weights follow the gradient of Formula 5's cost summed over the flight
   (backpropagation through the model, as PILCO and Dreamer do). Nothing is cloned: it
   improves on the logged commands wherever the model says so.
3. **Trust.** Where the ensemble's members disagree the model is guessing. Their spread is
   added to the cost (as MOPO does), so Control stays where the logs taught the model.

The actor is a :class:`.control.ControlNet` with a tanh-squashed mean.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from .control import CONTROL_FEATURES, Actuation, ControlNet, tracking_reward
from .transitions import ControlDataset

MODEL_INPUTS = 15
MODEL_OUTPUTS = 6  # change of u/U, v/U, r L/U, rudder/max, propeller/max, heading [rad]


@dataclass
class ModelBasedConfig:
    steps: int = 3000  # Control updates through the model
    model_steps: int = 6000  # one-step model updates
    ensemble: int = 4
    model_hidden: int = 128
    model_batch: int = 512
    model_learning_rate: float = 1e-3
    batch_size: int = 256  # rollouts per Control update
    horizon: int = 40  # recorded steps per rollout
    learning_rate: float = 3e-3
    max_grad_norm: float = 1.0
    disagreement: float = 0.3  # weight of the ensemble's spread in the cost
    relabel_heading: float = math.radians(40.0)
    retarget: float = 0.5  # chance of a new order half-way through a rollout
    hidden: int = 64  # actor (ControlNet) width
    validation: float = 0.1
    eval_every: int = 250
    seed: int = 0


class Scale:
    """Per-row vessel scaling as tensors (the torch twin of :class:`.control.Actuation`)."""

    NAMES = ("rudder_max", "prop_min", "prop_max", "revs_per_speed", "U", "speed_step",
             "length")

    def __init__(self, actuation: Actuation, heading_step: np.ndarray) -> None:
        for name in self.NAMES:
            setattr(self, name, torch.as_tensor(getattr(actuation, name), dtype=torch.float32))
        self.heading_step = torch.as_tensor(heading_step, dtype=torch.float32)

    def take(self, rows: torch.Tensor) -> Scale:
        sub = object.__new__(Scale)
        for name in (*self.NAMES, "heading_step"):
            setattr(sub, name, getattr(self, name)[rows])
        return sub


def wrap(x: torch.Tensor) -> torch.Tensor:
    return torch.atan2(torch.sin(x), torch.cos(x))


def control_features(st: torch.Tensor, tg: torch.Tensor, env: torch.Tensor,
                     sc: Scale) -> torch.Tensor:
    """:meth:`.control.Actuation.observe` in torch, differentiable (a test holds them
    equal). ``st`` (B, 8) in HULL_STATE order, ``tg`` (B, 2), ``env`` (B, 7)."""
    dh = wrap(tg[:, 1] - st[:, 2])
    return torch.stack([
        torch.sin(dh), torch.cos(dh), (tg[:, 0] - st[:, 3]) / sc.speed_step,
        st[:, 3] / sc.U, st[:, 4] / sc.U, st[:, 5] * sc.length / sc.U,
        st[:, 6] / sc.rudder_max, st[:, 7] / sc.prop_max,
        env[:, 0], env[:, 1], env[:, 2] / 10.0, env[:, 4], torch.sin(env[:, 3] - st[:, 2])], -1)


def commands_of(action: torch.Tensor, target_speed: torch.Tensor, sc: Scale) -> torch.Tensor:
    """:meth:`.control.Actuation.command` in torch: (B, 2) rudder, propeller commands."""
    a = action.clamp(-1.0, 1.0)
    prop = sc.revs_per_speed * target_speed + a[:, 1] * 0.25 * (sc.prop_max - sc.prop_min)
    return torch.stack([a[:, 0] * sc.rudder_max,
                        torch.maximum(torch.minimum(prop, sc.prop_max), sc.prop_min)], -1)


def model_inputs(st: torch.Tensor, cmd: torch.Tensor, env: torch.Tensor,
                 sc: Scale) -> torch.Tensor:
    """(B, MODEL_INPUTS): the state in the vessel's own units, the commands, and the
    environment as the ship meets it (rotated into its frame)."""
    h = st[:, 2]
    c, s = torch.cos(h), torch.sin(h)
    wind, wave = env[:, 3] - h, env[:, 6] - h
    return torch.stack([
        st[:, 3] / sc.U, st[:, 4] / sc.U, st[:, 5] * sc.length / sc.U,
        st[:, 6] / sc.rudder_max, st[:, 7] / sc.prop_max,
        cmd[:, 0] / sc.rudder_max, cmd[:, 1] / sc.prop_max,
        (env[:, 0] * c + env[:, 1] * s) / sc.U, (-env[:, 0] * s + env[:, 1] * c) / sc.U,
        env[:, 2] / 10.0 * torch.cos(wind), env[:, 2] / 10.0 * torch.sin(wind),
        env[:, 4] * torch.cos(wave), env[:, 4] * torch.sin(wave), env[:, 5] / 10.0,
        torch.log(sc.length / 100.0)], -1)


def state_change(st: torch.Tensor, st1: torch.Tensor, sc: Scale) -> torch.Tensor:
    """(B, MODEL_OUTPUTS): what the model predicts, from two states."""
    return torch.stack([(st1[:, 3] - st[:, 3]) / sc.U, (st1[:, 4] - st[:, 4]) / sc.U,
                        (st1[:, 5] - st[:, 5]) * sc.length / sc.U,
                        (st1[:, 6] - st[:, 6]) / sc.rudder_max,
                        (st1[:, 7] - st[:, 7]) / sc.prop_max, wrap(st1[:, 2] - st[:, 2])], -1)


def apply_change(st: torch.Tensor, d: torch.Tensor, sc: Scale) -> torch.Tensor:
    """The state after ``d`` (the inverse of :func:`state_change`; positions stay)."""
    return torch.stack([st[:, 0], st[:, 1], st[:, 2] + d[:, 5], st[:, 3] + d[:, 0] * sc.U,
                        st[:, 4] + d[:, 1] * sc.U, st[:, 5] + d[:, 2] * sc.U / sc.length,
                        st[:, 6] + d[:, 3] * sc.rudder_max,
                        st[:, 7] + d[:, 4] * sc.prop_max], -1)


class EnsembleLinear(nn.Module):
    def __init__(self, k: int, n_in: int, n_out: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.randn(k, n_in, n_out) / math.sqrt(n_in))
        self.bias = nn.Parameter(torch.zeros(k, 1, n_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (k, B, n_in) -> (k, B, n_out)
        return torch.baddbmm(self.bias, x, self.weight)


class HullModel(nn.Module):
    """An ensemble of one-step models; inputs and outputs normalised by the data's
    statistics (kept as buffers, so they travel with the weights)."""

    def __init__(self, k: int, hidden: int) -> None:
        super().__init__()
        self.k = k
        self.net = nn.Sequential(EnsembleLinear(k, MODEL_INPUTS, hidden), nn.SiLU(),
                                 EnsembleLinear(k, hidden, hidden), nn.SiLU(),
                                 EnsembleLinear(k, hidden, MODEL_OUTPUTS))
        for name, n in (("x_mean", MODEL_INPUTS), ("x_std", MODEL_INPUTS),
                        ("y_mean", MODEL_OUTPUTS), ("y_std", MODEL_OUTPUTS)):
            self.register_buffer(name, torch.zeros(n) if "mean" in name else torch.ones(n))

    def normalised(self, x: torch.Tensor) -> torch.Tensor:
        """(k, B, MODEL_OUTPUTS) normalised predictions of every member."""
        z = (x - self.x_mean) / self.x_std
        return self.net(z.expand(self.k, *z.shape) if z.dim() == 2 else z)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean change (B, MODEL_OUTPUTS) and the members' spread (B,), normalised."""
        y = self.normalised(x)
        return y.mean(0) * self.y_std + self.y_mean, y.std(0).mean(-1)


class Tensors:
    """A dataset's rows as tensors, and their model inputs and outputs."""

    def __init__(self, data: ControlDataset, rows: np.ndarray, scale: Scale) -> None:
        a = data.arrays
        t = {k: torch.as_tensor(a[k][rows], dtype=torch.float32)
             for k in ("state", "next_state", "target", "command", "environment")}
        self.vessel = torch.as_tensor(a["vessel"][rows], dtype=torch.long)
        self.sc = scale.take(self.vessel)
        self.state, self.target, self.env = t["state"], t["target"], t["environment"]
        self.x = model_inputs(t["state"], t["command"], t["environment"], self.sc)
        self.y = state_change(t["state"], t["next_state"], self.sc)
        self.n = len(rows)


def fit_model(train: Tensors, val: Tensors | None, cfg: ModelBasedConfig,
              log: Callable[[dict], None] | None = None) -> tuple[HullModel, dict]:
    """Fit the ensemble by mean squared error on normalised changes; each member draws its
    own minibatches. With held-out episodes, the ensemble kept is the one that predicted
    them best (checked every 500 updates). Returns the model and its one-step errors."""
    model = HullModel(cfg.ensemble, cfg.model_hidden)
    model.x_mean.copy_(train.x.mean(0))
    model.x_std.copy_(train.x.std(0).clamp_min(1e-3))
    model.y_mean.copy_(train.y.mean(0))
    model.y_std.copy_(train.y.std(0).clamp_min(1e-6))
    opt = torch.optim.Adam(model.parameters(), lr=cfg.model_learning_rate)
    gen = torch.Generator().manual_seed(cfg.seed)
    best = None
    for step in range(1, cfg.model_steps + 1):
        idx = torch.randint(0, train.n, (cfg.ensemble, cfg.model_batch), generator=gen)
        x, y = train.x[idx], (train.y[idx] - model.y_mean) / model.y_std
        loss = ((model.normalised(x) - y) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 500 == 0 or step == cfg.model_steps:
            if val is not None:  # keep the ensemble that predicts held-out episodes best
                err = model_error(model, val)
                if best is None or err < best[0]:
                    best = (err, step, copy.deepcopy(model.state_dict()))
            if log is not None:
                log({"model_steps": step, "model_loss": loss.item()})
    if best is not None:
        model.load_state_dict(best[2])
    figures = {"model_train_error": model_error(model, train)}
    if best is not None:
        figures["model_val_error"], figures["model_kept_step"] = best[0], best[1]
    return model, figures


def model_error(model: HullModel, t: Tensors) -> float:
    """RMS one-step error in units of each output's spread in the data (1 = no better
    than guessing the mean)."""
    with torch.no_grad():
        pred, _ = model(t.x[:20_000])
        return float((((pred - t.y[:20_000]) / model.y_std) ** 2).mean().sqrt())


def draw_targets(st: torch.Tensor, sc: Scale, cfg: ModelBasedConfig,
                 gen: torch.Generator) -> torch.Tensor:
    """Orders around the ship: up to ``relabel_heading`` off its heading and 1.5 speed
    steps off its speed, within 0.25-1.3 of service speed."""
    b = len(st)
    u = torch.rand(b, 2, generator=gen) * 2 - 1
    speed = torch.maximum(torch.minimum(st[:, 3] + 1.5 * u[:, 0] * sc.speed_step, 1.3 * sc.U),
                          0.25 * sc.U)
    return torch.stack([speed, st[:, 2] + u[:, 1] * cfg.relabel_heading], -1)


def fly(actor: ControlNet, model: HullModel, st: torch.Tensor, env: torch.Tensor,
        sc: Scale, cfg: ModelBasedConfig, gen: torch.Generator) -> dict[str, torch.Tensor]:
    """``horizon`` steps of Control in the model from ``st``: the mean Formula 5 cost per
    step and the ensemble's mean spread, both differentiable in the actor's weights."""
    target = draw_targets(st, sc, cfg, gen)
    change = torch.rand(len(st), generator=gen) < cfg.retarget
    cost = spread = 0.0
    for k in range(cfg.horizon):
        if k == cfg.horizon // 2:
            target = torch.where(change[:, None], draw_targets(st.detach(), sc, cfg, gen),
                                 target)
        obs = control_features(st, target, env, sc)
        cmd = commands_of(actor.command(obs), target[:, 0], sc)
        d, s = model(model_inputs(st, cmd, env, sc))
        st = apply_change(st, d, sc)
        err = -tracking_reward(wrap(target[:, 1] - st[:, 2]), target[:, 0] - st[:, 3],
                               sc.heading_step, sc.speed_step)
        cost = cost + err.mean()
        spread = spread + s.mean()
    return {"cost": cost / cfg.horizon, "spread": spread / cfg.horizon}


def train_model_based(data: ControlDataset, cfg: ModelBasedConfig,
                      log: Callable[[dict], None] | None = None
                      ) -> tuple[ControlNet, list[dict], dict]:
    """Fit the hull model, then Control through it. Returns the actor, one stats row per
    ``eval_every`` updates (cost in the model on training and held-out start states), and
    the model's figures. With held-out episodes, the actor kept is the one with the lowest
    cost on them (``figures["kept_step"]``), not the last."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)
    gen = torch.Generator().manual_seed(cfg.seed)
    train_rows, val_rows = data.split(cfg.validation, cfg.seed)
    heading_step = np.array([v.heading_step for v in data.vessels])
    scale = Scale(Actuation(data.vessels), heading_step)
    train = Tensors(data, train_rows, scale)
    val = Tensors(data, val_rows, scale) if len(val_rows) else None
    model, figures = fit_model(train, val, cfg, log)
    model.requires_grad_(False)
    actor = ControlNet(CONTROL_FEATURES, cfg.hidden, squash=True)
    opt = torch.optim.Adam(actor.mean.parameters(), lr=cfg.learning_rate)
    rows: list[dict] = []
    probe, best = None, None
    if val is not None:
        pick = torch.randperm(val.n, generator=gen)[:512]
        probe = (val.state[pick], val.env[pick], val.sc.take(pick))
    for step in range(1, cfg.steps + 1):
        idx = torch.randint(0, train.n, (cfg.batch_size,), generator=gen)
        out = fly(actor, model, train.state[idx], train.env[idx], train.sc.take(idx), cfg, gen)
        loss = out["cost"] + cfg.disagreement * out["spread"]
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(actor.mean.parameters(), cfg.max_grad_norm)
        opt.step()
        if step % cfg.eval_every == 0 or step == cfg.steps:
            row = {"steps": step, "train_cost": out["cost"].item(),
                   "train_spread": out["spread"].item()}
            if probe is not None:
                with torch.no_grad():
                    v = fly(actor, model, *probe, cfg, torch.Generator().manual_seed(1))
                row.update({"val_cost": v["cost"].item(), "val_spread": v["spread"].item()})
                score = row["val_cost"] + cfg.disagreement * row["val_spread"]
                if best is None or score < best[0]:
                    best = (score, step, copy.deepcopy(actor.state_dict()))
            rows.append(row)
            if log is not None:
                log(row)
    if best is not None:  # the Control that did best on the held-out start states
        actor.load_state_dict(best[2])
        figures["kept_step"] = best[1]
    actor.eval()
    return actor, rows, figures
