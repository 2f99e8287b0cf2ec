"""``cases list | show | validate | from-ais``: the case library, curricula and suites."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import CosimError
from .ais import add_from_ais_parser
from .common import EXIT_BAD_INPUT


def _harbour():
    from ..config import load_config
    from ..cosim.world import load_harbour

    return load_harbour(load_config().world.map)


def _cases_list(args: argparse.Namespace) -> int:
    from ..cases.curriculum import list_curricula, load_curriculum
    from ..cases.files import case_name, list_case_files, load_case_file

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
    from ..cases.files import find_case_file, load_case_file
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
    from ..cases.files import find_case_file, is_case_file, list_case_files, load_case_file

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


def add_cases_parser(sub: argparse._SubParsersAction) -> None:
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
