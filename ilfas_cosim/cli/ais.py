"""``ilfas-cosim cases from-ais``: a case file from AIS position reports."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import CosimError


def _floats(text: str, n: int, flag: str) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        values = ()
    if len(values) != n:
        raise CosimError(f"{flag} {text}: give {n} numbers separated by commas")
    return values


def _window(text: str | None) -> tuple[float, float] | None:
    from ..cases.ais import time_of

    if not text:
        return None
    start, _, end = text.partition("/")
    t0, t1 = time_of(start), time_of(end)
    if t0 is None or t1 is None or not t1 > t0:
        raise CosimError(f"--window {text}: give START/END as ISO 8601 times or Unix seconds, "
                         "END after START, e.g. 2024-05-01T08:00Z/2024-05-01T09:00Z")
    return t0, t1


def _from_ais(args: argparse.Namespace) -> int:
    from ..cases.ais import import_ais
    from ..cosim.world import load_harbour

    if args.own is None and args.own_start is None:
        raise CosimError("name the autonomous ship: --own MMSI (a ship of the AIS data) or "
                         "--own-start N,E,HEADING with --own-goal N,E")
    if args.own_start is not None and args.own_goal is None:
        raise CosimError("--own-start needs --own-goal N,E")
    if args.resample <= 0:
        raise CosimError(f"--resample must be > 0 s, got {args.resample:g}")
    own = args.own if args.own is not None else (
        _floats(args.own_start, 3, "--own-start"), _floats(args.own_goal, 2, "--own-goal"))
    result = import_ais([Path(p) for p in args.files], load_harbour(args.map), Path(args.map),
                        own, Path(args.out), _window(args.window), args.resample, args.gap)
    for line in result.skipped.lines():
        print(line)
    print(f"{result.reports} position reports, {result.tracks} ship track(s) on "
          f"{result.harbour}")
    print(f"case: {args.out} ({result.neighbours} neighbour(s)); sail it with 'ilfas-cosim "
          f"run --case {args.out}'")
    return 0


def add_from_ais_parser(csub: argparse._SubParsersAction) -> None:
    p = csub.add_parser("from-ais", help="write a case whose neighbours sail AIS tracks "
                                         "(NMEA !AIVDM sentences or CSV exports)")
    p.add_argument("files", nargs="+", help="AIS files: NMEA 0183 (tag-block times) or CSV")
    p.add_argument("--map", required=True, help="the map (GeoJSON) the tracks lie on")
    p.add_argument("--window", help="START/END: only reports in this time span")
    p.add_argument("--own", type=int, metavar="MMSI",
                   help="the ship of the data that becomes the autonomous ship")
    p.add_argument("--own-start", metavar="N,E,HEADING", help="or the autonomous ship's start")
    p.add_argument("--own-goal", metavar="N,E", help="... and goal")
    p.add_argument("--resample", type=float, default=30.0,
                   help="seconds between a neighbour's waypoints (default 30)")
    p.add_argument("--gap", type=float, default=600.0,
                   help="a track ends at its first gap longer than this [s] (default 600)")
    p.add_argument("--out", required=True, help="the case file to write (.toml)")
    p.set_defaults(func=_from_ais)
