"""``ilfas-cosim train``: the Sailing layer trained through a curriculum, end to end.

Per iteration: every worker collects ``rollout_steps`` decisions with the current network,
starting the episodes the curriculum deals. Each finished episode is recorded with the
curriculum, which promotes a stage by its rule (success over the last N episodes) and
mixes in earlier stages' cases. Then one PPO update (or COMA, ``algo = "coma"``). A stage
starts from the previous stage's weights: the network simply carries on.

Everything lands in ``out``:
- ``checkpoint.pt``: weights, optimiser, curriculum state; training resumes from it;
- ``sailing.pt``: the weights alone, for ``eval`` and ``run --policy``;
- ``weights/sailing-<env steps>.pt`` with ``keep_every``: the weights as they were every so
  many env steps, because one run's last weights can sail a test case far better or worse
  than its weights a few hundred thousand steps before; judge a run over several;
- ``metrics.csv`` and TensorBoard events (``tb/``);
- ``curves.png``: learning curves;
- ``train.json``: the command line, seed and final metrics.
"""

from __future__ import annotations

import functools
import json
import math
import os
import re
import sys
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from ..cache import file_hash
from ..cases.curriculum import load_curriculum
from ..cases.curriculum_run import CurriculumRun
from ..config import Config
from ..errors import CosimError
from ..models import checkpoint
from ..models.networks import SailingNet
from .ppo import ppo_batch, update
from .rollout import WorkerPool
from .train_config import TrainConfig, check_options
from .train_log import TrainLog

if TYPE_CHECKING:
    from .ray_rollout import RayWorkerPool
    from .rollout import Batch

class Trainer:
    def __init__(self, config: Config, tc: TrainConfig, command: str = "",
                 log: Callable[[str], None] | None = None) -> None:
        self.config, self.tc, self.command = config, tc, command
        self.log = log or (lambda msg: print(msg, file=sys.stderr))
        self.curriculum = load_curriculum(tc.curriculum)
        check_options(tc, self.curriculum)
        self.layout = checkpoint.layout(config)
        self.out = Path(tc.out)
        self.run = CurriculumRun(self.curriculum, tc.seed)
        if any(s.missions_by == "failures" for s in self.curriculum.stages):
            self.run.missions = self._own_missions()
        if tc.from_stage is not None:
            self.run.start_at(tc.from_stage)
        torch.manual_seed(tc.seed)
        torch.set_num_threads(1)  # small networks: threads only contend with the workers
        self.rng = np.random.default_rng(tc.seed)
        self.net = SailingNet(self.layout["obs_size"], tc.ppo.hidden)
        if tc.init_sailing is not None:  # layer reuse: what Sailing learnt elsewhere
            data = checkpoint.load_widened(tc.init_sailing, self.layout)
            if int(data["hidden"]) != tc.ppo.hidden:
                raise CosimError(f"--reuse sailing={tc.init_sailing}: its network has "
                                 f"{data['hidden']} hidden units, this run {tc.ppo.hidden}")
            self.net.load_state_dict(data["model"])
        # what this run started from, so a resume or a later reader can tell if it changed
        self.sailing_from_sha = None if tc.init_sailing is None else file_hash(tc.init_sailing)
        self.curriculum_digest = self.curriculum.digest()
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=tc.ppo.learning_rate,
                                          eps=1e-5)
        self.iteration = self.env_steps = self.agent_steps = 0
        # wall seconds of the last iteration's rollout and learner update (bench training)
        self.seconds = {"rollout": 0.0, "update": 0.0}
        self.promotion_steps: list[int] = []  # env steps at each move to the next stage
        self.began_with_cap: int | None = None  # a resumed run's --steps, as it was saved
        self.wall = 0.0
        self.results: deque = deque(maxlen=100)
        self.critic = None
        if tc.algo == "coma":
            from .coma import ComaCritic

            self.critic = ComaCritic(self.layout["obs_size"], self.max_agents, tc.ppo.hidden)
            self.critic_opt = torch.optim.Adam(self.critic.parameters(),
                                               lr=tc.ppo.learning_rate, eps=1e-5)
        anchored = any(s.anchor > 0 for s in self.curriculum.stages)
        # the policy the current stage began with: replays are pulled towards it (anchor)
        self.anchor_net = self._snapshot() if anchored else None

    def _snapshot(self) -> SailingNet:
        net = SailingNet(self.layout["obs_size"], self.tc.ppo.hidden)
        net.load_state_dict(self.net.state_dict())
        return net.requires_grad_(False)

    @functools.cached_property
    def max_agents(self) -> int:
        """Agent rows per step: 1, or with self-play the most ships any case of the
        curriculum sails (read once: it loads every case file)."""
        if not self.tc.self_play:
            return 1
        return max(cf.ship_count for cf in self._case_files.values())

    @functools.cached_property
    def _case_files(self) -> dict:
        """Every case file of the curriculum, loaded once (on first need)."""
        from ..cases.files import load_case_file
        from ..cosim.world import load_harbour

        harbour = load_harbour(self.config.world.map)
        return {c: load_case_file(c, harbour) for c in self.curriculum.case_names()}

    def _own_missions(self) -> dict[str, int]:
        """How many own missions each case of the curriculum has (for missions_by)."""
        return {c: len(cf.own.choices) for c, cf in self._case_files.items()}

    # -- state ------------------------------------------------------------------------------
    @property
    def checkpoint_path(self) -> Path:
        return self.out / "checkpoint.pt"

    def resume(self) -> bool:
        if not self.checkpoint_path.exists():
            return False
        data = checkpoint.load(self.checkpoint_path, self.layout)
        t = data["train"]
        if t["curriculum"] != self.curriculum.name or t["algo"] != self.tc.algo:
            raise CosimError(f"{self.checkpoint_path} belongs to a {t['algo']} run of "
                             f"curriculum {t['curriculum']}; give another --out or --restart")
        if t.get("curriculum_digest", self.curriculum_digest) != self.curriculum_digest:
            raise CosimError(f"{self.checkpoint_path}: the curriculum {self.curriculum.name} "
                             "has changed (stages, cases or promotion) since this run began; "
                             "give another --out or --restart")
        if t.get("sailing_from_sha256", self.sailing_from_sha) != self.sailing_from_sha:
            raise CosimError(f"{self.checkpoint_path}: this run started from other weights "
                             f"than {self.tc.init_sailing} holds now; give another --out or "
                             "--restart")
        self.net.load_state_dict(data["model"])
        self.optimizer.load_state_dict(data["optimizer"])
        if self.critic is not None and "critic" in data:
            self.critic.load_state_dict(data["critic"])
            self.critic_opt.load_state_dict(data["critic_optimizer"])
        if self.anchor_net is not None:  # a checkpoint from before anchors: the weights now
            self.anchor_net.load_state_dict(data.get("anchor", data["model"]))
        self.run.load_state_dict(data["curriculum"])
        self.iteration, self.env_steps = t["iteration"], t["env_steps"]
        self.agent_steps, self.wall = t["agent_steps"], t["wall_time"]
        self.promotion_steps = list(t.get("promotion_steps", []))
        self.began_with_cap = t.get("max_env_steps")
        if self.began_with_cap is None:  # saved before the cap was: its command gives it
            given = re.search(r"--steps (\d+)", t.get("command", ""))
            self.began_with_cap = int(given.group(1)) if given else None
        return True

    def _record(self) -> dict:
        """Where the run stands, stored with every set of weights it writes."""
        return {"curriculum": self.curriculum.name, "algo": self.tc.algo,
                "iteration": self.iteration, "env_steps": self.env_steps,
                "max_env_steps": self.tc.max_env_steps,  # the learning rate anneals over it
                "agent_steps": self.agent_steps, "wall_time": self.wall,
                "seed": self.tc.seed, "command": self.command,
                "promotion_steps": list(self.promotion_steps),
                "curriculum_digest": self.curriculum_digest,
                "sailing_from_sha256": self.sailing_from_sha,
                "stage": None if self.run.finished else self.run.current.name}

    def save(self) -> None:
        train = self._record()
        payload = {"layout": self.layout, "hidden": self.tc.ppo.hidden, "train": train,
                   "model": self.net.state_dict(), "optimizer": self.optimizer.state_dict(),
                   "curriculum": self.run.state_dict()}
        if self.anchor_net is not None:
            payload["anchor"] = self.anchor_net.state_dict()
        if self.critic is not None:
            payload["critic"] = self.critic.state_dict()
            payload["critic_optimizer"] = self.critic_opt.state_dict()
        checkpoint.save(self.checkpoint_path, payload)
        checkpoint.save(self.out / "sailing.pt", self._weights(train))

    def _weights(self, train: dict) -> dict:
        """What ``sailing.pt`` holds: enough for ``eval`` and ``run``, nothing to resume."""
        return {"layout": self.layout, "hidden": self.tc.ppo.hidden, "train": train,
                "model": self.net.state_dict()}

    def keep(self) -> Path:
        """A copy of the weights as they are now, named by the env steps they have had."""
        path = checkpoint.kept_path(self.out / "weights", self.env_steps)
        checkpoint.save(path, self._weights(self._record()))
        return path

    def _validate(self, path: Path) -> None:
        """Sail the weights just kept on the validation suite (``rl.validation``)."""
        from .validation import check_validation_suite, validate

        # here, in local processes: with --ray the actors may be on other hosts, and they
        # keep their CPUs between rollouts, so tasks of ours would wait for them
        workers = max(self.tc.workers, 1)
        if self.tc.ray is not None:
            workers = min(workers, os.cpu_count() or 1)
        row = validate(self.config, check_validation_suite(self.tc.validate), path,
                       self.env_steps, self.out, workers=workers)
        self.log(f"validation ({self.tc.validate}) at {self.env_steps:,} env steps: score "
                 f"{row['score']:.3f}, collision-free {row['collision_free']:.0%}, arrivals "
                 f"{row['success']:.0%}, every rule kept {row['rules_kept']:.0%}")

    # -- the loop ---------------------------------------------------------------------------
    def train(self, progress: bool = True) -> dict:
        tc = self.tc
        self.out.mkdir(parents=True, exist_ok=True)
        report = TrainLog(self.out, tc.max_env_steps, self.env_steps, self.iteration == 0,
                          progress, self.log)
        pool = self.make_pool()
        start = time.perf_counter() - self.wall
        kept = self.env_steps // tc.keep_every if tc.keep_every else 0  # on resume, too
        try:
            while True:
                stop_reason = self.done
                if stop_reason is None and (time.perf_counter() - start) / 60 >= tc.max_minutes:
                    stop_reason = "time budget spent"
                if stop_reason is not None:
                    break
                row = self.iterate(pool)
                self.wall = time.perf_counter() - start
                row.update(wall_time=round(self.wall, 2),
                           steps_per_s=round(self.env_steps / max(self.wall, 1e-9), 1))
                report.write(row, self.wall, self.run.in_final)
                if self.iteration % tc.checkpoint_every == 0:
                    self.save()
                if tc.keep_every and self.env_steps // tc.keep_every > kept:
                    kept = self.env_steps // tc.keep_every
                    path = self.keep()
                    if tc.validate:
                        self._validate(path)
        finally:
            pool.close()
            self.save()
            report.close()
        summary = self.summary(stop_reason)
        (self.out / "train.json").write_text(json.dumps(summary, indent=1))
        return summary

    @property
    def done(self) -> str | None:
        """Why training is over, whatever the clock says (None: it would go on). A resumed
        run that is done trains no further."""
        if self.run.finished:
            return "curriculum finished"
        if self._passed(self.tc.until):
            return f"stage {self.tc.until} passed"
        if self.env_steps >= self.tc.max_env_steps:
            return "step budget spent"
        return None

    def make_pool(self) -> WorkerPool | RayWorkerPool:
        """The rollout workers, seeded from the run's seed and how far it has got: local
        processes, or Ray actors (the same seeds, so the same batches)."""
        if self.tc.ray is not None:
            from .ray_rollout import RayWorkerPool

            pool = RayWorkerPool(self.tc.workers, self.config, self.tc.self_play,
                                 self.max_agents, self.tc.seed + self.iteration,
                                 self.layout["obs_size"], self.tc.ppo.hidden, self.tc.control,
                                 self.tc.ppo.num_envs, self.tc.ray)
            hosts = sorted({host for host, _ in pool.places})
            self.log(f"{pool.size} rollout actors on Ray ({', '.join(hosts)})")
            return pool
        return WorkerPool(self.tc.workers, self.config, self.tc.self_play,
                          self.max_agents, self.tc.seed + self.iteration,
                          self.layout["obs_size"], self.tc.ppo.hidden, self.tc.control,
                          self.tc.ppo.num_envs, self.tc.live)

    def _passed(self, stage: str | None) -> bool:
        if stage is None:
            return False
        names = [s.name for s in self.curriculum.stages]
        return self.run.stage > names.index(stage)

    def iterate(self, pool: WorkerPool) -> dict:
        """One iteration: every worker collects, the curriculum counts the finished
        episodes, one PPO (or COMA) update. Returns its ``metrics.csv`` row."""
        cfg = self.tc.ppo
        if cfg.anneal_lr:  # without it the route stage's success window swung 30-80%
            frac = max(0.0, 1.0 - self.env_steps / self.tc.max_env_steps)
            for opt in (self.optimizer, *([self.critic_opt] if self.critic else [])):
                for group in opt.param_groups:
                    group["lr"] = frac * cfg.learning_rate
        # a final exam's episodes are all sailed by the weights it began with: no update
        # while they are dealt (what little training data they hold is left unused)
        final = self.run.in_final
        episodes = [[self.run.next_episode() for _ in range(16)] for _ in range(pool.size)]
        t0 = time.perf_counter()
        batches = pool.collect(self.net, cfg.rollout_steps, episodes, cfg.gamma)
        t1 = time.perf_counter()
        steps_now = self.env_steps + sum(len(b.rewards) for b in batches)
        self._count(batches, steps_now)
        if final or not any(b.agent_steps for b in batches):
            stats = {}
        elif self.critic is not None:
            from .coma import coma_update

            stats = coma_update(self.net, self.optimizer, self.critic, self.critic_opt,
                                batches, cfg, self.rng, self.anchor_net)
        else:
            batch = ppo_batch(batches, cfg)
            stats = update(self.net, self.optimizer, batch, cfg, self.rng, self.anchor_net)
        self.seconds = {"rollout": t1 - t0, "update": time.perf_counter() - t1}
        self.iteration += 1
        self.env_steps = steps_now
        self.agent_steps += sum(b.agent_steps for b in batches)
        recent = list(self.results)[-20:]
        values = np.concatenate([b.values[b.valid] for b in batches])
        return {"iteration": self.iteration, "env_steps": self.env_steps,
                "agent_steps": self.agent_steps,
                "stage": min(self.run.stage, len(self.curriculum.stages) - 1),
                "stage_name": self.run.current.name if not self.run.finished else "done",
                "success_rate": round(self.run.success_rate, 4),
                "episodes": self.run.episodes,
                "episode_return": round(float(np.mean([r.ret for r in recent])), 3)
                if recent else math.nan,
                "episode_length": round(float(np.mean([r.steps for r in recent])), 1)
                if recent else math.nan,
                "value": round(float(values.mean()), 4) if len(values) else math.nan,
                "outcomes": " ".join(f"{k}:{v}" for k, v in sorted(
                    Counter(r.outcome for r in recent).items())),
                **{k: round(v, 5) for k, v in stats.items()}}

    def _count(self, batches: list[Batch], steps_now: int) -> None:
        """Each finished episode into the curriculum: promotions, final exams, their log."""
        for b in batches:
            for r in b.results:
                finals, name = self.run.finals, self.run.current.name
                was_in_final = self.run.in_final
                promoted = self.run.record(r.tag, r.outcome == "arrival")
                self.results.append(r)
                if self.run.finals > finals:
                    self.log(f"stage '{name}' sits its final exam at {steps_now:,} steps")
                if promoted:
                    self.promotion_steps.append(steps_now)
                    if self.anchor_net is not None:  # the weights the next stage begins
                        # with teach its replays (passed or, at max_episodes, given up)
                        self.anchor_net = self._snapshot()
                    how = ("moved on unpassed from" if self.run.stage - 1 in self.run.given_up
                           else "promoted past")
                    self.log(f"{how} stage '{name}' after {self.run.episodes} "
                             f"episodes, {steps_now:,} steps")
                elif was_in_final and not self.run.in_final:
                    what = f"{r.case}, {r.mission_name}" if r.mission_name else r.case
                    self.log(f"stage '{name}' failed its final exam ({what}: {r.outcome}) "
                             f"at {steps_now:,} steps; training on")

    def summary(self, stop_reason: str) -> dict:
        stages = self.curriculum.stages
        promos = self.run.promotions
        first = (self.curriculum.stage_index(self.tc.from_stage, "--from-stage")
                 if self.tc.from_stage else 0)
        return {"command": self.command, "seed": self.tc.seed, "curriculum": self.curriculum.name,
                "algo": self.tc.algo, "self_play": self.tc.self_play, "stop": stop_reason,
                "control": self.tc.control or "PID autopilot",
                "sailing_from": self.tc.init_sailing or "scratch",
                "sailing_from_sha256": self.sailing_from_sha,
                "from_stage": self.tc.from_stage or stages[0].name,
                "iterations": self.iteration, "env_steps": self.env_steps,
                "max_env_steps": self.tc.max_env_steps,
                "agent_steps": self.agent_steps, "wall_time_s": round(self.wall, 1),
                "episodes": self.run.episodes,
                "stages_passed": [stages[i].name for i in range(first, min(self.run.stage,
                                                                           len(stages)))
                                  if i not in self.run.given_up],
                "stages_given_up": [stages[i].name for i in self.run.given_up],
                "promotion_episodes": promos,
                "promotion_env_steps": list(self.promotion_steps),
                "current_stage": self.run.current.name if not self.run.finished else None,
                "success_rate": self.run.success_rate,
                "validation": self._best_validation(),
                "ppo": asdict(self.tc.ppo)}

    def _best_validation(self) -> dict | None:
        """The best kept weights by the validation suite (``best.pt``), if it sailed any."""
        if not self.tc.validate:
            return None
        from .validation import best

        return {"suite": self.tc.validate, "best": best(self.out / "validation.csv")}

