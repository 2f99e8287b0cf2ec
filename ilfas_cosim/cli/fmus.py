"""``fmus build`` and ``fmus validate``: the FMUs from their C sources, and fmpy's checks."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import CosimError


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


def add_fmus_parser(sub: argparse._SubParsersAction) -> None:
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
