"""Closed-loop evaluation of Control layers, side by side: ``ilfas-cosim control eval``.

Each controller flies the same held-out seeds in the same environment plug-in:

- **orders**: the scripted Sailing teacher of :class:`.control.ControlTask` changes the
  target speed and heading as in training, for ``order_time`` seconds per seed;
- **heading step**: a 30° change of course at 0.8 of service speed (:func:`.control.tracking`);
- **harbour** (optional): episodes of a case under a Sailing policy, every ship on this
  Control: arrivals and collisions.

Figures: RMS heading and speed errors, actuator effort (RMS rudder angle, mean absolute
change of the propeller command per second), arrivals and collisions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from ..config import Config
from .control import ControlNet, load_control
from .control_task import ControlTask, ControlTaskConfig, tracking

PID = "PID autopilot"


@dataclass
class Contender:
    """One controller in the comparison: a Control checkpoint, or the PID (path None)."""

    name: str
    path: str | None = None


def fly_orders(task: ControlTask, net: ControlNet | None, seeds: list[int],
               time: float) -> dict:
    """RMS errors and effort while the scripted teacher gives orders."""
    he, se, rud, dprop = [], [], [], []
    period = task.task.control_period
    for seed in seeds:
        obs = task.reset(seed)
        prop = task.execution.commands[0, 1]
        for _ in range(int(time / period)):
            a = None
            if net is not None:
                with torch.no_grad():
                    a = net.command(torch.as_tensor(obs[None]))[0].numpy()
            obs, _, _ = task.step(a)
            dh, du = task.errors()
            st = task.execution.states[0]
            he.append(math.degrees(dh) ** 2)
            se.append(du ** 2)
            rud.append(math.degrees(st[6]) ** 2)
            dprop.append(abs(task.execution.commands[0, 1] - prop) / period)
            prop = task.execution.commands[0, 1]
    return {"heading_rms_deg": math.sqrt(np.mean(he)), "speed_rms": math.sqrt(np.mean(se)),
            "rudder_rms_deg": math.sqrt(np.mean(rud)), "propeller_rate": float(np.mean(dprop))}


def evaluate_controls(config: Config, contenders: list[Contender], seeds: list[int],
                      vessel: str = "autonomous_ship", order_time: float = 300.0,
                      case: str | None = None, policy: str = "learned", episodes: int = 0,
                      harbour_seed: int = 10_000,
                      progress: Callable[[str], object] | None = None) -> dict:
    """Every contender through the same tests; returns ``{name: figures}``."""
    table = {}
    for c in contenders:
        net, period = (None, ControlTaskConfig().control_period) if c.path is None \
            else load_control(c.path, config)
        task = ControlTask(config, vessel, ControlTaskConfig(control_period=period),
                           autopilot=c.path is None)
        try:
            row = {"control_period": period,
                   "orders": fly_orders(task, net, seeds, order_time),
                   "heading_step": tracking(task, net, seeds)}
        finally:
            task.close()
        if case and episodes:
            from .evaluate import evaluate

            r = evaluate(config, case, policy, episodes, harbour_seed, control=c.path)
            row["harbour"] = {k: r[k] for k in ("case", "policy", "episodes", "seed",
                                                "success", "collisions", "timeouts")}
        table[c.name] = row
        if progress is not None:
            progress(c.name)
    return table


def table_markdown(table: dict) -> str:
    harbour = any("harbour" in r for r in table.values())
    head = ("| controller | orders: RMS heading [deg] | RMS speed [m/s] | RMS rudder [deg] | "
            "propeller rate [rev/s²] | 30° step: RMS heading [deg] |")
    rule = "| --- | ---: | ---: | ---: | ---: | ---: |"
    if harbour:
        head += " arrivals | collisions |"
        rule += " ---: | ---: |"
    lines = [head, rule]
    for name, r in table.items():
        o, s = r["orders"], r["heading_step"]
        line = (f"| {name} | {o['heading_rms_deg']:.1f} | {o['speed_rms']:.3f} | "
                f"{o['rudder_rms_deg']:.1f} | {o['propeller_rate']:.3f} | "
                f"{s['heading_rms_deg']:.1f} |")
        if harbour:
            h = r.get("harbour")
            line += (f" {100 * h['success']:.0f}% | {100 * h['collisions']:.0f}% |"
                     if h else " | |")
        lines.append(line)
    return "\n".join(lines)
