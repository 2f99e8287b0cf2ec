"""``ilfas-cosim cases from-ais``: a case file from AIS position reports."""

from __future__ import annotations

import argparse
import os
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
    from ..cases.ais import _time_of

    if not text:
        return None
    start, _, end = text.partition("/")
    t0, t1 = _time_of(start), _time_of(end)
    if t0 is None or t1 is None or not t1 > t0:
        raise CosimError(f"--window {text}: give START/END as ISO 8601 times or Unix seconds, "
                         "END after START, e.g. 2024-05-01T08:00Z/2024-05-01T09:00Z")
    return t0, t1


def _from_ais(args: argparse.Namespace) -> int:
    from ..cases.ais import read_ais, tracks, write_case
    from ..cases.model import load_case_file
    from ..cosim.world import load_harbour

    harbour = load_harbour(args.map)
    window = _window(args.window)
    if args.own is None and args.own_start is None:
        raise CosimError("name the autonomous ship: --own MMSI (a ship of the AIS data) or "
                         "--own-start N,E,HEADING with --own-goal N,E")
    if args.own_start is not None and args.own_goal is None:
        raise CosimError("--own-start needs --own-goal N,E")
    if args.resample <= 0:
        raise CosimError(f"--resample must be > 0 s, got {args.resample:g}")
    reports, static, skipped = read_ais([Path(p) for p in args.files])
    found = tracks(reports, harbour, skipped, window, gap=args.gap)
    for line in skipped.lines():
        print(line)
    print(f"{len(reports)} position reports, {len(found)} ship track(s) on {harbour.name}")
    if args.own is not None:
        own = next((t for t in found if t.mmsi == args.own), None)
        if own is None:
            raise CosimError(f"--own {args.own}: no track of that MMSI on the map (ships: "
                             f"{', '.join(str(t.mmsi) for t in found) or 'none'})")
        others = [t for t in found if t.mmsi != args.own]
    else:
        own = (_floats(args.own_start, 3, "--own-start"), _floats(args.own_goal, 2,
                                                                    "--own-goal"))
        others = found
    out = Path(args.out)
    map_ref = os.path.relpath(Path(args.map).resolve(), out.resolve().parent)
    text = write_case(out.stem, map_ref, others, static, own, skipped, args.resample,
                      ", ".join(Path(p).name for p in args.files))
    tmp = out.with_name(f".{out.stem}-writing.toml")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text)
        load_case_file(tmp, harbour)  # a case every command can sail, or one line now
        os.replace(tmp, out)
    except OSError as e:
        raise CosimError(f"--out {out}: cannot write there ({e.strerror})") from None
    finally:
        if tmp.exists():
            tmp.unlink()
    print(f"case: {out} ({len(others)} neighbour(s)); sail it with 'ilfas-cosim run --case "
          f"{out}'")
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
