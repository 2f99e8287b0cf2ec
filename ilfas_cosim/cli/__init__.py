"""``ilfas-cosim`` command line.

One module per command (its room): the parser it adds and what it runs. Every command
prints one clear ``error:`` line and exits non-zero on bad input (``main`` turns the errors
into that line); a traceback means a bug in ilfas-cosim (``ILFAS_LOG=debug`` for details).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence

from ..errors import CosimError
from .bench import add_bench_parser
from .cases import add_cases_parser
from .common import EXIT_BAD_INPUT, check_at_least
from .control import add_control_parser
from .eval import add_eval_parser
from .experiment import add_experiment_parser
from .fmus import add_fmus_parser
from .replay import add_replay_parser
from .run import add_run_parser
from .sweep import add_sweep_parser
from .train import add_train_parser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ilfas-cosim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (add_fmus_parser, add_run_parser, add_train_parser, add_control_parser,
                add_eval_parser, add_replay_parser, add_cases_parser, add_experiment_parser,
                add_sweep_parser, add_bench_parser):
        add(sub)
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
