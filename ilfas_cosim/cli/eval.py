"""``eval``: policies over cases or suites, one table."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import CosimError
from .common import (
    CONTROL_HELP,
    POLICY_HELP,
    add_ray_argument,
    check_at_least,
    check_control,
    load_config_of,
    start_ray,
    writable_file,
)

if TYPE_CHECKING:
    from ..config import Config


def _eval(args: argparse.Namespace) -> int:
    """Each policy on each case (or suite); several of either also print a table of them."""
    from ..launcher import check_case
    from ..policies import POLICIES, check_policy
    from ..rl.evaluate import policies_in
    from ..rl.fleet import case_label

    config = load_config_of(args)
    suites = []
    if args.suite:
        from ..cases.suite import load_suite

        if args.episodes is not None or args.seed is not None:
            raise CosimError("--suite fixes its episodes and seeds (cases/suites/NAME.toml); "
                             "drop --episodes and --seed, or evaluate --case instead")
        suites = [load_suite(name) for name in dict.fromkeys(args.suite)]
        cases = []
    else:
        cases = list(dict.fromkeys(args.case))  # a case named twice is sailed once
        for case in cases:
            check_case(case)
        labels: dict[str, str] = {}
        for case in cases:
            if labels.setdefault(case_label(case), case) != case:
                raise CosimError(f"--case {labels[case_label(case)]} and {case} would both "
                                 f"be '{case_label(case)}' in the table; evaluate them apart")
    policies: list[tuple[str, object]] = []
    for given in dict.fromkeys(args.policy):
        named = given in POLICIES  # wins over a folder of the same name
        folder = not named and Path(given).is_dir()
        policies += policies_in(Path(given)) if folder else [(given, given)]
    for _, policy in policies:
        check_policy(str(policy), config)
    episodes = 100 if args.episodes is None else args.episodes
    seed = 10_000 if args.seed is None else args.seed
    check_at_least(("--episodes", episodes, 1), ("--workers", args.workers, 0))
    if args.control:
        check_control(args.control, config)
    json_out = writable_file(args.json) if args.json else None
    render = _render_dir(args.render) if args.render else None
    workers = (os.cpu_count() or 1) if args.workers is None else args.workers
    start_ray(args, max(1, workers))
    if suites:
        return _eval_suites(args, config, suites, policies, workers, json_out, render)
    return _eval_cases(args, config, cases, policies, episodes, seed, workers, json_out,
                       render)


def _eval_cases(args: argparse.Namespace, config: Config, cases: list[str], policies: list,
                episodes: int, seed: int, workers: int, json_out: Path | None,
                render: Path | None) -> int:
    from tqdm import tqdm

    from ..rl.evaluate import evaluate, report, table

    one = len(policies) == 1 and len(cases) == 1  # --json holds it, not a list
    several = len(policies) > 1
    results = []
    for label, policy in policies:
        for case in cases:
            bar = tqdm(total=episodes, unit="episode", file=sys.stderr,
                       disable=True if args.quiet else None,  # None: off in a log
                       desc=f"{case}, {label}" if several else case)
            folder = render
            if render is not None and several:  # one picture per case and policy
                folder = render / _safe_label(label)
                folder.mkdir(exist_ok=True)
            r = evaluate(config, case, str(policy), episodes, seed,
                         progress=lambda ep, s, bar=bar: bar.update(1), control=args.control,
                         workers=workers, render=folder, ray=args.ray)
            bar.close()
            print(report(r), flush=True)
            results.append((label, r))
            if json_out:  # after every evaluation: an interruption keeps those done
                _write_json(json_out, results[0][1] if one
                            else [{"label": label, **r} for label, r in results])
    if len(results) > 1:
        print(table(results))
    return 0


def _eval_suites(args: argparse.Namespace, config: Config, suites: list, policies: list,
                 workers: int, json_out: Path | None, render: Path | None) -> int:
    from tqdm import tqdm

    from ..rl.suites import evaluate_suite, suite_table, summary_lines

    results = []
    for label, policy in policies:
        for suite in suites:
            bar = tqdm(total=suite.episodes, unit="episode", file=sys.stderr,
                       disable=True if args.quiet else None, desc=f"{suite.name}, {label}")
            folder = None
            if render is not None:
                folder = render / f"{suite.name}-{_safe_label(label)}"
                folder.mkdir(exist_ok=True)
            r = evaluate_suite(config, suite, str(policy),
                               progress=lambda case, ep, bar=bar: bar.update(1),
                               control=args.control, workers=workers, render=folder,
                               ray=args.ray)
            bar.close()
            print("\n".join(summary_lines(r)), flush=True)
            results.append((label, r))
            if json_out:
                _write_json(json_out, results[0][1] if len(policies) == len(suites) == 1
                            else [{"label": label, **r} for label, r in results])
    print(suite_table(results))
    if render is not None:
        print(f"tracks drawn in {render}/")
    return 0


def _safe_label(label: object) -> str:
    """A policy's label as a folder name: ``learned``, ``sailing-000200704``, ``1_024 steps``
    -> ``1_024_steps``."""
    text = Path(str(label)).stem if str(label).endswith(".pt") else str(label)
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text)


def _render_dir(path: str) -> Path:
    """``--render DIR``: a folder for the pictures, made now if its parent exists."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise CosimError(f"--render {path} is a file; give a folder for the pictures")
    if not p.parent.is_dir():
        raise CosimError(f"--render {path}: no folder {p.parent}; create it or give another "
                         "path")
    p.mkdir(exist_ok=True)
    if not os.access(p, os.W_OK):
        raise CosimError(f"--render {path} cannot be written (permission denied)")
    return p


def _write_json(path: Path, data: Any) -> None:
    """Whole or not at all: a Ctrl-C mid-write leaves the previous file."""
    import json

    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as fh:
        json.dump(data, fh, indent=1)
    os.replace(tmp, path)


def add_eval_parser(sub: argparse._SubParsersAction) -> None:
    ev = sub.add_parser("eval", help="a policy over many episodes of a case, or a suite")
    what = ev.add_mutually_exclusive_group(required=True)
    what.add_argument("--case", nargs="+", help="one case or several (names or .toml files)")
    what.add_argument("--suite", nargs="+", help="one suite or several (cases/suites/: "
                      "imazu, encounters, paper): their cases, episodes and seeds fixed, "
                      "with COLREG figures over them")
    ev.add_argument("--policy", nargs="+", default=["learned"],
                    help=POLICY_HELP + "; or a training run's folder: every set of weights "
                    "it kept (train --keep-every), then its sailing.pt. Several: a table")
    ev.add_argument("--episodes", type=int, help="episodes per policy and case (default 100, "
                    "the paper's count; a suite fixes its own)")
    ev.add_argument("--seed", type=int, help="first seed (default 10000, held out from "
                    "training's; a suite fixes its own)")
    ev.add_argument("--config", help="config file (default: the project's config.toml)")
    ev.add_argument("--json", help="also write the figures to this JSON file (a list of "
                    "them for several policies, cases or suites)")
    ev.add_argument("--render", metavar="DIR", help="draw the first episode of each case "
                    "(tracks, closest approaches, rules) as a PNG in DIR")
    ev.add_argument("--control", help=CONTROL_HELP)
    ev.add_argument("--workers", type=int, help="processes sailing episodes side by side "
                    "(default: one per core, so on a shared machine give fewer; 0 or 1: "
                    "this process). The figures do not depend on it")
    add_ray_argument(ev)
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.set_defaults(func=_eval)
