"""``run`` and the node commands (``sim``, ``orchestrator``, ``policy``) it starts on the bus."""

from __future__ import annotations

import argparse
import signal
from collections.abc import Callable

from ..errors import CosimError
from ..stopping import StopSignals, follow_parent
from .common import CONTROL_HELP, POLICY_HELP, check_at_least, check_control, load_config_of


def _episodes_config(args: argparse.Namespace):
    """The config, once ``--case``, ``--policy`` and ``--episodes`` are known to be good."""
    from ..launcher import check_case
    from ..policies import check_policy

    config = load_config_of(args)
    check_case(args.case)
    check_policy(args.policy, config)
    check_at_least(("--episodes", args.episodes, 1))
    _check_parallel(args)
    return config


MAX_PARALLEL = 256  # episodes in flight: each holds its own execution of the case


def _check_parallel(args: argparse.Namespace) -> None:
    """``--parallel`` of ``run`` and ``sim``: 1 to :data:`MAX_PARALLEL`, and 1 with ``--live``."""
    check_at_least(("--parallel", args.parallel, 1))
    if args.parallel > MAX_PARALLEL:
        raise CosimError(f"--parallel {args.parallel}: at most {MAX_PARALLEL} episodes in "
                         "flight (each holds an execution of the case); use fewer")
    if args.parallel > 1 and args.live:
        raise CosimError("--live serves one episode at a time: drop --parallel, or --live")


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
                       record=not args.no_record, control=args.control, live=live,
                       parallel=args.parallel)
    return status


def _sim(args: argparse.Namespace) -> int:
    from ..bus.simulator import run_sim

    # the episode's recording is closed on the way out; SIGINT too, as the sim may have been
    # started with it ignored (``&`` in a non-interactive shell), which Python then leaves
    StopSignals(signal.SIGINT, signal.SIGTERM)
    follow_parent()
    config = load_config_of(args)
    _check_parallel(args)
    live = None
    if args.live:
        from ..recording.live import parse_endpoint

        live = parse_endpoint(args.live)
    return run_sim(config, args.case, args.run_id, args.episodes, args.seed,
                   args.listen or config.bus.listen, args.connect or config.bus.connect,
                   record=not args.no_record, timeout=args.timeout, control=args.control,
                   live=live, parallel=args.parallel)


def _orchestrator(args: argparse.Namespace) -> int:
    from ..bus.followers import OrchestratorNode

    follow_parent()
    config = load_config_of(args)
    return OrchestratorNode(config, args.run_id, args.listen or [],
                            args.connect or config.bus.connect).serve()


def _policy(args: argparse.Namespace) -> int:
    from ..bus.followers import PolicyNode

    follow_parent()
    config = load_config_of(args)
    return PolicyNode(config, args.run_id, args.name, args.policy, args.listen or [],
                      args.connect or config.bus.connect).serve()


def add_run_parser(sub: argparse._SubParsersAction) -> None:
    run = sub.add_parser("run", help="run a case: simulator, orchestrator and policies as "
                                     "separate processes on the zenoh bus, every episode "
                                     "recorded to MCAP")
    run.add_argument("--case", required=True, help="case name (cases/NAME.toml) or path")
    run.add_argument("--episodes", type=int, default=1, help="episodes to sail, one MCAP "
                                                             "file each (default 1)")
    run.add_argument("--seed", type=int, default=0, help="seed of the first episode; the "
                                                         "next ones count up from it")
    run.add_argument("--parallel", type=int, default=1, metavar="N",
                     help="episodes in flight at once on the simulator (default 1): it steps "
                          "one while the nodes think about another; same recordings")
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
    sim.add_argument("--parallel", type=int, default=1, metavar="N",
                     help="episodes in flight at once (default 1)")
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
