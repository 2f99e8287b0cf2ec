"""``experiment paper``: the paper's section 4 end to end."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import CosimError
from .common import add_ray_argument, load_config_of, start_ray


def _experiment(args: argparse.Namespace) -> int:
    from ..experiments.paper import load_budget, run_paper, tables_markdown

    budget = load_budget(args.budget, args.seeds)
    config = load_config_of(args)
    out = Path(args.out or f"runs/paper-{budget.name}")
    if out.exists() and not out.is_dir():
        raise CosimError(f"--out {out} is a file; give a folder (it is created if missing)")
    start_ray(args, budget.workers, f"a seed of the {budget.name} budget")
    result = run_paper(config, args.config, budget, out, progress=not args.quiet,
                       ray=args.ray)
    print(tables_markdown(result))
    print(f"figures: {out / 'paper.json'}; tables: {out / 'tables.md'}; learning curves: "
          f"{out / 'curves.png'}")
    return 0


def add_experiment_parser(sub: argparse._SubParsersAction) -> None:
    exp = sub.add_parser("experiment", help="reproduce the paper's experiments")
    esub = exp.add_subparsers(dest="experiment", required=True)
    paper = esub.add_parser("paper", help="section 4: ILFAS curriculum vs Random traffic, "
                                          "trained and evaluated on four traffic cases")
    paper.add_argument("--budget", default="small",
                       help="small (minutes: tiny training, a few episodes) or full (ILFAS "
                            "at most 2 M env steps, Random 10x the same seed's ILFAS steps, "
                            "then 1.5 M for ILFAS's local stage, 3 seeds, 100 episodes per "
                            "case; many hours, resumable)")
    paper.add_argument("--seeds", help="override the budget's seeds, e.g. 0,1")
    paper.add_argument("--out", help="experiment folder (default: runs/paper-<budget>); "
                                     "a second run resumes and reuses what is done")
    paper.add_argument("--config", help="config file (default: the project's config.toml)")
    add_ray_argument(paper)
    paper.add_argument("--quiet", action="store_true", help="no progress bars")
    paper.set_defaults(func=_experiment)
