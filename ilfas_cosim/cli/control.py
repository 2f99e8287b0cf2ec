"""``ilfas-cosim control train|retrain|eval``: the Control layer's room of the command line.

``train`` learns Control online, teacher-student, in the simulator. ``retrain`` learns it
offline from MCAP recordings (TD3+BC). ``eval`` flies Control layers side by side in a
plug-in of your choice.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import CosimError
from .common import POLICY_HELP, check_at_least, check_writable, load_config_of

if TYPE_CHECKING:
    from ..rl.transitions import ControlDataset


def _bar(total: int, unit: str, quiet: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, file=sys.stderr,
                disable=True if quiet else None)  # None: off when stderr is no terminal


def _control_train(args: argparse.Namespace) -> int:
    from ..fmi.presets import get_preset
    from ..models import checkpoint
    from ..rl.control_task import ControlTaskConfig, compare, comparison_table, train_control

    config = load_config_of(args)
    get_preset(args.vessel)  # one clear line for an unknown preset
    check_at_least(("--steps", args.steps, 1))
    out = check_writable(Path(args.out), "--out")
    bar = _bar(args.steps, "step", args.quiet)
    net, rows = train_control(config, args.steps, args.seed, args.vessel,
                              log=lambda r: (bar.update(r["steps"] - bar.n),
                                             bar.set_postfix_str(f"reward {r['reward']:.2f}")))
    bar.close()
    checkpoint.save(out / "control.pt", {"model": net.state_dict(), "hidden": net.hidden,
                                         "vessel": args.vessel, "steps": args.steps,
                                         "seed": args.seed, "control_period":
                                         ControlTaskConfig().control_period},
                    checkpoint.CONTROL_FORMAT)
    table = compare(config, args.vessel, net, list(range(9000, 9000 + args.eval_seeds)))
    print(f"Control for {args.vessel}, {args.steps:,} steps; a 30 degree heading step, "
          f"{args.eval_seeds} seeds, environment {config.environment.fmu.name}:")
    print(comparison_table(table))
    (out / "control.json").write_text(json.dumps({"tracking": table, "train": rows},
                                                 indent=1))
    print(f"weights: {out / 'control.pt'}")
    return 0


def _out_path(out: str) -> Path:
    """``--out``: a .pt file, or a folder that gets control.pt."""
    p = Path(out)
    return p if p.suffix == ".pt" else p / "control.pt"


def _control_retrain(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from ..models import checkpoint

    check_at_least(("--steps", args.steps, 1), ("--limit", args.limit, 1),
                   ("--model-steps", args.model_steps, 1), ("--horizon", args.horizon, 1))
    if not 0.0 <= args.validation < 1.0:
        raise CosimError(f"--validation must be in [0, 1), got {args.validation}")
    if not 0.0 <= args.relabel <= 1.0:
        raise CosimError(f"--relabel must be in [0, 1], got {args.relabel}")
    check_writable(_out_path(args.out).parent, "--out")  # before hours of training
    data, provenance = _read_dataset(args)
    steps = args.steps or METHODS[args.method]
    t0 = time.perf_counter()
    net, rows, cfg, figures = _fit(args, data, steps)
    figures["wall_time_s"] = round(time.perf_counter() - t0, 1)
    out = _out_path(args.out)
    method = f"offline {METHOD_NAMES[args.method]}"
    checkpoint.save(out, {"model": net.state_dict(), "hidden": net.hidden, "squash": True,
                          "control_period": data.step_period, "method": method,
                          "settings": asdict(cfg), "figures": figures,
                          "provenance": provenance}, checkpoint.CONTROL_FORMAT)
    record = {"command": "ilfas-cosim control retrain " + " ".join(args.logs)
              + f" --out {args.out} --method {args.method} --steps {steps} --seed {args.seed}",
              "method": method, "settings": asdict(cfg), "figures": figures,
              "provenance": provenance, "train": rows}
    out.with_suffix(".json").write_text(json.dumps(record, indent=1))
    print(_held_out(rows[-1], figures))
    print(f"weights: {out} (acts every {data.step_period:g} s); record: "
          f"{out.with_suffix('.json')}")
    print(f"next: ilfas-cosim control eval --control {out} --environment tide")
    return 0


def _read_dataset(args: argparse.Namespace) -> tuple[ControlDataset, dict]:
    """The recordings ``args.logs`` names, streamed into Control's dataset, with a bar and
    one warning line per file that cannot be used; the dataset and its provenance."""
    from ..rl.transitions import find_recordings, load_dataset

    paths, missing = find_recordings(args.logs)
    for line in missing:
        print(f"warning: {line}", file=sys.stderr)
    if not paths:
        raise CosimError(f"no recordings found in {' '.join(args.logs)}; record episodes "
                         "with 'ilfas-cosim run --case NAME' (they go to recordings/)")
    bar = _bar(len(paths), "file", args.quiet)

    def heard(line: str) -> None:
        bar.update(1)
        if line.startswith("skipped"):
            bar.write(f"warning: {line}", file=sys.stderr)

    data = load_dataset(paths, limit=args.limit, seed=args.seed, report=heard)
    bar.close()
    used, provenance = data.used, data.provenance()
    print(f"dataset: {len(data):,} transitions of {len(used)} episode(s) (of {len(paths)} "
          f"file(s); {len(paths) - len(used)} skipped), every {data.step_period:g} s, "
          f"{len(data.vessels)} vessel(s), plug-ins {', '.join(provenance['environments'])}")
    if data.seen > len(data):
        print(f"  {data.seen:,} transitions read, a uniform sample of {len(data):,} kept "
              "(--limit)")
    return data, provenance


def _fit(args: argparse.Namespace, data: ControlDataset, steps: int) -> tuple:
    """Control trained on ``data`` by ``args.method`` for ``steps`` updates, with a bar:
    (net, one stats row per evaluation, the method's settings, its figures)."""
    from ..rl.model_based import ModelBasedConfig, train_model_based
    from ..rl.td3bc import TD3BCConfig, train_td3bc

    bar = _bar(steps, "update", args.quiet)
    if args.method == "model":
        cfg = ModelBasedConfig(steps=steps, seed=args.seed, validation=args.validation,
                               eval_every=max(1, min(250, steps // 10)),
                               **{k: v for k, v in (("model_steps", args.model_steps),
                                                    ("horizon", args.horizon)) if v})

        def log(row: dict) -> None:
            if "model_steps" in row:
                bar.set_postfix_str(f"hull model {row['model_steps']}/{cfg.model_steps}, "
                                    f"loss {row['model_loss']:.3f}")
                return
            bar.update(row["steps"] - bar.n)
            val = row.get("val_cost")
            bar.set_postfix_str(f"cost {row['train_cost']:.3f}"
                                + (f", held-out {val:.3f}" if val is not None else ""))

        net, rows, figures = train_model_based(data, cfg, log=log)
    else:
        cfg = TD3BCConfig(steps=steps, seed=args.seed, validation=args.validation,
                          relabel=args.relabel, eval_every=max(1, min(1000, steps // 10)))

        def log(row: dict) -> None:
            bar.update(row["steps"] - bar.n)
            val = row.get("val_td_error")
            bar.set_postfix_str(f"TD {row['train_td_error']:.3f}"
                                + (f", held-out TD {val:.3f}" if val is not None else "")
                                + f", BC {row['train_bc_distance']:.3f}")

        net, rows = train_td3bc(data, cfg, log=log)
        figures = {}
    bar.close()
    return net, rows, cfg, figures


METHODS = {"model": 3000, "td3bc": 20_000}  # method -> default updates
METHOD_NAMES = {"model": "model-based", "td3bc": "TD3+BC"}


def _held_out(last: dict, figures: dict) -> str:
    """The closing figures of a retraining, on the held-out episodes."""
    if "val_cost" in last:
        return (f"held-out episodes: hull model one-step error {figures['model_val_error']:.3f} "
                f"(of the data's spread), Formula 5 cost in the model {last['val_cost']:.3f}"
                f" per step (ensemble spread {last['val_spread']:.3f})")
    if "val_td_error" in last:
        return (f"held-out episodes: TD error {last['val_td_error']:.4f}, distance to the "
                f"logged commands {last['val_bc_distance']:.4f}, critic's gain over them "
                f"{last['val_q_gain']:+.3f}")
    return "no held-out episodes (one episode, or --validation 0)"


def _environment_fmu(name: str) -> str:
    """``--environment``: a plug-in name (calm, wind, tide, waves) or an FMU path."""
    if "/" in name or name.endswith(".fmu"):
        return name
    return f"plugins/{name}.fmu"


def _control_eval(args: argparse.Namespace) -> int:
    from ..config import load_config
    from ..launcher import check_case
    from ..models import checkpoint
    from ..paths import project_root
    from ..policies import check_policy
    from ..rl.control import control_path, load_control
    from ..rl.control_eval import PID, Contender, evaluate_controls, table_markdown

    overrides = None
    if args.environment:
        overrides = {"environment": {"fmu": _environment_fmu(args.environment),
                                     "parameters": {}, "map": {}}}
    config = load_config(args.config, overrides)
    fmu = config.environment.fmu
    if args.environment and not (fmu.exists() or fmu.with_suffix("").is_dir()):
        known = sorted(p.name for p in (project_root() / "plugins").iterdir()
                       if (p / "model.toml").is_file())
        raise CosimError(f"--environment {args.environment}: no plug-in {fmu}; use one of "
                         f"{', '.join(known)} or the path of an environment FMU")
    check_at_least(("--seeds", args.seeds, 1), ("--episodes", args.episodes, 0))
    if args.episodes:
        check_case(args.case)
        check_policy(args.policy, config)
    contenders, notes = [], []
    logged_by: dict[str, Contender] = {}
    pid_logged = False
    for name in args.control:
        if name == "pid":  # the PID joins every comparison anyway
            continue
        path = str(control_path(name))
        data = checkpoint.load(path, fmt=checkpoint.CONTROL_FORMAT)
        contenders.append(Contender(f"{path} ({data.get('method', 'online PPO')})", path))
        prov = data.get("provenance") or {}
        for c in prov.get("controls", []):
            if c.get("kind") == "pid":
                pid_logged = True
                continue
            if not Path(c["path"]).is_file():
                notes.append(f"the logging Control {c['path']} is gone; left out")
                continue
            logged_by.setdefault(c["path"], Contender(f"{c['path']} (logging Control)",
                                                      c["path"]))
        if prov and any(Path(config.environment.fmu).name == e
                        for e in prov.get("environments", [])):
            notes.append(f"{path} was trained on logs in {config.environment.fmu.name}: this "
                         "is not an unseen plug-in")
    contenders += [c for c in logged_by.values()
                   if c.path not in {c.path for c in contenders}]
    contenders.append(Contender(f"{PID} (logging Control)" if pid_logged else PID))
    seeds = list(range(args.seed, args.seed + args.seeds))
    for c in contenders:  # every checkpoint fits this config, before minutes of flying
        if c.path is not None:
            load_control(c.path, config)
    bar = _bar(len(contenders), "controller", args.quiet)
    table = evaluate_controls(config, contenders, seeds, args.vessel, args.order_time,
                              args.case if args.episodes else None, args.policy, args.episodes,
                              progress=lambda name: bar.update(1))
    bar.close()
    for n in notes:
        print(f"note: {n}")
    print(f"Control layers in {config.environment.fmu.name}, {args.vessel}, seeds "
          f"{seeds[0]}-{seeds[-1]} ({args.order_time:g} s of orders each, then a 30 degree "
          "heading step)"
          + (f"; harbour: {args.episodes} episode(s) of {args.case} under {args.policy}"
             if args.episodes else "") + ":")
    print(table_markdown(table))
    if args.json:
        Path(args.json).write_text(json.dumps({"environment": config.environment.fmu.name,
                                               "seeds": seeds, "controls": table}, indent=1))
    return 0


def add_control_parser(sub: argparse._SubParsersAction) -> None:
    ctl = sub.add_parser("control", help="the Control layer: train, retrain offline, evaluate")
    rooms = ctl.add_subparsers(dest="control_command", required=True)
    ct = rooms.add_parser("train", help="teach-student Control training online (PPO on "
                                        "-|target - achieved|^2), then the comparison with "
                                        "the PID autopilot")
    ct.add_argument("--out", default="runs/control", help="folder for control.pt and its "
                                                          "record (default runs/control)")
    ct.add_argument("--steps", type=int, default=100_000, help="control periods to train")
    ct.add_argument("--vessel", default="autonomous_ship", help="vessel preset")
    ct.add_argument("--seed", type=int, default=0, help="training seed")
    ct.add_argument("--eval-seeds", type=int, default=5,
                    help="held-out seeds of the comparison with the PID (default 5)")
    ct.add_argument("--config", help="config file (its [environment] plug-in is used)")
    ct.add_argument("--quiet", action="store_true")
    ct.set_defaults(func=_control_train)

    rt = rooms.add_parser("retrain", help="retrain Control offline from MCAP recordings, "
                                          "on Formula 5's reward (through a hull model "
                                          "learnt from them, or TD3+BC)")
    rt.add_argument("logs", nargs="+", help="recordings: .mcap files, folders, globs")
    rt.add_argument("--out", default="runs/control_offline",
                    help="a folder (gets control.pt) or a .pt file")
    rt.add_argument("--method", choices=sorted(METHODS), default="model",
                    help="model (default): learn a hull model from the logs and optimise "
                         "Control through it; td3bc: TD3+BC on the logged steps")
    rt.add_argument("--steps", type=int, help="Control updates (default: model 3000, "
                                              "td3bc 20000)")
    rt.add_argument("--model-steps", type=int,
                    help="model: hull-model updates (default 6000)")
    rt.add_argument("--horizon", type=int,
                    help="model: recorded steps Control looks ahead in the model (default 40)")
    rt.add_argument("--seed", type=int, default=0)
    rt.add_argument("--limit", type=int, default=1_000_000,
                    help="most transitions kept in memory (a uniform sample beyond)")
    rt.add_argument("--validation", type=float, default=0.1,
                    help="share of episodes held out")
    rt.add_argument("--relabel", type=float, default=0.5,
                    help="td3bc: share of each minibatch with a relabelled target")
    rt.add_argument("--quiet", action="store_true")
    rt.set_defaults(func=_control_retrain)

    ce = rooms.add_parser("eval", help="Control layers side by side, closed loop: tracking, "
                                       "effort, harbour arrivals")
    ce.add_argument("--control", action="append", required=True,
                    help="learned (the shipped Control) or a Control checkpoint; repeat to "
                         "compare several. The Control that logged a retrained one's data "
                         "and the PID (pid) join in")
    ce.add_argument("--environment", help="plug-in to fly in: calm, wind, tide, waves or an "
                                          "FMU path (default: the config's)")
    ce.add_argument("--config", help="config file (default: the project's config.toml)")
    ce.add_argument("--seed", type=int, default=9000, help="first held-out seed")
    ce.add_argument("--seeds", type=int, default=10,
                    help="held-out seeds per controller, counted up from --seed (default 10)")
    ce.add_argument("--order-time", type=float, default=300.0,
                    help="s of the teacher's orders per seed")
    ce.add_argument("--vessel", default="autonomous_ship", help="vessel preset")
    ce.add_argument("--case", default="inward_2", help="harbour case for arrivals")
    ce.add_argument("--policy", default="learned", help=POLICY_HELP)
    ce.add_argument("--episodes", type=int, default=10,
                    help="harbour episodes per controller (0: none)")
    ce.add_argument("--json", help="also write the table to this JSON file")
    ce.add_argument("--quiet", action="store_true")
    ce.set_defaults(func=_control_eval)
