"""Training throughput: agent steps per second of whole PPO iterations, 0, 1 and 2 workers.

An iteration is what ``ilfas-cosim train`` does each time (:meth:`.Trainer.iterate`): every
rollout worker sails ``rollout`` decisions with the current network, the curriculum counts
the finished episodes, then the learner runs one PPO update (GAE, then ``PPOConfig``'s
epochs of minibatches). Two set-ups: the own ship alone on ``route_only`` (one agent per
step), and self-play on ``inward_2`` (its neighbours learn on the same network: three
agents per step). Worker counts are interleaved round by round; medians reported. ``0``
collects in the learner's process.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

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
             out: Path) -> Trainer:
    curriculum = out.parent / "bench.toml"
    curriculum.write_text(CURRICULUM)
    tc = TrainConfig(curriculum=str(curriculum), out=out, seed=0, workers=workers,
                     self_play=self_play, from_stage=from_stage, max_env_steps=10**9,
                     ppo=PPOConfig(rollout_steps=rollout))
    return Trainer(load_config(), tc, log=lambda msg: None)


def measure(workers: tuple[int, ...] = (0, 1, 2), rounds: int = 3,
            rollout: int = 512) -> dict[tuple[str, int], dict]:
    """Median env and agent steps per second of one iteration, per set-up and worker
    count, with the worker pools started once and kept."""
    samples: dict[tuple[str, int], list[tuple[float, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        runs = {}
        for name, kw in SETUPS.items():
            for w in workers:
                trainer = _trainer(w, rollout, out=Path(tmp) / f"{name}-{w}", **kw)
                runs[name, w] = (trainer, trainer.make_pool())
        try:
            for trainer, pool in runs.values():  # warm-up: first episodes, first update
                trainer.iterate(pool)
            for _ in range(rounds):
                for key, (trainer, pool) in runs.items():
                    env0, agents0 = trainer.env_steps, trainer.agent_steps
                    t0 = time.perf_counter()
                    trainer.iterate(pool)
                    dt = time.perf_counter() - t0
                    samples.setdefault(key, []).append(
                        ((trainer.env_steps - env0) / dt, (trainer.agent_steps - agents0) / dt))
        finally:
            for _, pool in runs.values():
                pool.close()
    return {k: {"env_steps_per_s": statistics.median(s[0] for s in v),
                "agent_steps_per_s": statistics.median(s[1] for s in v)}
            for k, v in samples.items()}


def report(quick: bool = False) -> str:
    workers = (0, 1, 2)
    result = measure(workers, rounds=1 if quick else 3, rollout=128 if quick else 512)
    lines = ["## Training throughput (whole PPO iterations, `train`'s own code)", "",
             "| set-up | workers | × 1 worker | agent steps/s | env steps/s |",
             "| --- | ---: | ---: | ---: | ---: |"]
    for name in SETUPS:
        one = result[name, 1]["agent_steps_per_s"]
        for w in workers:
            r = result[name, w]
            lines.append(f"| {name} | {w} | {r['agent_steps_per_s'] / one:.2f} | "
                         f"{r['agent_steps_per_s']:,.0f} | {r['env_steps_per_s']:,.0f} |")
    lines.append("(workers 0: rollouts in the learner's process; an env step is one decision "
                 "of the whole harbour, an agent step one ship's decision)")
    return "\n".join(lines)


if __name__ == "__main__":
    print(report())
