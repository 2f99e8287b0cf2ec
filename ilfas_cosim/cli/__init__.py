"""``ilfas-cosim`` command line.

Every command prints one clear ``error:`` line and exits non-zero on bad input; a traceback
means a bug in ilfas-cosim (set ``ILFAS_LOG=debug`` for details).
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import CosimError
from ..rl import NUM_ENVS
from ..stopping import StopSignals, follow_parent
from .ais import add_from_ais_parser
from .common import (
    CONTROL_HELP,
    EXIT_BAD_INPUT,
    POLICY_HELP,
    check_at_least,
    check_control,
    check_writable,
    load_config_of,
)
from .control import add_control_parser

if TYPE_CHECKING:
    from ..config import Config


def _fmus_build(args: argparse.Namespace) -> int:
    from ..fmi.build import build, discover

    sources = discover()
    if args.names:
        known = {s.name: s for s in sources}
        unknown = [n for n in args.names if n not in known]
        if unknown:
            raise CosimError(f"no FMU source named {', '.join(unknown)}; known: "
                             f"{', '.join(sorted(known))}")
        sources = [known[n] for n in args.names]
    for k, source in enumerate(sources, 1):
        if args.force or source.is_stale():
            path = build(source)
            state = "built"
        else:
            path, state = source.fmu_path, "up to date"
        print(f"[{k}/{len(sources)}] {source.name:10s} {state:10s} {path}")
    return 0


def _manoeuvre_table() -> list[str]:
    from ..fmi.manoeuvres import turning_circle, zigzag
    from ..fmi.presets import load_presets

    rows = ["preset            L [m]  U [m/s]  advance/L  tactical/L  10/10 os1/os2 [deg]"
            "  20/20 os1 [deg]"]
    for name, vessel in load_presets().items():
        t = turning_circle(name)
        z10, z20 = zigzag(name, 10.0), zigzag(name, 20.0)
        rows.append(f"{name:16s} {vessel.length:6.1f} {vessel.service_speed:8.2f} "
                    f"{t.advance / vessel.length:10.2f} {t.tactical_diameter / vessel.length:11.2f}"
                    f" {z10.first_overshoot_deg:10.1f} / {z10.second_overshoot_deg:4.1f}"
                    f" {z20.first_overshoot_deg:16.1f}")
    return rows


def _fmus_validate(args: argparse.Namespace) -> int:
    import zipfile

    from fmpy.validation import validate_fmu

    from ..fmi.archive import member_problems
    from ..fmi.build import build_all, ensure_built

    paths = [Path(p) for p in args.files] if args.files else build_all()
    bad = 0
    for path in paths:
        path = ensure_built(path)
        try:
            problems = member_problems(path) or validate_fmu(str(path))
        except (zipfile.BadZipFile, OSError) as e:  # not an FMU at all: say so, go on
            problems = [f"not a readable FMU (an FMU is a zip archive): {e}"]
        if problems:
            bad += 1
            print(f"{path}: {len(problems)} problem(s)")
            for p in problems:
                print(f"  - {p}")
        else:
            print(f"{path}: valid")
    if args.manoeuvres:
        print()
        print("\n".join(_manoeuvre_table()))
    return 1 if bad else 0


def _harbour():
    from ..config import load_config
    from ..cosim.world import load_harbour

    return load_harbour(load_config().world.map)


def _cases_list(args: argparse.Namespace) -> int:
    from ..cases.curriculum import list_curricula, load_curriculum
    from ..cases.model import case_name, list_case_files, load_case_file

    harbour = _harbour()
    print(f"{'case':24s} {'ships':>5s}  description")
    for path in list_case_files():
        name = case_name(path)
        try:
            cf = load_case_file(path, harbour)
            print(f"{name:24s} {cf.ship_count - 1:5d}  {cf.description}")
        except CosimError as e:
            print(f"{name:24s} {'?':>5s}  (invalid: run `ilfas-cosim cases validate "
                  f"{path}`: {str(e)[:60]}...)")
    print(f"\n{'curriculum':18s} {'stages':>6s}  description")
    for path in list_curricula():
        try:
            c = load_curriculum(path)
            print(f"{c.name:18s} {len(c.stages):6d}  {c.description}")
        except CosimError:
            print(f"{path.stem:18s} {'?':>6s}  (invalid: run `ilfas-cosim cases validate`)")
    from ..cases.suite import list_suites, load_suite

    print(f"\n{'suite':18s} {'episodes':>8s}  description (eval --suite NAME)")
    for name in list_suites():
        try:
            suite = load_suite(name)
            print(f"{suite.name:18s} {suite.episodes:8d}  {suite.description}")
        except CosimError as e:
            print(f"{name:18s} {'?':>8s}  (invalid: {str(e)[:60]}...)")
    return 0


def _has_stages(path: Path) -> bool:
    """Whether a TOML file is a curriculum (unreadable ones are left to the case loader)."""
    from ..tomlcompat import tomllib

    try:
        return "stages" in tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def _cases_show(args: argparse.Namespace) -> int:
    from ..cases.curriculum import find_curriculum, load_curriculum
    from ..cases.describe import describe_case_file, describe_curriculum
    from ..cases.model import find_case_file, load_case_file
    from ..render import case_picture

    try:
        path = find_case_file(args.name)
    except CosimError:  # not a case: a curriculum, if it names one
        path = None
    if path is None or _has_stages(path):
        try:
            curriculum = load_curriculum(find_curriculum(args.name) if path is None else path)
        except CosimError:
            if path is not None:
                raise
        else:
            print(describe_curriculum(curriculum))
            return 0
    harbour = _harbour()
    cf = load_case_file(args.name, harbour)
    print(describe_case_file(cf))
    png = Path(args.png) if args.png else Path(f"{cf.name}.png")
    if not png.parent.is_dir():
        raise CosimError(f"cannot write {png}: folder {png.parent} does not exist")
    print(f"\nwaypoints drawn on its map: {case_picture(cf, png)}")
    return 0


def _cases_validate(args: argparse.Namespace) -> int:
    from ..cases.curriculum import find_curriculum, list_curricula, load_curriculum
    from ..cases.model import find_case_file, is_case_file, list_case_files, load_case_file

    def named(arg: str) -> Path:  # a path, or the name of a shipped case or curriculum
        for find in (find_case_file, find_curriculum):
            try:
                return find(arg)
            except CosimError:
                pass
        return Path(arg)

    harbour = _harbour()
    paths = [named(p) for p in args.paths] or [*list_case_files(), *list_curricula()]
    bad = 0
    for path in paths:
        try:
            if not path.is_file():
                raise CosimError(f"{path}: no such file, nor a case or curriculum of that "
                                 "name ('ilfas-cosim cases list' lists them)")
            if path.parent.name == "curricula" or not is_case_file(path):
                c = load_curriculum(path)
                print(f"ok     {path}  (curriculum, {len(c.stages)} stages)")
            else:
                cf = load_case_file(path, harbour)
                print(f"ok     {path}  (case file, {len(cf.cases)} cases, "
                      f"{len(cf.targets)} targets, {cf.ship_count - 1} ships)")
        except CosimError as e:
            bad += 1
            print(f"error: {e}", file=sys.stderr)
    if bad:
        print(f"{bad} of {len(paths)} file(s) invalid", file=sys.stderr)
    return EXIT_BAD_INPUT if bad else 0


def _episodes_config(args: argparse.Namespace):
    """The config, once ``--case``, ``--policy`` and ``--episodes`` are known to be good."""
    from ..launcher import check_case
    from ..policies import check_policy

    config = load_config_of(args)
    check_case(args.case)
    check_policy(args.policy, config)
    check_at_least(("--episodes", args.episodes, 1))
    return config


def _run(args: argparse.Namespace) -> int:
    from ..launcher import launch, preflight

    config = _episodes_config(args)
    if args.control:
        check_control(args.control, config)
    live = None
    if args.live:
        from ..recording.live import parse_endpoint

        if args.no_record:
            raise CosimError("--live serves what the recorder writes: drop --no-record")
        live = parse_endpoint(args.live)
    preflight(config, args.case, args.control)
    status, _ = launch(config, args.config, args.case, args.episodes, args.seed, args.policy,
                       record=not args.no_record, control=args.control, live=live)
    return status


def _train(args: argparse.Namespace) -> int:
    import shutil
    from pathlib import Path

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
                     validate=args.validate, live=live,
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
          + (f"; now in {s['current_stage']} at {s['success_rate']:.0%} success"
             if s["current_stage"] else ""))
    print(f"weights: {out / 'sailing.pt'}; metrics: {out / 'metrics.csv'}, "
          f"{out / 'curves.png'}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    """Each policy on each case (or suite); several of either also print a table of them."""
    from ..launcher import check_case
    from ..policies import POLICIES, check_policy
    from ..rl.evaluate import case_label, policies_in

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
    json_out = _writable(args.json) if args.json else None
    render = _render_dir(args.render) if args.render else None
    workers = (os.cpu_count() or 1) if args.workers is None else args.workers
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
                         workers=workers, render=folder)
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
                               control=args.control, workers=workers, render=folder)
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


def _writable(path: str) -> Path:
    """``path``, once a file can be written there: before hours of evaluation, not after."""
    p = Path(path)
    if p.is_dir():
        raise CosimError(f"--json {path} is a folder; give a file name, e.g. {p / 'eval.json'}")
    if not p.parent.is_dir():
        raise CosimError(f"--json {path}: no folder {p.parent}; create it or give another path")
    if not os.access(p.parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise CosimError(f"--json {path} cannot be written (permission denied); give another path")
    return p


def _write_json(path: Path, data: Any) -> None:
    """Whole or not at all: a Ctrl-C mid-write leaves the previous file."""
    import json

    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as fh:
        json.dump(data, fh, indent=1)
    os.replace(tmp, path)


def _sim(args: argparse.Namespace) -> int:
    from ..bus.nodes import run_sim

    # the episode's recording is closed on the way out; SIGINT too, as the sim may have been
    # started with it ignored (``&`` in a non-interactive shell), which Python then leaves
    StopSignals(signal.SIGINT, signal.SIGTERM)
    follow_parent()
    config = load_config_of(args)
    live = None
    if args.live:
        from ..recording.live import parse_endpoint

        live = parse_endpoint(args.live)
    return run_sim(config, args.case, args.run_id, args.episodes, args.seed,
                   args.listen or config.bus.listen, args.connect or config.bus.connect,
                   record=not args.no_record, timeout=args.timeout, control=args.control,
                   live=live)


def _orchestrator(args: argparse.Namespace) -> int:
    from ..bus.nodes import OrchestratorNode

    follow_parent()
    config = load_config_of(args)
    return OrchestratorNode(config, args.run_id, args.listen or [],
                            args.connect or config.bus.connect).serve()


def _policy(args: argparse.Namespace) -> int:
    from ..bus.nodes import PolicyNode

    follow_parent()
    config = load_config_of(args)
    return PolicyNode(config, args.run_id, args.name, args.policy, args.listen or [],
                      args.connect or config.bus.connect).serve()


def _replay(args: argparse.Namespace) -> int:
    from ..recording.reader import read_episode
    from ..replay import describe, render, verify

    if args.recover:
        from ..recording.recover import recover

        cut = recover(Path(args.file), Path(args.recover))
        state = "whole already" if cut.complete else "cut: read to its last complete record"
        print(f"recovered {cut.messages} messages of {args.file} ({state}) -> {args.recover}")
        args.file = args.recover
    ep = read_episode(args.file)
    if not len(ep.states()):
        raise CosimError(f"{args.file} holds no ship state (the recording stopped before "
                         "its first step); nothing to replay")
    print(describe(ep))
    if args.info:
        from ..recording.reader import mcap_info

        print(mcap_info(args.file))
    status = 0
    if args.render:
        out = render(ep, Path(args.render))
        print(f"  {'picture' if out.suffix == '.png' else 'animation'}: {out}")
    if args.verify:
        ok, report = verify(ep)
        print(f"  {report}")
        status = 0 if ok else 1
    return status


def _experiment(args: argparse.Namespace) -> int:
    from ..experiments.paper import load_budget, run_paper, tables_markdown

    budget = load_budget(args.budget, args.seeds)
    config = load_config_of(args)
    out = Path(args.out or f"runs/paper-{budget.name}")
    if out.exists() and not out.is_dir():
        raise CosimError(f"--out {out} is a file; give a folder (it is created if missing)")
    result = run_paper(config, args.config, budget, out, progress=not args.quiet)
    print(tables_markdown(result))
    print(f"figures: {out / 'paper.json'}; tables: {out / 'tables.md'}; learning curves: "
          f"{out / 'curves.png'}")
    return 0


BENCHMARKS = ("fmus", "decision", "bus", "training", "suites", "ais")


def _bench(args: argparse.Namespace) -> int:
    from ..bench import ais, bus, decision, fmus, suites, training

    modules = {"fmus": fmus, "decision": decision, "bus": bus, "training": training,
               "suites": suites, "ais": ais}
    what = args.what or list(BENCHMARKS)
    unknown = [w for w in what if w not in modules]
    if unknown:
        raise CosimError(f"unknown benchmark '{unknown[0]}'; available: {', '.join(BENCHMARKS)}")
    for name in what:
        print(modules[name].report(quick=args.quick))
        print()
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ilfas-cosim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    fmus = sub.add_parser("fmus", help="build and check the hull and environment FMUs")
    fsub = fmus.add_subparsers(dest="fmus_command", required=True)
    b = fsub.add_parser("build", help="compile FMUs from their C sources (only stale ones)")
    b.add_argument("names", nargs="*", help="FMU source names (default: all)")
    b.add_argument("--force", action="store_true", help="rebuild even if up to date")
    b.set_defaults(func=_fmus_build)
    v = fsub.add_parser("validate", help="run fmpy's validation on FMUs")
    v.add_argument("files", nargs="*", help="FMU files (default: every built-in FMU)")
    v.add_argument("--manoeuvres", action="store_true",
                   help="also run the IMO turning and zig-zag tests for every vessel preset")
    v.set_defaults(func=_fmus_validate)

    run = sub.add_parser("run", help="run a case: simulator, orchestrator and policies as "
                                     "separate processes on the zenoh bus, every episode "
                                     "recorded to MCAP")
    run.add_argument("--case", required=True, help="case name (cases/NAME.toml) or path")
    run.add_argument("--episodes", type=int, default=1, help="episodes to sail, one MCAP "
                                                             "file each (default 1)")
    run.add_argument("--seed", type=int, default=0, help="seed of the first episode; the "
                                                         "next ones count up from it")
    run.add_argument("--config", help="config file (default: the project's config.toml)")
    run.add_argument("--policy", default="learned", help=POLICY_HELP)
    run.add_argument("--no-record", action="store_true", help="do not write MCAP files")
    run.add_argument("--control", help=CONTROL_HELP)
    run.add_argument("--live", nargs="?", const="127.0.0.1:8765", metavar="HOST:PORT",
                     help="serve the episode as it is sailed to Foxglove over WebSocket "
                          "(default 127.0.0.1:8765; docs/running.md)")
    run.set_defaults(func=_run)

    def node(name: str, help_: str,
             func: Callable[[argparse.Namespace], int]) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_)
        p.add_argument("--config", help="config file (default: the project's config.toml)")
        p.add_argument("--run-id", required=True, help="the run this node belongs to")
        p.add_argument("--listen", action="append", help="zenoh endpoint to listen on "
                                                         "(default: [bus] listen)")
        p.add_argument("--connect", action="append", help="zenoh endpoint to connect to "
                                                          "(default: [bus] connect)")
        p.set_defaults(func=func)
        return p

    sim = node("sim", "the simulator node (execution + recorder), alone", _sim)
    sim.add_argument("--case", required=True, help="case name (cases/NAME.toml) or path")
    sim.add_argument("--episodes", type=int, default=1, help="episodes to sail (default 1)")
    sim.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    sim.add_argument("--no-record", action="store_true", help="do not write MCAP files")
    sim.add_argument("--control", help=CONTROL_HELP)
    sim.add_argument("--live", metavar="HOST:PORT", help="serve the recording's topics "
                                                          "live (Foxglove WebSocket)")
    sim.add_argument("--timeout", type=float, default=10.0,
                     help="s to wait for a node's answer before it counts as lost")
    node("orchestrator", "the case orchestrator node, alone", _orchestrator)
    pol = node("policy", "a policy node, alone", _policy)
    pol.add_argument("--name", default="all",
                     help="all (every ship, the default layout), or own (the autonomous ship) "
                          "and neighbours (the case-driven ships) as two processes; must match "
                          "[bus] policies")
    pol.add_argument("--policy", default="learned", help=POLICY_HELP)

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
    tr.add_argument("--quiet", action="store_true",
                    help="no progress bar (into a log, where the bar is off: no status line "
                         "every five minutes); stage events still print")
    tr.set_defaults(func=_train)

    add_control_parser(sub)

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
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.set_defaults(func=_eval)

    rep = sub.add_parser("replay", help="summarise, draw or re-simulate a recorded episode")
    rep.add_argument("file", help="an episode recording (.mcap)")
    rep.add_argument("--render", metavar="OUT", help="draw it: OUT.gif or .mp4 (animation), "
                                                     ".png (the whole track)")
    rep.add_argument("--verify", action="store_true",
                     help="re-simulate from the recording and compare every state bit for bit")
    rep.add_argument("--info", action="store_true",
                     help="also print the file's summary as the mcap CLI's 'mcap info' does")
    rep.add_argument("--recover", metavar="OUT",
                     help="rewrite a cut recording (its writer died, the power went) into a "
                          "valid MCAP at OUT, to its last complete record; the file itself is "
                          "left as it is")
    rep.set_defaults(func=_replay)

    cases = sub.add_parser("cases", help="the case library and curricula")
    csub = cases.add_subparsers(dest="cases_command", required=True)
    csub.add_parser("list", help="every case file and curriculum").set_defaults(func=_cases_list)
    show = csub.add_parser("show", help="print a case file and draw its waypoints to a PNG, "
                                        "or print a curriculum's stages")
    show.add_argument("name", help="case or curriculum name (cases/NAME.toml, "
                                   "cases/curricula/NAME.toml) or path")
    show.add_argument("--png", help="picture to write (default: NAME.png here)")
    show.set_defaults(func=_cases_show)
    val = csub.add_parser("validate", help="check case files and curricula")
    val.add_argument("paths", nargs="*", help="case or curriculum names, or files, to check "
                     "(default: every shipped one)")
    val.set_defaults(func=_cases_validate)
    add_from_ais_parser(csub)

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
    paper.add_argument("--quiet", action="store_true", help="no progress bars")
    paper.set_defaults(func=_experiment)

    bench = sub.add_parser("bench", help="benchmarks, side by side in one run")
    bench.add_argument("what", nargs="*",
                       help="which benchmarks: fmus, decision, bus, training, suites, ais "
                       "(default: all)")
    bench.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    bench.set_defaults(func=_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    level = os.environ.get("ILFAS_LOG", "warning").upper()
    logging.basicConfig(level=getattr(logging, level, logging.WARNING),
                        format="%(levelname)s %(name)s: %(message)s")
    args = build_parser().parse_args(argv)
    try:
        # every seed feeds numpy's generators, which take none below 0
        check_at_least(("--seed", getattr(args, "seed", None), 0))
        if getattr(args, "control", None) == "pid":  # the default, named
            args.control = None
        return args.func(args)
    except CosimError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError as e:
        if not _stdout_gone():
            from ..launcher import EXIT_NODE_FAILED

            print(f"error: a pipe to another process broke ({e}); run the command again",
                  file=sys.stderr)
            return EXIT_NODE_FAILED
        # the reader went away (``| head``): nothing left to say to it
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so that the exit's flush does not fail again
        return 141


def _stdout_gone() -> bool:
    """Whether nobody reads standard output any more (a pipe whose reader closed)."""
    import select

    try:
        poll = select.poll()
        poll.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & select.POLLERR for _, ev in poll.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll, or stdout is not a file
        return False
