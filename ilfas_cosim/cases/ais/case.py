"""Tracks written as a case file: one neighbour per track following it by waypoints and
speeds, a vessel preset per AIS ship type; ``import_ais`` end to end."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...cosim.world import Harbour
from ...errors import ConfigError
from .reports import Skipped, Static, read_ais
from .tracks import Track, tracks

PRESET_OF_TYPE = [(range(30, 31), "fishing_boat"), (range(31, 33), "tug"),
                  (range(52, 53), "tug"), (range(36, 37), "yacht"),
                  (range(40, 50), "speedboat"), (range(60, 70), "ferry"),
                  (range(70, 90), "ferry")]


def preset_for(s: Static | None) -> str:
    """A vessel preset for an AIS ship type and length (the nearest the library has)."""
    s = s or Static()
    for codes, name in PRESET_OF_TYPE:
        if s.ship_type in codes:
            return name
    if s.ship_type == 37:  # pleasure craft
        return "yacht" if (s.length or 0) >= 10 else "speedboat"
    length = s.length or 0
    if length >= 40:
        return "ferry"
    if length >= 18:
        return "tug"
    return "yacht" if length >= 10 else "angler_boat"


def resample(track: Track, every: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times, positions and the speed sailed to each (the mean reported speed over ground
    on the way), every ``every`` s along the track (and its end)."""
    t0, t1 = track.time[0], track.time[-1]
    ts = np.append(np.arange(t0, t1, every), t1)
    pos = np.stack([np.interp(ts, track.time, track.pos[:, i]) for i in range(2)], -1)
    # the speed over ground reported on the way (a chord is shorter than the path in a turn)
    speed = np.array([np.interp(np.linspace(a, b, 8), track.time, track.sog).mean()
                      for a, b in zip(ts[:-1], ts[1:])])
    return ts, pos, np.concatenate([[speed[0] if len(speed) else 0.0], speed])


MIN_SPEED = 0.5  # m/s: the slowest Speed a case ship is given while under way
STATIONARY = 30.0  # m: a ship that moved less than this in all lay still (moored, anchored)
STOPPED_SOG = 0.3  # m/s: reports slower than this at a track's end: it lay still there


def _speed(v: float, vessel_max: float, skipped: Skipped) -> float:
    if v > vessel_max:
        skipped.add("speeds above their vessel preset's top speed (capped at it)")
    return round(min(max(v, MIN_SPEED), vessel_max), 2)


def _at(track: Track, t: float) -> Track:
    """``track`` from time ``t`` on (its position there interpolated)."""
    if t <= track.time[0]:
        return track
    k = int(np.searchsorted(track.time, t))
    p = np.array([np.interp(t, track.time, track.pos[:, i]) for i in range(2)])
    return Track(track.mmsi, np.concatenate([[t], track.time[k:]]),
                 np.vstack([p, track.pos[k:]]), np.concatenate([[track.sog[k - 1]],
                                                                track.sog[k:]]),
                 np.concatenate([[track.cog[k - 1]], track.cog[k:]]))


def write_case(name: str, map_ref: str, tracks_: list[Track], static: dict[int, Static],
               own: Track | tuple[tuple[float, float, float], tuple[float, float]],
               skipped: Skipped, resample_every: float = 30.0,
               source: str = "") -> str:
    """The TOML text of a case whose neighbours sail ``tracks_``; ``own`` is the own ship's
    track (its first report the start, its last the goal) or (start, goal)."""
    from ...fmi.presets import get_preset

    if isinstance(own, Track):
        t_ref = float(own.time[0])
        start = (*own.pos[0], math.degrees(own.cog[0]) % 360.0)
        goal = tuple(own.pos[-1])
        own_speed = float(own.sog[0])
    else:
        t_ref = min(float(tr.time[0]) for tr in tracks_) if tracks_ else 0.0
        start, goal = own
        own_speed = get_preset("autonomous_ship").service_speed
    own_vessel = get_preset("autonomous_ship")
    lines = [f"# Traffic from AIS ({source or 'ilfas-cosim cases from-ais'}): each neighbour "
             "follows its recorded track,",
             "# waypoints every "
             f"{resample_every:g} s with the speed it sailed to each. Written by "
             "'ilfas-cosim cases from-ais'.",
             f'name = "{name}"',
             f'description = "AIS traffic: {len(tracks_)} ship(s) from {source or "AIS"}"',
             f'map = "{map_ref}"', "",
             "[own]", 'preset = "autonomous_ship"',
             f"start = [{start[0]:.1f}, {start[1]:.1f}, {start[2]:.1f}]",
             f"speed = {_speed(own_speed, own_vessel.max_speed, skipped)}",
             f"goal = [{goal[0]:.1f}, {goal[1]:.1f}]"]
    index = 0
    for tr in tracks_:
        if tr.time[-1] <= t_ref:
            skipped.add("ships whose track ends before the own ship starts")
            continue
        tr = _at(tr, t_ref)
        preset = preset_for(static.get(tr.mmsi))
        vessel = get_preset(preset)
        index += 1
        moved = float(np.hypot(*(tr.pos - tr.pos[0]).T).max())
        heading = math.degrees(tr.cog[0]) % 360.0
        lines += ["", "[[cases]]", f"index = {index}", f'name = "ais_{tr.mmsi}"',
                  f'vessel = "{preset}"', "ships = 1",
                  f"start = [{tr.pos[0, 0]:.1f}, {tr.pos[0, 1]:.1f}, {heading:.1f}]",
                  f"start_time = {float(tr.time[0] - t_ref):.1f}"]
        if moved < STATIONARY:  # it lay still: it stays where it was
            duration = max(float(tr.time[-1] - tr.time[0]), 1.0)
            lines += [f"goal = [{tr.pos[0, 0]:.1f}, {tr.pos[0, 1]:.1f}]", "",
                      "[[cases.events]]", "index = 1", 'name = "lying"',
                      f"waypoint = [{tr.pos[0, 0]:.1f}, {tr.pos[0, 1]:.1f}]",
                      f'actions = [{{ action = "Stay", duration = {duration:.0f} }}]']
            continue
        still = np.flatnonzero(tr.sog >= STOPPED_SOG)  # where it last made way
        end = int(still[-1]) + 1 if len(still) else 1
        moving = Track(tr.mmsi, tr.time[:end + 1], tr.pos[:end + 1], tr.sog[:end + 1],
                       tr.cog[:end + 1]) if end + 1 < len(tr.time) else tr
        ts, pos, speed = resample(moving, resample_every)
        lines += [f"speed = {_speed(float(tr.sog[0]), vessel.max_speed, skipped)}",
                  f"goal = [{pos[-1, 0]:.1f}, {pos[-1, 1]:.1f}]"]
        for k in range(1, len(ts)):
            action = f'{{ action = "Speed", speed = ' \
                f"{_speed(float(speed[k]), vessel.max_speed, skipped)} }}"
            if k == len(ts) - 1 and moving is not tr:  # it stopped there and lay still
                action += f', {{ action = "Stay", duration = {tr.time[-1] - ts[k]:.0f} }}'
            lines += ["", "[[cases.events]]", f"index = {k}", f'name = "t{ts[k] - t_ref:.0f}"',
                      f"waypoint = [{pos[k, 0]:.1f}, {pos[k, 1]:.1f}]",
                      f"actions = [{action}]"]
    if index == 0:
        raise ConfigError("no neighbour track is left to write a case with (see the skipped "
                          "counts); widen --window or give more AIS data")
    return "\n".join(lines) + "\n"


@dataclass
class Imported:
    """What :func:`import_ais` read and wrote."""

    reports: int
    tracks: int
    neighbours: int
    harbour: str
    skipped: Skipped


def import_ais(files: list[Path], harbour: Harbour, map_path: Path,
               own: int | tuple[tuple[float, float, float], tuple[float, float]], out: Path,
               window: tuple[float, float] | None = None, resample_every: float = 30.0,
               gap: float = 600.0) -> Imported:
    """``cases from-ais``: read ``files``, make the tracks, write the case to ``out`` (the
    own ship a track's MMSI, or (start, goal)); the case is loaded and checked before it
    is kept, so a file that stays is one every command can sail."""
    import os

    from ..files import load_case_file

    reports, static, skipped = read_ais(files)
    found = tracks(reports, harbour, skipped, window, gap=gap)
    if isinstance(own, int):
        mine = next((t for t in found if t.mmsi == own), None)
        if mine is None:
            raise ConfigError(f"--own {own}: no track of that MMSI on the map (ships: "
                              f"{', '.join(str(t.mmsi) for t in found) or 'none'})")
        others = [t for t in found if t.mmsi != own]
    else:
        mine, others = own, found
    map_ref = os.path.relpath(Path(map_path).resolve(), Path(out).resolve().parent)
    text = write_case(Path(out).stem, map_ref, others, static, mine, skipped, resample_every,
                      ", ".join(Path(p).name for p in files))
    tmp = Path(out).with_name(f".{Path(out).stem}-writing.toml")
    try:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text)
        load_case_file(tmp, harbour)  # a case every command can sail, or one line now
        os.replace(tmp, out)
    except OSError as e:
        raise ConfigError(f"--out {out}: cannot write there ({e.strerror})") from None
    finally:
        if tmp.exists():
            tmp.unlink()
    return Imported(len(reports), len(found), len(others), harbour.name, skipped)
