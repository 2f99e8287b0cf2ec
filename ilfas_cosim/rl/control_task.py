"""Control's training task: one ship in open water under the configured environment, its
Sailing targets changed by a scripted teacher (Formula 2's steps at random), its commands
from the student :class:`~.control.ControlNet`, rewarded by Formula 5
(:func:`~.control.tracking_reward`); PPO on it (:func:`train_control`), and the heading
step flown by the student and by the PID autopilot alike (:func:`tracking`, :func:`compare`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from ..config import Config
from ..cosim.execution import Execution
from ..cosim.geometry import wrap_pi
from ..fmi.presets import Vessel, get_preset
from .control import CONTROL_PERIOD, Actuation, ControlNet, tracking_reward


@dataclass
class ControlTaskConfig:
    control_period: float = CONTROL_PERIOD  # s between Control commands
    episode_time: float = 60.0  # s
    hold_keep: float = 0.9  # the teacher's chance to keep a target through one second


class ControlTask:
    """One ship in open water under the configured environment, commands from Control."""

    def __init__(self, config: Config, vessel: Vessel | str = "autonomous_ship",
                 task: ControlTaskConfig | None = None, autopilot: bool = False) -> None:
        self.config = config
        self.vessel = get_preset(vessel) if isinstance(vessel, str) else vessel
        self.task = task or ControlTaskConfig()
        self.execution = Execution(config, [("ship", self.vessel)], autopilot=autopilot)
        sim = config.simulation
        self.substeps = max(1, int(round(self.task.control_period / sim.step)))
        self.per_decision = max(1, int(round(sim.decision_period / self.task.control_period)))
        self.actuation = Actuation([self.vessel])

    # -- episode -----------------------------------------------------------------------------
    def reset(self, seed: int, target_speed: float | None = None) -> np.ndarray:
        self.rng = np.random.default_rng(seed)
        v = self.vessel
        # harbour speeds too: a ship leaves its berth at a third of its service speed
        speed = float(self.rng.uniform(0.25, 1.0) * v.service_speed) if target_speed is None \
            else target_speed
        heading = float(self.rng.uniform(-math.pi, math.pi))
        self.execution.reset([v.start_parameters(0.0, 0.0, heading, speed)], seed=seed)
        ex = self.execution
        # the episode opens on a fresh order: up to 40 degrees and a speed step off
        self.target = np.array([
            float(np.clip(speed + self.rng.uniform(-1, 1) * v.speed_step,
                          0.25 * v.service_speed, 1.2 * v.service_speed)),
            float(wrap_pi(heading + self.rng.uniform(-1, 1) * math.radians(40.0)))])
        ex.targets[0] = self.target
        self.t = 0
        return self.observe()

    def teach(self) -> None:
        """The scripted Sailing teacher: one random step change (or keep) per decision."""
        v = self.vessel
        rng = self.rng
        keep = self.task.hold_keep ** self.config.simulation.decision_period
        for i, step in ((0, v.speed_step), (1, v.heading_step)):
            if rng.random() > keep:
                self.target[i] += step * rng.choice((-1.0, 1.0))
        self.target[0] = float(np.clip(self.target[0], 0.25 * v.service_speed,
                                       1.2 * v.service_speed))
        # a skipper asks for what the ship can follow: at most 30 degrees off its heading
        off = wrap_pi(self.target[1] - self.execution.states[0, 2])
        self.target[1] = float(wrap_pi(self.execution.states[0, 2]
                                       + np.clip(off, -math.pi / 6, math.pi / 6)))

    def errors(self) -> tuple[float, float]:
        st = self.execution.states[0]
        return (float(wrap_pi(self.target[1] - st[2])), float(self.target[0] - st[3]))

    def observe(self) -> np.ndarray:
        ex = self.execution
        return self.actuation.observe(ex.states, self.target[None], ex.environment)[0].copy()

    def command(self, action: np.ndarray) -> None:
        self.actuation.command(np.asarray(action)[None], self.target[:1],
                               self.execution.commands)

    def step(self, action: np.ndarray | None) -> tuple[np.ndarray, float, bool]:
        """One control period; ``action`` is None when the PID autopilot flies."""
        if self.t % self.per_decision == 0 and self.t > 0:
            self.teach()
        self.execution.targets[0] = self.target
        if action is not None:
            self.command(action)
        self.execution.step(self.substeps)
        self.t += 1
        dh, du = self.errors()
        v = self.vessel
        reward = float(tracking_reward(dh, du, v.heading_step, v.speed_step))
        done = self.t * self.task.control_period >= self.task.episode_time
        return self.observe(), reward, done

    def close(self) -> None:
        self.execution.close()


def tracking(task: ControlTask, net: ControlNet | None, seeds: list[int],
             heading_step_deg: float = 30.0, time: float = 90.0) -> dict:
    """RMS heading [deg] and speed [m/s] errors and rudder effort (RMS rudder [deg]) after a
    heading step, flown by ``net`` (greedy) or, when None, the PID autopilot."""
    he, se, rud = [], [], []
    for seed in seeds:
        task.reset(seed, target_speed=task.vessel.service_speed * 0.8)
        st = task.execution.states[0]
        task.target[:] = (st[3], wrap_pi(st[2] + math.radians(heading_step_deg)))
        for _ in range(int(time / task.task.control_period)):
            a = None
            if net is not None:
                with torch.no_grad():
                    a, *_ = net.act(torch.as_tensor(task.observe()[None]), greedy=True)
                a = a[0].numpy()
            task.execution.targets[0] = task.target
            if a is not None:
                task.command(a)
            task.execution.step(task.substeps)
            dh, du = task.errors()
            he.append(math.degrees(dh) ** 2)
            se.append(du ** 2)
            rud.append(math.degrees(task.execution.states[0, 6]) ** 2)
    return {"heading_rms_deg": math.sqrt(np.mean(he)), "speed_rms": math.sqrt(np.mean(se)),
            "rudder_rms_deg": math.sqrt(np.mean(rud))}


def compare(config: Config, vessel: str, net: ControlNet, seeds: list[int]) -> dict:
    """:func:`tracking` for ``net``, an untrained Control and the PID autopilot, alike."""
    table = {}
    for name, ctl, autopilot in (("learned Control", net, False),
                                 ("untrained Control", ControlNet(), False),
                                 ("PID autopilot", None, True)):
        task = ControlTask(config, vessel, autopilot=autopilot)
        try:
            table[name] = tracking(task, ctl, seeds)
        finally:
            task.close()
    return table


def comparison_table(table: dict) -> str:
    lines = ["| controller | RMS heading error [deg] | RMS speed error [m/s] | RMS rudder [deg] |",
             "| --- | ---: | ---: | ---: |"]
    lines += [f"| {name} | {r['heading_rms_deg']:.1f} | {r['speed_rms']:.3f} | "
              f"{r['rudder_rms_deg']:.1f} |" for name, r in table.items()]
    return "\n".join(lines)


def train_control(config: Config, steps: int, seed: int = 0, vessel: str = "autonomous_ship",
                  rollout: int = 1024, log: Callable[[dict], object] | None = None
                  ) -> tuple[ControlNet, list[dict]]:
    """PPO on :class:`ControlTask` for ``steps`` control periods; returns the net and one
    stats row per update."""
    from .ppo import PPOConfig, gae, update

    torch.manual_seed(seed)
    torch.set_num_threads(1)
    cfg = PPOConfig(rollout_steps=rollout, learning_rate=1e-3, epochs=10, gamma=0.99,
                    entropy_coef=0.0)
    net = ControlNet()
    opt = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate, eps=1e-5)
    rng = np.random.default_rng(seed)
    task = ControlTask(config, vessel)
    obs = task.reset(seed)
    episode = 0
    rows, done_steps = [], 0
    try:
        while done_steps < steps:
            T = cfg.rollout_steps
            buf = {k: [] for k in ("obs", "actions", "logp", "values", "rewards", "dones")}
            for _ in range(T):
                with torch.no_grad():
                    a, logp, _, v = net.act(torch.as_tensor(obs[None]))
                nobs, r, done = task.step(a[0].numpy())
                for k, x in (("obs", obs), ("actions", a[0].numpy()), ("logp", float(logp)),
                             ("values", float(v)), ("rewards", r), ("dones", float(done))):
                    buf[k].append(x)
                obs = nobs
                if done:
                    episode += 1
                    obs = task.reset(seed * 100_003 + episode)
            with torch.no_grad():
                last = float(net.act(torch.as_tensor(obs[None]))[3])
            rew = np.array(buf["rewards"], np.float32)[:, None]
            adv, ret = gae(rew, np.array(buf["values"], np.float32)[:, None],
                           np.array(buf["dones"], np.float32)[:, None],
                           np.ones((T, 1), bool), np.array([last]), cfg.gamma, cfg.gae_lambda)
            batch = {"obs": np.array(buf["obs"], np.float32),
                     "actions": np.array(buf["actions"], np.float32),
                     "logp": np.array(buf["logp"], np.float32),
                     "advantages": adv[:, 0].astype(np.float32),
                     "returns": ret[:, 0].astype(np.float32),
                     "values": np.array(buf["values"], np.float32)}
            stats = update(net, opt, batch, cfg, rng)
            done_steps += T
            rows.append({"steps": done_steps, "reward": float(rew.mean()), **stats})
            if log is not None:
                log(rows[-1])
    finally:
        task.close()
    return net, rows
