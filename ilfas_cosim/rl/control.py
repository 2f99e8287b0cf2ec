"""The Control layer (paper Formulas 4-5): rudder and propeller commands that realise the
Sailing layer's targets, learnt teacher-student.

The Sailing layer is the teacher. Every decision period it changes the target speed and
heading by one step or keeps them (Formula 2). By default it is a scripted teacher that
draws the changes at random, so Control sees every kind of manoeuvre. The student is
:class:`ControlNet`, a Gaussian policy over (rudder_cmd, propeller_cmd) in [-1, 1]². It acts
every ``control_period`` on a hull FMU whose commands it writes directly (no PID), under
the configured environment plug-in (wind, waves, current). Its reward is Formula 5's
r = -||(s_t | a_s) - (s_{t+1} | a_c)||²: the squared heading and speed errors between the
teacher's target and the state reached. Each error is scaled by its step size, so one step
of error costs 1. PPO trains it (:func:`.ppo.update`, the same clipped objective as Sailing)
on :class:`.control_task.ControlTask`; here are the network, the actuation and the layer
that sails it (:class:`LearnedControl`).

## Observation (``CONTROL_FEATURES``)
| index | feature |
| --- | --- |
| 0-1 | sin, cos of the heading error (target - heading) |
| 2 | speed error / speed step |
| 3-5 | u / service speed, v / service speed, r · L / U |
| 6-7 | rudder / rudder max, propeller / propeller max |
| 8-12 | current north, east, wind speed / 10, wave height, sin of the wind's relative bearing |

The PID autopilot FMU is the baseline: :func:`.control_task.tracking` flies the same heading
step with either controller and reports RMS heading and speed errors and actuator effort.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..config import Config
from ..cosim.execution import Execution
from ..cosim.geometry import wrap_pi
from ..cosim.roles import ControlLayer
from ..fmi.presets import Vessel
from ..models.networks import mlp

CONTROL_FEATURES = 13
CONTROL_PERIOD = 1.0  # s between Control commands, unless a checkpoint says otherwise
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


class ControlNet(nn.Module):
    """Gaussian π(a_c | o) over two commands in [-1, 1], V(o).

    PPO's mean is linear and clipped on use; offline retraining (:mod:`.td3bc`) learns a
    deterministic actor and squashes it with tanh (``squash``), as TD3 does."""

    def __init__(self, obs_size: int = CONTROL_FEATURES, hidden: int = 64,
                 squash: bool = False) -> None:
        super().__init__()
        self.obs_size, self.hidden, self.squash = obs_size, hidden, squash
        self.mean = mlp(obs_size, hidden, 2, 0.01)
        self.log_std = nn.Parameter(torch.full((2,), -1.6))
        self.critic = mlp(obs_size, hidden, 1, 1.0)

    def command(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic (greedy) action."""
        mean = self.mean(obs)
        return torch.tanh(mean) if self.squash else mean

    def act(self, obs: torch.Tensor, action: torch.Tensor | None = None,
            greedy: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(action, log π(action), entropy, V). The Gaussian's log density in closed form:
        building a ``torch.distributions.Normal`` per rollout step was a third of it."""
        mean = self.command(obs)
        log_std = self.log_std.expand_as(mean)
        std = log_std.exp()
        if action is None:
            action = mean if greedy else mean + std * torch.randn_like(mean)
        logp = (-0.5 * ((action - mean) / std) ** 2 - log_std - _LOG_SQRT_2PI).sum(-1)
        entropy = (0.5 + _LOG_SQRT_2PI + log_std).sum(-1)
        return action, logp, entropy, self.critic(obs).squeeze(-1)


class Actuation:
    """How Control's observations and commands are scaled, for one row per vessel. Training
    (:class:`ControlTask`) and the harbour (:class:`LearnedControl`) share it, so the
    network always sees and drives the same quantities."""

    def __init__(self, vessels: list[Vessel]) -> None:
        p = [v.parameters for v in vessels]
        self.rudder_max = np.array([q["rudder_max"] for q in p])
        self.prop_min = np.array([q["propeller_min"] for q in p])
        self.prop_max = np.array([q["propeller_max"] for q in p])
        self.revs_per_speed = np.array([v.service_revs / v.service_speed for v in vessels])
        self.U = np.array([max(v.service_speed, 0.1) for v in vessels])
        self.speed_step = np.array([v.speed_step for v in vessels])
        self.length = np.array([v.length for v in vessels])
        self._obs = np.zeros((len(vessels), CONTROL_FEATURES), np.float32)

    def take(self, rows: np.ndarray) -> Actuation:
        """The scaling of some rows (e.g. a minibatch of transitions of many ships)."""
        sub = object.__new__(Actuation)
        for name in ("rudder_max", "prop_min", "prop_max", "revs_per_speed", "U",
                     "speed_step", "length"):
            setattr(sub, name, getattr(self, name)[rows])
        sub._obs = np.zeros((len(rows), CONTROL_FEATURES), np.float32)
        return sub

    def observe(self, states: np.ndarray, targets: np.ndarray,
                environment: np.ndarray) -> np.ndarray:
        """(N, CONTROL_FEATURES) from states (N, 8), targets (N, 2) and the environment,
        one (7,) vector for all rows or (N, 7), one per row. Returns a reused buffer."""
        st, tg, env = states, targets, environment.T
        o, U = self._obs, self.U
        dh = wrap_pi(tg[:, 1] - st[:, 2])
        o[:, 0], o[:, 1] = np.sin(dh), np.cos(dh)
        o[:, 2] = (tg[:, 0] - st[:, 3]) / self.speed_step
        o[:, 3], o[:, 4] = st[:, 3] / U, st[:, 4] / U
        o[:, 5] = st[:, 5] * self.length / U
        o[:, 6], o[:, 7] = st[:, 6] / self.rudder_max, st[:, 7] / self.prop_max
        o[:, 8], o[:, 9], o[:, 10], o[:, 11] = env[0], env[1], env[2] / 10.0, env[4]
        o[:, 12] = np.sin(env[3] - st[:, 2])
        return o

    def feed_forward(self, target_speed: np.ndarray) -> np.ndarray:
        """Revolutions that hold the target speed on a straight course."""
        return self.revs_per_speed * target_speed

    def command(self, action: np.ndarray, target_speed: np.ndarray,
                commands: np.ndarray) -> None:
        """Rudder = a0 · rudder max; propeller = the feed-forward revs + a1 · a quarter of
        the propeller's range. Writes ``commands`` (N, 2) in place."""
        a = np.clip(action, -1.0, 1.0)
        commands[:, 0] = a[:, 0] * self.rudder_max
        commands[:, 1] = np.clip(self.feed_forward(target_speed)
                                 + a[:, 1] * 0.25 * (self.prop_max - self.prop_min),
                                 self.prop_min, self.prop_max)

    def action_of(self, commands: np.ndarray, target_speed: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`command`: the action (N, 2) that gives ``commands``. Values
        outside [-1, 1] are commands this Control cannot give (e.g. a PID's)."""
        a = np.empty((len(commands), 2), np.float32)
        a[:, 0] = commands[:, 0] / self.rudder_max
        a[:, 1] = (commands[:, 1] - self.feed_forward(target_speed)) / \
            (0.25 * (self.prop_max - self.prop_min))
        return a


def tracking_reward(heading_error: float | np.ndarray | torch.Tensor,
                    speed_error: float | np.ndarray | torch.Tensor,
                    heading_step: float | np.ndarray | torch.Tensor,
                    speed_step: float | np.ndarray | torch.Tensor
                    ) -> float | np.ndarray | torch.Tensor:
    """Formula 5, r = -||(s_t | a_s) - (s_{t+1} | a_c)||²: the squared errors between the
    Sailing target and the state reached, each in its Sailing step (one step of error
    costs 0.1). Floats or arrays."""
    return -((heading_error / heading_step) ** 2 + (speed_error / speed_step) ** 2) / 10.0


SHIPPED_CONTROL = Path(__file__).parent.parent / "data" / "control.pt"


def control_path(name: str | Path) -> Path:
    """The checkpoint a ``--control`` value names: ``learned`` is the Control shipped in
    the package (retrained offline from recordings, record in ``data/control.json``)."""
    if str(name) != "learned":
        return Path(name)
    if not SHIPPED_CONTROL.is_file():
        from ..errors import ConfigError

        raise ConfigError(f"the shipped Control weights {SHIPPED_CONTROL} are missing; "
                          "reinstall ilfas-cosim or give --control PATH")
    return SHIPPED_CONTROL


def load_control(path: str | Path, config: Config | None = None) -> tuple[ControlNet, float]:
    """A Control checkpoint's network (eval mode) and control period [s]. With ``config``,
    the period must divide its decision period: one clear line otherwise."""
    from ..models import checkpoint

    path = control_path(path)
    data = checkpoint.load(path, fmt=checkpoint.CONTROL_FORMAT)
    period = float(data.get("control_period", CONTROL_PERIOD))
    if config is not None:
        sim = config.simulation
        per = sim.decision_period / period
        if period < sim.step or abs(per - round(per)) > 1e-9:
            raise checkpoint.CheckpointError(
                f"Control checkpoint {path} acts every {period:g} s, which does not divide "
                f"[simulation] decision_period = {sim.decision_period:g} s; use a config "
                "whose decision period is a multiple of it, or retrain Control")
    net = ControlNet(CONTROL_FEATURES, int(data["hidden"]), bool(data.get("squash")))
    net.load_state_dict(data["model"])
    net.eval()
    return net, period


class LearnedControl(ControlLayer):
    """The trained Control layer for every ship of an execution without PID autopilots.

    A manipulator: before each control period it turns every ship's Sailing targets into
    rudder and propeller commands with one batched forward pass. The commands are held for
    the period, as in training. A decision period spans whole control periods: the
    simulator steps them one by one (:attr:`periods`)."""

    def __init__(self, path: str | Path, vessels: list[Vessel], config: Config) -> None:
        self.net, period = load_control(path, config)
        sim = config.simulation
        self.period_steps = int(round(period / sim.step))
        self.per_decision = int(round(sim.decision_period / period))
        self.path = str(control_path(path))
        self.actuation = Actuation(vessels)

    @property
    def periods(self) -> list[int]:
        """A decision period's communication steps, one entry per control period."""
        return [self.period_steps] * self.per_decision

    def before_step(self, execution: Execution) -> None:
        ex = execution
        obs = self.actuation.observe(ex.states, ex.targets, ex.environment)
        with torch.no_grad():
            a, *_ = self.net.act(torch.as_tensor(obs), greedy=True)
        self.actuation.command(a.numpy(), ex.targets[:, 0], ex.commands)
