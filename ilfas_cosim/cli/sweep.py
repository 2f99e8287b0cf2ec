"""``sweep FILE.toml``: training settings compared over seeds, ranked on validation."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import add_ray_argument, check_writable, load_config_of, start_ray


def _sweep(args: argparse.Namespace) -> int:
    from ..experiments.sweep import load_sweep, markdown, run_sweep

    config = load_config_of(args)
    sweep = load_sweep(args.file, config)  # every setting checked before any run
    start_ray(args, max(1, int(sweep.train.get("workers", 2))),
              f"a run of the sweep ([train] workers = {sweep.train.get('workers', 2)})")
    out = check_writable(Path(args.out or f"runs/sweep-{sweep.name}"), "--out")
    result = run_sweep(config, sweep, out, ray=args.ray, progress=not args.quiet)
    print(markdown(result))
    print(f"figures: {out / 'sweep.json'}; table: {out / 'sweep.md'}")
    return 0


def add_sweep_parser(sub: argparse._SubParsersAction) -> None:
    sw = sub.add_parser("sweep", help="train settings over seeds, ranked by validation")
    sw.add_argument("file", help="a sweep file (.toml): [train], [settings], seeds")
    sw.add_argument("--out", help="sweep folder (default: runs/sweep-<name>); a second run "
                    "resumes and reuses the runs done")
    sw.add_argument("--config", help="config file (default: the project's config.toml)")
    add_ray_argument(sw)
    sw.add_argument("--quiet", action="store_true", help="no progress bars")
    sw.set_defaults(func=_sweep)
