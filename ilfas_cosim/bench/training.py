"""Training throughput: agent steps per second of whole PPO iterations.

An iteration is what ``ilfas-cosim train`` does each time (:meth:`.Trainer.iterate`): every
rollout worker sails ``rollout`` decisions with the current network, the curriculum counts
the finished episodes, then the learner runs one PPO update (GAE, then ``PPOConfig``'s
epochs of minibatches). Two set-ups: the own ship alone on ``route_only`` (one agent per
step), and self-play on ``inward_2`` (its neighbours learn on the same network: three
agents per step). Each with 1 and 2 workers, and each worker sailing one episode at a
time (``num_envs`` 1: the per-episode workers this project had before its vector env)
or ``num_envs`` at once (the default). Set-ups are interleaved round by round; medians
reported. Each iteration's learner update is also timed alone: agent steps over its seconds
is the ceiling no rollout, however fast, lets these hyper-parameters pass on this machine.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from dataclasses import fields
from pathlib import Path

import numpy as np

from ..config import load_config
from ..rl.ppo import PPOConfig
from ..rl.train import TrainConfig, Trainer

# Exams (greedy, not trained on) and promotions off, so every decision is trained on and the
# stage stays put: an agent step is then one ship's decision that reaches the update.
CURRICULUM = """name = "bench"
[promotion]
window = 1000000
exams = 0.0
replay = 0.0
[[stages]]
name = "route"
cases = { route_only = 1.0 }
[[stages]]
name = "traffic"
cases = { inward_2 = 1.0 }
"""
SETUPS = {"own ship alone (route_only)": {"self_play": False, "from_stage": "route"},
          "self-play, 3 ships (inward_2)": {"self_play": True, "from_stage": "traffic"}}


def _trainer(workers: int, rollout: int, self_play: bool, from_stage: str,
             out: Path, num_envs: int = PPOConfig.num_envs, ray: str | None = None) -> Trainer:
    curriculum = out.parent / "bench.toml"
    curriculum.write_text(CURRICULUM)
    tc = TrainConfig(curriculum=str(curriculum), out=out, seed=0, workers=workers,
                     self_play=self_play, from_stage=from_stage, max_env_steps=10**9,
                     ray=ray, ppo=PPOConfig(rollout_steps=rollout, num_envs=num_envs))
    return Trainer(load_config(), tc, log=lambda msg: None)


def measure(workers: tuple[int, ...] = (1, 2), rounds: int = 3, rollout: int = 512,
            num_envs: tuple[int, ...] = (1, PPOConfig.num_envs),
            ray_workers: tuple[int, ...] = ()) -> dict[tuple, dict]:
    """Median env and agent steps per second of one iteration, and of its learner update
    alone, per set-up, worker count and episodes per worker, with the worker pools started
    once and kept. ``ray_workers``: also these worker counts as Ray actors (the last
    ``num_envs``), keyed ``(set-up, workers, num_envs, "ray")``."""
    samples: dict[tuple, list[tuple[float, float, float]]] = {}
    if ray_workers:  # every pool's actors at once, idle but for their turn: one CPU each
        from .. import cluster

        cluster.start(cluster.LOCAL, num_cpus=len(SETUPS) * sum(ray_workers))
    with tempfile.TemporaryDirectory() as tmp:
        runs: dict[tuple, tuple] = {}
        for name, kw in SETUPS.items():
            for w in workers:
                for e in num_envs:
                    trainer = _trainer(w, rollout, out=Path(tmp) / f"{name}-{w}-{e}",
                                       num_envs=e, **kw)
                    runs[name, w, e] = (trainer, trainer.make_pool())
            for w in ray_workers:  # interleaved with the local pools, round by round
                e = num_envs[-1]
                trainer = _trainer(w, rollout, out=Path(tmp) / f"{name}-{w}-{e}-ray",
                                   num_envs=e, ray="local", **kw)
                runs[name, w, e, "ray"] = (trainer, trainer.make_pool())
        try:
            for trainer, pool in runs.values():  # warm-up: first episodes, first update
                trainer.iterate(pool)
            for _ in range(rounds):
                for key, (trainer, pool) in runs.items():
                    env0, agents0 = trainer.env_steps, trainer.agent_steps
                    t0 = time.perf_counter()
                    trainer.iterate(pool)
                    dt = time.perf_counter() - t0
                    agents = trainer.agent_steps - agents0
                    samples.setdefault(key, []).append(
                        ((trainer.env_steps - env0) / dt, agents / dt,
                         agents / max(trainer.seconds["update"], 1e-9)))
            transfer = {k: _transfer(*runs[k], rollout) for k in runs if k[-1] == "ray"}
        finally:
            for _, pool in runs.values():
                pool.close()
    return {k: {"env_steps_per_s": statistics.median(s[0] for s in v),
                "agent_steps_per_s": statistics.median(s[1] for s in v),
                "learner_ceiling": statistics.median(s[2] for s in v), **transfer.get(k, {})}
            for k, v in samples.items()}


def _transfer(trainer: Trainer, pool: object, rollout: int) -> dict:
    """What crosses the object store per iteration: the weights (one ``ray.put``) and the
    rollouts returned, in bytes per agent step."""
    weights = sum(v.numel() * v.element_size() for v in trainer.net.state_dict().values())
    episodes = [[trainer.run.next_episode() for _ in range(16)] for _ in range(pool.size)]
    batches = pool.collect(trainer.net, rollout, episodes)
    sent = sum(getattr(b, f.name).nbytes for b in batches for f in fields(b)
               if isinstance(getattr(b, f.name), np.ndarray))
    return {"weights_bytes": weights,
            "rollout_bytes_per_agent_step": sent / max(1, sum(b.agent_steps for b in batches))}


TARGET_RATIO = 5.0  # the vector env's agent steps/s over the per-episode workers', same workers


def report(quick: bool = False) -> str:
    workers, envs = (1, 2), (1, PPOConfig.num_envs)
    ray = _ray_available()
    result = measure(workers, rounds=1 if quick else 3, rollout=128 if quick else 512,
                     num_envs=envs, ray_workers=workers if ray else ())
    lines = ["## Training throughput (whole PPO iterations, `train`'s own code)", "",
             "| set-up | workers | episodes per worker | agent steps/s | env steps/s | "
             "× 1 episode per worker |", "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for name in SETUPS:
        for w in workers:
            one = result[name, w, 1]["agent_steps_per_s"]
            for e in envs:
                r = result[name, w, e]
                lines.append(f"| {name} | {w} | {e} | {r['agent_steps_per_s']:,.0f} | "
                             f"{r['env_steps_per_s']:,.0f} | "
                             f"{r['agent_steps_per_s'] / one:.2f} |")
    for name in SETUPS:
        one = result[name, 2, 1]["agent_steps_per_s"]
        ratio = result[name, 2, envs[-1]]["agent_steps_per_s"] / one
        ceiling = result[name, 2, envs[-1]]["learner_ceiling"]
        lines.append(f"\n{name}, 2 workers: vector env {ratio:.2f}x the per-episode "
                     f"workers; target >= {TARGET_RATIO:g}x: "
                     f"{'met' if ratio >= TARGET_RATIO else 'NOT met'}. The learner's update "
                     f"alone: {ceiling:,.0f} agent steps/s, a ceiling of "
                     f"{ceiling / one:.2f}x the per-episode workers at these "
                     "hyper-parameters")
    if ray:
        lines += ray_lines(result, workers, envs[-1])
    else:
        lines.append("\n(Ray is not installed: `pip install 'ilfas-cosim[ray]'` adds its "
                     "workers to this table)")
    lines.append("\n(an env step is one decision of one episode's whole harbour, an agent "
                 "step one ship's decision; both include the PPO update's share)")
    return "\n".join(lines)


RAY_TARGET = 0.90  # Ray actors' agent steps/s over the local processes', same workers


def ray_lines(result: dict, workers: tuple[int, ...], e: int) -> list[str]:
    """Ray actors against local processes, the same set-ups and seeds, side by side."""
    lines = ["", f"### Ray actors against local worker processes ({e} episodes per worker)",
             "", "| set-up | workers | local agent steps/s | Ray agent steps/s | Ray / local |",
             "| --- | ---: | ---: | ---: | ---: |"]
    worst = None
    for name in SETUPS:
        for w in workers:
            local = result[name, w, e]["agent_steps_per_s"]
            ray = result[name, w, e, "ray"]["agent_steps_per_s"]
            worst = min(worst or ray / local, ray / local)
            lines.append(f"| {name} | {w} | {local:,.0f} | {ray:,.0f} | {ray / local:.2f} |")
    lines.append(f"\nRay workers at worst {worst:.3f}x the local workers; target >= "
                 f"{RAY_TARGET:.2f}x: {'met' if worst >= RAY_TARGET else 'NOT met'}")
    for name in SETUPS:
        r = result[name, workers[-1], e, "ray"]
        lines.append(f"{name}: each iteration puts {r['weights_bytes'] / 1e3:,.0f} kB of "
                     f"weights in the object store once, and the rollouts come back at "
                     f"{r['rollout_bytes_per_agent_step']:,.0f} bytes per agent step")
    return lines


def _ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


if __name__ == "__main__":
    print(report())
