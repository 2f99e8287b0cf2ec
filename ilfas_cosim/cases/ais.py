"""Traffic from AIS: position reports decoded, cleaned into tracks and written as a case.

Input is what maritime researchers have on disk:

- **NMEA 0183** ``!AIVDM`` / ``!AIVDO`` sentences, decoded with ``pyais`` (multi-sentence
  messages assembled). A sentence's time is its tag block's ``c:`` (Unix seconds, as
  receivers and AIS services write it: ``\\c:1700000000*5C\\!AIVDM,...``), or a Unix or ISO
  8601 time before the sentence on its line. Position reports are types 1-3 (class A), 18
  and 19 (class B); ship type and length come from types 5, 19 and 24.
- **CSV** as national AIS services export it, one report per row, with a header naming
  ``MMSI``, a time (``time``, ``BaseDateTime``, ``timestamp``: ISO 8601 or Unix seconds),
  ``lat``/``LAT``, ``lon``/``LON``, ``SOG`` [kn], ``COG`` [deg], optional ``heading``,
  ``ship type`` / ``VesselType`` and ``length``.

Each ship's reports become a track (:func:`tracks`): sorted by time, duplicates dropped,
a report that would need more than ``MAX_JUMP_SPEED`` to reach from the one before dropped
as an outlier, and the track cut at the first gap longer than ``gap``. Positions go into the
map's local frame (the inverse of :meth:`.Harbour.to_wgs84`). :func:`write_case` makes one
case ship per track that follows it: waypoints every ``resample`` seconds with the speed
sailed between them, starting when the ship first reported.

Whatever is skipped is counted by reason (:class:`Skipped`), never silently.
"""

from __future__ import annotations

import csv
import math
import re
from collections import Counter
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..cosim.world import EARTH_RADIUS, Harbour
from ..errors import ConfigError

KNOT = 1852.0 / 3600.0  # m/s
POSITION_TYPES = {1, 2, 3, 18, 19}
STATIC_TYPES = {5, 19, 24}
MAX_JUMP_SPEED = 25.0  # m/s: a report farther than this from the one before is an outlier
_TAG = re.compile(r"^\\(?P<body>[^\\]*)\*(?P<cs>[0-9A-Fa-f]{2})\\")
_PREFIX_TIME = re.compile(r"^(?P<time>[0-9T:\-+.Z ]+?)[ ,;\t]+(?=[!$])")


@dataclass
class Report:
    """One position report, in SI: time [s, Unix], lat/lon [deg], sog [m/s], cog [rad]."""

    mmsi: int
    time: float
    lat: float
    lon: float
    sog: float
    cog: float


@dataclass
class Static:
    ship_type: int | None = None
    length: float | None = None


@dataclass
class Skipped:
    """What the reader left out, by reason: each reason is one line of the report."""

    counts: Counter = field(default_factory=Counter)

    def add(self, why: str, n: int = 1) -> None:
        self.counts[why] += n

    def lines(self) -> list[str]:
        return [f"skipped {n} {why}" for why, n in sorted(self.counts.items()) if n]


def _time_of(text: str) -> float | None:
    text = text.strip()
    try:
        return float(text)
    except ValueError:
        pass
    try:
        t = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        return None
    if t.tzinfo is None:
        t = t.replace(tzinfo=timezone.utc)
    return t.timestamp()


def _checksum(body: str) -> str:
    x = 0
    for ch in body:
        x ^= ord(ch)
    return f"{x:02X}"


def read_nmea(path: Path, reports: list[Report], static: dict[int, Static],
              skipped: Skipped) -> None:
    """Decode ``path``'s AIVDM/AIVDO sentences into ``reports`` and ``static``."""
    from pyais import NMEAMessage
    from pyais.exceptions import AISBaseException

    fragments: dict[tuple, list] = {}
    for raw in path.read_text(errors="replace").splitlines():
        line = raw.strip()
        if not line:
            continue
        t = None
        m = _TAG.match(line)
        if m:
            if _checksum(m["body"]).upper() != m["cs"].upper():
                skipped.add("sentences with a wrong tag-block checksum")
                continue
            fields_ = dict(kv.split(":", 1) for kv in m["body"].split(",") if ":" in kv)
            t = _time_of(fields_.get("c", "")) if "c" in fields_ else None
            line = line[m.end():]
        else:
            p = _PREFIX_TIME.match(line)
            if p:
                t = _time_of(p["time"])
                line = line[p.end():]
        if not line.startswith(("!AIVDM", "!AIVDO")):
            skipped.add("lines that are not AIVDM/AIVDO sentences")
            continue
        try:
            msg = NMEAMessage(line.encode())
        except (AISBaseException, ValueError, IndexError):
            skipped.add("truncated or malformed sentences")
            continue
        if not msg.is_valid:
            skipped.add("sentences with a wrong checksum")
            continue
        if msg.frag_cnt > 1:
            key = (msg.seq_id, msg.channel)
            parts = fragments.setdefault(key, [])
            parts.append((msg, t))
            if len(parts) < msg.frag_cnt:
                continue
            del fragments[key]
            try:
                msg = NMEAMessage.assemble_from_iterable([p for p, _ in parts])
            except (AISBaseException, ValueError):
                skipped.add("multi-sentence messages that do not assemble")
                continue
            t = next((ti for _, ti in parts if ti is not None), t)
        try:
            data = msg.decode().asdict()
        except (AISBaseException, ValueError, KeyError, IndexError):
            skipped.add("sentences whose payload does not decode")
            continue
        _take(data, t, reports, static, skipped)
    if fragments:
        skipped.add("multi-sentence messages missing a part", len(fragments))


def _take(d: dict, t: float | None, reports: list[Report], static: dict[int, Static],
          skipped: Skipped) -> None:
    kind, mmsi = d.get("msg_type"), d.get("mmsi")
    if kind in STATIC_TYPES:
        s = static.setdefault(int(mmsi), Static())
        if d.get("ship_type") is not None:
            s.ship_type = int(d["ship_type"])
        bow, stern = d.get("to_bow"), d.get("to_stern")
        if bow is not None and stern is not None and bow + stern > 0:
            s.length = float(bow + stern)
    if kind not in POSITION_TYPES:
        if kind not in STATIC_TYPES:
            skipped.add(f"messages of type {kind} (neither position nor ship data)")
        return
    if t is None:
        skipped.add("position reports without a time (no tag block c: or time before them)")
        return
    lat, lon = d.get("lat"), d.get("lon")
    sog, cog = d.get("speed"), d.get("course")
    if lat is None or lon is None or abs(lat) > 90 or abs(lon) > 180:
        skipped.add("position reports without a position")
        return
    if sog is None or sog >= 102.3 or cog is None or cog >= 360:
        skipped.add("position reports without speed or course over ground")
        return
    reports.append(Report(int(mmsi), t, float(lat), float(lon), float(sog) * KNOT,
                          math.radians(float(cog))))


_CSV = {"mmsi": ("mmsi",), "time": ("time", "basedatetime", "timestamp", "datetime"),
        "lat": ("lat", "latitude"), "lon": ("lon", "longitude"), "sog": ("sog",),
        "cog": ("cog",), "type": ("ship type", "shiptype", "vesseltype", "ship_type"),
        "length": ("length",)}


def read_csv(path: Path, reports: list[Report], static: dict[int, Static],
             skipped: Skipped) -> None:
    with open(path, newline="", errors="replace") as fh:
        rows = csv.DictReader(fh)
        names = {(h or "").strip().lower(): h for h in rows.fieldnames or []}
        col = {k: next((names[a] for a in aliases if a in names), None)
               for k, aliases in _CSV.items()}
        missing = [k for k in ("mmsi", "time", "lat", "lon", "sog", "cog") if col[k] is None]
        if missing:
            raise ConfigError(f"{path}: the CSV has no column for {', '.join(missing)}; it "
                              "needs MMSI, a time, lat, lon, SOG and COG (docs/cases.md)")
        for row in rows:
            try:
                mmsi = int(row[col["mmsi"]])
                t = _time_of(row[col["time"]])
                lat, lon = float(row[col["lat"]]), float(row[col["lon"]])
                sog, cog = float(row[col["sog"]]), float(row[col["cog"]])
            except (TypeError, ValueError):
                skipped.add("CSV rows with a missing or unreadable value")
                continue
            if t is None or abs(lat) > 90 or abs(lon) > 180 or not 0 <= cog < 360 \
                    or not 0 <= sog < 102.3:
                skipped.add("CSV rows out of range (time, position, SOG or COG)")
                continue
            s = static.setdefault(mmsi, Static())
            for key, attr in (("type", "ship_type"), ("length", "length")):
                if col[key] and (row.get(col[key]) or "").strip():
                    try:
                        setattr(s, attr, type(getattr(s, attr) or 0)(float(row[col[key]]))
                                if attr == "length" else int(float(row[col[key]])))
                    except ValueError:
                        pass
            reports.append(Report(mmsi, t, lat, lon, sog * KNOT, math.radians(cog)))


def read_ais(paths: list[Path]) -> tuple[list[Report], dict[int, Static], Skipped]:
    """Every position report and ship datum of ``paths`` (NMEA or CSV, by content)."""
    reports: list[Report] = []
    static: dict[int, Static] = {}
    skipped = Skipped()
    for path in paths:
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"AIS file {path} does not exist")
        head = path.read_text(errors="replace")[:4096]
        if not head.strip():
            raise ConfigError(f"AIS file {path} is empty; give NMEA sentences or a CSV export")
        if "AIVD" in head:
            read_nmea(path, reports, static, skipped)
        else:
            read_csv(path, reports, static, skipped)
    return reports, static, skipped


@dataclass
class Track:
    """One ship's cleaned reports in the map's frame."""

    mmsi: int
    time: np.ndarray  # (T,) s, Unix
    pos: np.ndarray  # (T, 2) north, east [m]
    sog: np.ndarray  # (T,) m/s
    cog: np.ndarray  # (T,) rad


def to_local(harbour: Harbour, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """(…, 2) north, east [m] of WGS84 positions (the inverse of ``to_wgs84``)."""
    lat0 = math.radians(harbour.origin_lat)
    n = np.radians(np.asarray(lat) - harbour.origin_lat) * EARTH_RADIUS
    e = np.radians(np.asarray(lon) - harbour.origin_lon) * EARTH_RADIUS * math.cos(lat0)
    return np.stack([n, e], -1)


def tracks(reports: list[Report], harbour: Harbour, skipped: Skipped,
           window: tuple[float, float] | None = None, gap: float = 600.0) -> list[Track]:
    """Per ship: reports in ``window``, sorted, cleaned and in the map's frame; ships with
    fewer than two reports on the map left out."""
    by_ship: dict[int, list[Report]] = {}
    for r in reports:
        if window is None or window[0] <= r.time <= window[1]:
            by_ship.setdefault(r.mmsi, []).append(r)
        else:
            skipped.add("position reports outside --window")
    out = []
    for mmsi, rs in sorted(by_ship.items()):
        rs.sort(key=lambda r: r.time)
        t = np.array([r.time for r in rs])
        pos = to_local(harbour, np.array([r.lat for r in rs]), np.array([r.lon for r in rs]))
        sog = np.array([r.sog for r in rs])
        cog = np.array([r.cog for r in rs])
        keep = np.ones(len(rs), bool)
        keep[1:] = np.diff(t) > 0  # duplicates: the same ship at the same time
        skipped.add("duplicate reports", int((~keep).sum()))
        t, pos, sog, cog = t[keep], pos[keep], sog[keep], cog[keep]
        on = harbour.inside_bounds(pos[:, 0], pos[:, 1]) & \
            ~harbour.on_obstacle(pos[:, 0], pos[:, 1])
        skipped.add("reports off the map or on land", int((~on).sum()))
        t, pos, sog, cog = t[on], pos[on], sog[on], cog[on]
        if len(t) < 2:
            skipped.add("ships with fewer than two reports on the map")
            continue
        good = [0]
        for k in range(1, len(t)):
            last = good[-1]
            dt = t[k] - t[last]
            if dt > gap:
                skipped.add(f"reports after a gap longer than {gap:g} s", len(t) - k)
                break
            if np.hypot(*(pos[k] - pos[last])) > MAX_JUMP_SPEED * dt + 50.0:
                skipped.add("outlier reports (a jump no ship could sail)")
                continue
            good.append(k)
        if len(good) < 2:
            skipped.add("ships with fewer than two reports on the map")
            continue
        g = np.array(good)
        out.append(Track(mmsi, t[g], pos[g], sog[g], cog[g]))
    return out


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
    from ..fmi.presets import get_preset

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


TYPE_OF_PRESET = {"ferry": 60, "fishing_boat": 30, "tug": 52, "yacht": 36,
                  "angler_boat": 37, "speedboat": 40, "autonomous_ship": 70, "kvlcc2_l7": 80}


def from_local(harbour: Harbour, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """WGS84 lat, lon [deg] of map positions (north, east): ``to_wgs84``'s projection."""
    return harbour.lat_lon(pos[..., 0], pos[..., 1])


def encode_nmea(harbour: Harbour, ids: list[str], presets: list[str], lengths: list[float],
                times: np.ndarray, states: np.ndarray, epoch: float,
                every: float = 10.0) -> list[str]:
    """Simulated traffic as AIS: a type 5 (ship data) per ship, then type 1 position reports
    every ``every`` s, each with a tag block holding its time (``epoch`` + sim time).
    ``states`` (T, N, >=5): north, east, heading, u, v. MMSIs are 200000001, 200000002, ..."""
    from pyais import encode_dict

    lines = []
    for k, (sid, preset, length) in enumerate(zip(ids, presets, lengths)):
        for s in encode_dict({"type": 5, "mmsi": 200000001 + k, "shipname": sid[:20].upper(),
                              "ship_type": TYPE_OF_PRESET.get(preset, 0),
                              "to_bow": int(length // 2), "to_stern": int(length - length // 2),
                              "to_port": 2, "to_starboard": 2},
                             talker_id="AI", sentence_type="VDM", seq_id=k % 10):
            lines.append(_tagged(epoch, s))
    next_t = 0.0
    for t, row in zip(times, states):
        if t + 1e-9 < next_t:
            continue
        next_t = t + every
        lat, lon = from_local(harbour, row[:, :2])
        h, u, v = row[:, 2], row[:, 3], row[:, 4]
        vn, ve = u * np.cos(h) - v * np.sin(h), u * np.sin(h) + v * np.cos(h)
        for k in range(len(ids)):
            sog = float(np.hypot(vn[k], ve[k])) / KNOT
            cog = math.degrees(math.atan2(ve[k], vn[k])) % 360.0
            msg = encode_dict({"type": 1, "mmsi": 200000001 + k, "lat": float(lat[k]),
                               "lon": float(lon[k]), "speed": round(min(sog, 102.2), 1),
                               "course": round(cog, 1) % 360.0,
                               "heading": int(round(math.degrees(h[k]))) % 360,
                               "second": int(t) % 60}, talker_id="AI", sentence_type="VDM")
            lines += [_tagged(epoch + float(t), s) for s in msg]
    return lines


def _tagged(time: float, sentence: str) -> str:
    body = f"c:{int(round(time))}"
    return f"\\{body}*{_checksum(body)}\\{sentence}"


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

    from .model import load_case_file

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
