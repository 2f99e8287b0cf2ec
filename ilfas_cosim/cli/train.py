"""``train``: the Sailing layer through a curriculum."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from ..errors import CosimError
from ..rl import NUM_ENVS
from ..stopping import StopSignals
from .common import (
    CONTROL_HELP,
    add_ray_argument,
    check_at_least,
    check_control,
    check_writable,
    load_config_of,
    start_ray,
)


def _train(args: argparse.Namespace) -> int:
    import shutil

    from ..rl.ppo import PPOConfig
    from ..rl.train import TrainConfig, Trainer

    config = load_config_of(args)
    check_at_least(("--workers", args.workers, 0), ("--steps", args.steps, 1),
                   ("--keep-every", args.keep_every, 0), ("--rollout", args.rollout, 1),
                   ("--envs", args.envs, 1))
    from ..cases.curriculum import find_curriculum

    curriculum = find_curriculum(args.curriculum)
    if args.validate:
        from ..rl.validation import check_validation_suite

        check_validation_suite(args.validate)
        if not args.keep_every:
            raise CosimError(f"--validate {args.validate} sails the weights a run keeps: give "
                             "--keep-every STEPS too")
    if args.ray is not None:
        if args.live:
            raise CosimError("--live serves a local rollout worker's episodes, and --ray runs "
                             "them on the cluster: drop one of the two")
        from ..rl.ray_rollout import check_workers

        check_workers(args.workers)
        start_ray(args, args.workers)
    out = Path(args.out or f"runs/{curriculum.stem}")
    if args.restart and out.exists():
        shutil.rmtree(out)
    check_writable(out, "--out")
    reused = {"control": args.control, "sailing": None}
    for item in args.reuse or []:
        layer_, _, path = item.partition("=")
        if layer_ not in reused or not path:
            raise CosimError(f"--reuse {item}: write --reuse control=PATH|learned (a Control "
                             "checkpoint or the shipped one, kept unchanged) or --reuse "
                             "sailing=PATH (a sailing.pt to start Sailing from)")
        reused[layer_] = path
    if reused["control"]:  # checked now, named by its file in train.json
        from ..rl.control import control_path

        check_control(reused["control"], load_config_of(args))
        reused["control"] = str(control_path(reused["control"]))
    live = None
    if args.live:
        from ..recording.live import parse_endpoint

        live = parse_endpoint(args.live)
    tc = TrainConfig(curriculum=str(curriculum), out=out, seed=args.seed,
                     control=reused["control"], init_sailing=reused["sailing"],
                     workers=args.workers, algo=args.algo, self_play=args.self_play,
                     max_env_steps=args.steps, max_minutes=args.minutes, until=args.until,
                     from_stage=args.from_stage, keep_every=args.keep_every,
                     validate=args.validate, live=live, ray=args.ray,
                     ppo=PPOConfig(rollout_steps=args.rollout, num_envs=args.envs))
    command = "ilfas-cosim " + " ".join(sys.argv[1:]) if sys.argv else ""
    trainer = Trainer(config, tc, command)
    StopSignals(signal.SIGTERM)  # like Ctrl-C: the trainer saves on the way out
    if trainer.resume():
        print(f"resuming {out} at {trainer.env_steps:,} steps, stage "
              f"{trainer.run.current.name}", file=sys.stderr)
    try:
        s = trainer.train(progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"interrupted at {trainer.env_steps:,} env steps; the checkpoint is "
              f"{trainer.checkpoint_path}: run the same command to resume", file=sys.stderr)
        return 130
    print(f"{s['stop']}: {s['env_steps']:,} env steps ({s['agent_steps']:,} agent steps) in "
          f"{s['wall_time_s']:.0f} s, {s['episodes']} episodes")
    print(f"stages passed: {', '.join(s['stages_passed']) or 'none'}"
          + (f"; moved on unpassed (max_episodes): {', '.join(s['stages_given_up'])}"
             if s["stages_given_up"] else "")
          + (f"; now in {s['current_stage']} at {s['success_rate']:.0%} success"
             if s["current_stage"] else ""))
    print(f"weights: {out / 'sailing.pt'}; metrics: {out / 'metrics.csv'}, "
          f"{out / 'curves.png'}")
    return 0


def add_train_parser(sub: argparse._SubParsersAction) -> None:
    tr = sub.add_parser("train", help="train the Sailing layer through a curriculum")
    tr.add_argument("--curriculum", default="ilfas", help="ilfas, random or a curriculum file")
    tr.add_argument("--config", help="config file (default: the project's config.toml)")
    tr.add_argument("--out", help="run folder (default: runs/<curriculum>); an existing "
                                  "checkpoint there is resumed")
    tr.add_argument("--restart", action="store_true", help="discard --out and start over")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--workers", type=int, default=2, help="rollout processes (0: this one)")
    tr.add_argument("--algo", default="ppo", help="ppo or coma")
    tr.add_argument("--self-play", action="store_true",
                    help="the case-driven neighbours are learning agents too (same network)")
    tr.add_argument("--steps", type=int, default=1_000_000, help="env step budget")
    tr.add_argument("--minutes", type=float, default=30.0, help="wall-time budget")
    tr.add_argument("--until", help="stop once this stage is passed")
    tr.add_argument("--from-stage", metavar="STAGE",
                    help="begin the curriculum at this stage, as though the earlier ones were "
                         "passed (with --reuse sailing=PATH: weights that passed them); their "
                         "cases still replay")
    tr.add_argument("--rollout", type=int, default=512,
                    help="decisions per worker per update, shared among its --envs episodes")
    tr.add_argument("--envs", type=int, default=NUM_ENVS, metavar="N",
                    help="episodes each worker sails at once, in one vector env (default "
                         f"{NUM_ENVS}; 1: one at a time)")
    tr.add_argument("--keep-every", type=int, default=0, metavar="STEPS",
                    help="also keep the weights every STEPS env steps, as "
                         "<out>/weights/sailing-<env steps>.pt (0: only the last)")
    tr.add_argument("--validate", metavar="SUITE", help="sail every set of weights it keeps "
                    "(--keep-every) on this suite, the validation one (never a test suite): "
                    "<out>/validation.csv, a panel of curves.png, and the best set as "
                    "<out>/best.pt")
    tr.add_argument("--live", nargs="?", const="127.0.0.1:8765", metavar="HOST:PORT",
                    help="serve the episodes of one rollout slot to Foxglove over WebSocket "
                         "as they are sailed (default 127.0.0.1:8765; docs/running.md)")
    tr.add_argument("--control", help=CONTROL_HELP)
    tr.add_argument("--reuse", action="append", metavar="LAYER=PATH",
                    help="control=PATH: keep a trained Control layer unchanged and train only "
                         "Sailing on top; sailing=PATH: start Sailing from trained weights "
                         "(e.g. another harbour's)")
    add_ray_argument(tr)
    tr.add_argument("--quiet", action="store_true",
                    help="no progress bar (into a log, where the bar is off: no status line "
                         "every five minutes); stage events still print")
    tr.set_defaults(func=_train)
