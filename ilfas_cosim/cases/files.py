"""Case files: finding them (``cases/`` and its folders) and reading them into the case
model (:mod:`.model`), every problem one :class:`~ilfas_cosim.errors.ConfigError` line that
names the file, the field and the fix."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..cosim.world import Harbour, load_harbour
from ..errors import ConfigError
from ..fmi.presets import Vessel, get_preset
from ..paths import project_root
from ..tomlcompat import read_toml, text_of, tomllib
from .actions import Action, Cycle
from .encounter import OwnRoute, read_target
from .model import MAX_SHIPS, RANDOM, Case, CaseFile, Event, Mission


# -- finding -----------------------------------------------------------------------------------
def cases_dir() -> Path:
    return project_root() / "cases"


def is_case_file(path: Path) -> bool:
    """Case files have [[cases]] or [own]; the other TOML files of cases/ are curricula or
    plain scenarios."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, RecursionError, tomllib.TOMLDecodeError):
        return path.parent.name != "curricula"
    return "own" in data or "cases" in data


# cases/ and its folders: benchmark (test) cases, training cases, validation cases
CASE_FOLDERS = ("", "imazu", "encounters", "training", "validation", "ais")


def list_case_files() -> list[Path]:
    """Every shipped case file: cases/*.toml, then those of the folders of
    :data:`CASE_FOLDERS`."""
    return [p for folder in CASE_FOLDERS
            for p in sorted((cases_dir() / folder).glob("*.toml")) if is_case_file(p)]


def case_name(path: Path) -> str:
    """A shipped case file's name as commands take it (``imazu/imazu_05``)."""
    try:
        return path.resolve().relative_to(cases_dir().resolve()).with_suffix("").as_posix()
    except ValueError:
        return path.stem


def find_case_file(name: str | Path) -> Path:
    p = Path(name)
    if p.suffix == ".toml":
        if p.is_file():
            return p
        raise ConfigError(f"case file {p} " + ("is not a file" if p.exists() else
                          "does not exist") + "; give a case file's path or a case name "
                          "(`ilfas-cosim cases list`)")
    candidate = cases_dir() / f"{name}.toml"
    if candidate.is_file():
        return candidate
    known = [case_name(f) for f in list_case_files()]
    raise ConfigError(f"no case named '{name}' (looked for {candidate}); known cases: "
                      f"{', '.join(known)}")


# -- loading -----------------------------------------------------------------------------------
class _Reader:
    """Typed field access with one-line errors naming file, field and fix."""

    def __init__(self, path: Path, harbour: Harbour) -> None:
        self.path, self.harbour = path, harbour

    def fail(self, where: str, msg: str) -> None:
        raise ConfigError(f"{self.path}: {where}: {msg}")

    def get(self, table: dict, key: str, where: str, kind: type | tuple[type, ...],
            default: Any = ..., check: str | None = None) -> Any:
        if key not in table:
            if default is ...:
                self.fail(f"{where}.{key}" if where else key,
                          f"missing field '{key}'" + (f" ({check})" if isinstance(check, str)
                                                     else ""))
            return default
        value = table[key]
        ok = isinstance(value, kind) and not (kind in (int, float, (int, float))
                                              and isinstance(value, bool))
        if not ok:
            names = {int: "an integer", str: "a string", (int, float): "a number",
                     list: "a list", dict: "a table", bool: "true or false"}
            self.fail(f"{where}.{key}" if where else key,
                      f"must be {names.get(kind, kind)}, got {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            self.fail(f"{where}.{key}", f"must be finite, got {value!r}")
        return value

    def point(self, value: Any, where: str, allow_random: bool = False) -> np.ndarray | str:
        """A map point name or [north, east], in open water inside the map."""
        if allow_random and value == RANDOM:
            return RANDOM
        if isinstance(value, str):
            if value not in self.harbour.points:
                self.fail(where, f"no destination or berth named '{value}' on the map; known: "
                                 f"{', '.join(sorted(self.harbour.points))}")
            p = self.harbour.points[value][1]
        elif (isinstance(value, list) and len(value) == 2
              and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)):
            p = np.array(value, float)
        else:
            self.fail(where, f"must be a map point name or [north, east], got {value!r}")
        self.water(p, where)
        return p

    def water(self, p: np.ndarray, where: str) -> None:
        n, e = np.array([p[0]]), np.array([p[1]])
        if not self.harbour.inside_bounds(n, e)[0]:
            self.fail(where, f"({p[0]:g}, {p[1]:g}) is outside the map {self.harbour.source}")
        if self.harbour.on_obstacle(n, e)[0]:
            self.fail(where, f"({p[0]:g}, {p[1]:g}) is on land or a structure; move it into "
                             "open water")

    def pose(self, value: Any, where: str,
             allow_random: bool = False) -> tuple[float, float, float] | str:
        if allow_random and value == RANDOM:
            return RANDOM
        if not (isinstance(value, list) and len(value) == 3
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)):
            self.fail(where, f"must be [north, east, heading_deg], got {value!r}")
        n, e, h = (float(x) for x in value)
        if not all(math.isfinite(x) for x in (n, e, h)):
            self.fail(where, f"must be finite numbers, got {value!r}")
        self.water(np.array([n, e]), where)
        return n, e, math.radians(h)

    def vessel(self, name: str, where: str) -> Vessel:
        try:
            return get_preset(name)
        except ConfigError as e:
            self.fail(where, str(e))


def _event(r: _Reader, row: Any, where: str, expected: int) -> Event:
    if not isinstance(row, dict):
        r.fail(where, "must be a table with index, name, waypoint, actions")
    index = r.get(row, "index", where, int)
    if index != expected:
        r.fail(f"{where}.index", f"events out of order: expected index {expected}, got "
                                 f"{index}; number the events 1, 2, 3 ... in sailing order")
    name = r.get(row, "name", where, str)
    waypoint = r.point(r.get(row, "waypoint", where, (str, list)), f"{where}.waypoint")
    actions = []
    for k, table in enumerate(r.get(row, "actions", where, list, [])):
        if not isinstance(table, dict):
            r.fail(f"{where}.actions[{k}]", f"must be a table like {{ action = \"Stay\", "
                                            f"duration = 60 }}, got {table!r}")
        try:
            actions.append(Action.from_table(table))
        except ValueError as e:
            r.fail(f"{where}.actions[{k}]", str(e))
    unknown = set(row) - {"index", "name", "waypoint", "actions"}
    if unknown:
        r.fail(where, f"unknown field(s) {', '.join(sorted(unknown))}; an event has index, "
                      "name, waypoint, actions")
    return Event(index, name, waypoint, tuple(actions))


_CASE_FIELDS = {"index", "name", "vessel", "ships", "start", "goal", "events", "speed",
                "start_time", "interval", "spacing", "area", "description", "keep_clear"}


def _case(r: _Reader, row: Any, where: str, expected: int) -> Case:
    if not isinstance(row, dict):
        r.fail(where, "must be a table")
    unknown = set(row) - _CASE_FIELDS
    if unknown:
        r.fail(where, f"unknown field(s) {', '.join(sorted(unknown))}; a case has "
                      f"{', '.join(sorted(_CASE_FIELDS))}")
    index = r.get(row, "index", where, int)
    if index != expected:
        r.fail(f"{where}.index", f"cases out of order: expected index {expected}, got {index}")
    name = r.get(row, "name", where, str)
    vessel_name = r.get(row, "vessel", where, str)
    vessel = r.vessel(vessel_name, f"{where}.vessel")
    ships = r.get(row, "ships", where, int)
    if not 1 <= ships <= MAX_SHIPS:
        r.fail(f"{where}.ships", f"must be 1 to {MAX_SHIPS}, got {ships}")
    start = r.pose(r.get(row, "start", where, (str, list)), f"{where}.start", allow_random=True)
    goal = r.point(r.get(row, "goal", where, (str, list)), f"{where}.goal", allow_random=True)
    area = r.get(row, "area", where, str, None)
    if area is not None and area not in {a.name for a in r.harbour.areas}:
        r.fail(f"{where}.area", f"no area named '{area}' on the map")
    events = tuple(_event(r, ev, f"{where}.events[{k}]", k + 1)
                   for k, ev in enumerate(r.get(row, "events", where, list, [])))
    speed = r.get(row, "speed", where, (int, float), None)
    if speed is not None and not 0.0 <= speed <= vessel.max_speed:
        r.fail(f"{where}.speed", f"must be 0 to {vessel.max_speed:.2f} m/s (what a "
                                 f"{vessel_name} makes), got {speed:g}")
    case = Case(index, name, vessel, vessel_name, ships, start, goal, events,
                None if speed is None else float(speed),
                float(r.get(row, "start_time", where, (int, float), 0.0)),
                float(r.get(row, "interval", where, (int, float), 0.0)),
                float(r.get(row, "spacing", where, (int, float), 0.0)), area,
                r.get(row, "keep_clear", where, bool, False))
    if case.start_time < 0 or case.interval < 0 or case.spacing < 0:
        r.fail(where, "start_time, interval and spacing must be >= 0")
    for k, ev in enumerate(events):
        for a in ev.actions:
            if isinstance(a, Cycle) and a.within < a.min_within(vessel.length):
                r.fail(f"{where}.events[{k}].actions",
                       f"Cycle within {a.within:g} m is tighter than a {vessel_name} "
                       f"(L {vessel.length:g} m) can circle; use within >= "
                       f"{math.ceil(a.min_within(vessel.length))} m or a smaller vessel")
    if (isinstance(start, str) or isinstance(goal, str)) and events:
        r.fail(where, "a random-start or random-goal case has no events (it follows no rule)")
    if isinstance(start, tuple) and ships > 1 and case.spacing == 0 and case.interval == 0:
        r.fail(where, f"{ships} ships start at the same place: give spacing [m] (a column) "
                      "or interval [s] (one after another)")
    if isinstance(start, tuple) and ships > 1 and case.spacing > 0:
        n, e, h = start
        for j in range(1, ships):
            back = np.array([n - j * case.spacing * math.cos(h),
                             e - j * case.spacing * math.sin(h)])
            r.water(back, f"{where}.start (ship {j + 1} of the column)")
    if ships > 1 and events and events[-1].scripts:
        last = events[-1]
        r.fail(where, f"all {ships} ships would end their case holding the same spot (event "
                      f"'{last.name}' ends in {type(last.scripts[-1]).__name__}); give each "
                      "ship its own case, or end with a leg to sail on")
    return case


def load_case_file(name: str | Path, harbour: Harbour) -> CaseFile:
    """Read and check a case file against ``harbour``; every problem is one ConfigError line."""
    path = find_case_file(name)
    return parse_case_file(text_of(path, "case file"), path, harbour)


def parse_case_file(text: str, path: Path, harbour: Harbour) -> CaseFile:
    """A case file's ``text`` checked against ``harbour``; ``path`` names it in errors. The
    bus nodes parse the text the simulator sends, so a case file need not exist where they
    run."""
    data = read_toml(path, "case file", text)
    unknown = set(data) - {"name", "description", "neighbours", "own", "cases", "map",
                           "targets"}
    if unknown:
        raise ConfigError(f"{path}: top level: unknown field(s) {', '.join(sorted(unknown))}; "
                          "a case file has name, description, map, neighbours, [own], "
                          "[[cases]], [[targets]]")
    if "map" in data:
        harbour = case_map(data["map"], path)
    r = _Reader(path, harbour)
    own_row = r.get(data, "own", "", dict)
    preset = r.get(own_row, "preset", "own", str, "autonomous_ship")
    vessel = r.vessel(preset, "own.preset")
    unknown_own = set(own_row) - {"preset", "start", "goal", "speed", "alternatives"}
    if unknown_own:
        r.fail("own", f"unknown field(s) {', '.join(sorted(unknown_own))}; [own] has preset, "
                      "start, goal, speed and [[own.alternatives]]")
    alternatives = []
    for k, alt in enumerate(r.get(own_row, "alternatives", "own", list, [])):
        where = f"own.alternatives[{k}]"
        if not isinstance(alt, dict):
            r.fail(where, "must be a table with start, goal and optionally speed")
        alternatives.append((r.pose(r.get(alt, "start", where, list), f"{where}.start"),
                             r.point(r.get(alt, "goal", where, (str, list)), f"{where}.goal"),
                             float(r.get(alt, "speed", where, (int, float),
                                         vessel.service_speed))))
    own = Mission(preset, vessel, r.pose(r.get(own_row, "start", "own", list), "own.start"),
                  r.point(r.get(own_row, "goal", "own", (str, list)), "own.goal"),
                  float(r.get(own_row, "speed", "own", (int, float), vessel.service_speed)),
                  tuple(alternatives))
    for k, (_, _, speed) in enumerate(own.choices):
        if not 0.0 <= speed <= vessel.max_speed:
            r.fail("own.speed" if k == 0 else f"own.alternatives[{k - 1}].speed",
                   f"must be 0 to {vessel.max_speed:.2f} m/s (what a {preset} makes), got "
                   f"{speed:g}")
    cases = tuple(_case(r, row, f"cases[{k}]", k + 1)
                  for k, row in enumerate(r.get(data, "cases", "", list, [])))
    defined = sum(c.ships for c in cases)
    neighbours = r.get(data, "neighbours", "", int, defined)
    if not 0 <= neighbours <= defined:
        r.fail("neighbours", f"{neighbours} ships allocated but the cases define only "
                             f"{defined}; allocate at most {defined} or add ships to a case")
    missions = [OwnRoute(*choice) for choice in own.choices]
    targets = tuple(read_target(r, row, f"targets[{k}]", missions)
                    for k, row in enumerate(r.get(data, "targets", "", list, [])))
    names = [c.name for c in cases] + [t.name for t in targets]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        r.fail("targets", f"name(s) {', '.join(twice)} used twice; name every case and "
                          "target apart")
    return CaseFile(r.get(data, "name", "", str, path.stem),
                    r.get(data, "description", "", str, ""), own, cases, neighbours, path, text,
                    harbour, targets)


_MAPS: dict[tuple[Path, float], Harbour] = {}


def case_map(value: object, path: Path) -> Harbour:
    """The map a case file names (``map = "open_sea.geojson"``): a path relative to the case
    file's folder, else to ``cases/``; read once per process."""
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{path}: map: must be a map file name such as "
                          f"\"open_sea.geojson\", got {value!r}")
    candidates = [Path(value).expanduser()] if Path(value).is_absolute() else \
        [path.parent / value, cases_dir() / value]
    found = next((c for c in candidates if c.is_file()), None)
    if found is None:
        raise ConfigError(f"{path}: map: no map file {value} (looked in "
                          f"{', '.join(str(c.parent) for c in candidates)}); give a GeoJSON "
                          "map's path relative to the case file")
    key = (found.resolve(), found.stat().st_mtime)
    if key not in _MAPS:
        _MAPS[key] = load_harbour(found)
    return _MAPS[key]
