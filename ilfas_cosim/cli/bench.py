"""``bench``: the benchmarks, side by side in one run."""

from __future__ import annotations

import argparse

from ..errors import CosimError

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


def add_bench_parser(sub: argparse._SubParsersAction) -> None:
    bench = sub.add_parser("bench", help="benchmarks, side by side in one run")
    bench.add_argument("what", nargs="*",
                       help="which benchmarks: fmus, decision, bus, training, suites, ais "
                       "(default: all)")
    bench.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    bench.set_defaults(func=_bench)
