"""AIS position reports and ship data read from NMEA 0183 sentences (``pyais``) or a CSV
export, in SI units, with what was skipped counted by reason."""

from __future__ import annotations

import csv
import math
import re
from collections import Counter
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from ...errors import ConfigError

KNOT = 1852.0 / 3600.0  # m/s
POSITION_TYPES = {1, 2, 3, 18, 19}
STATIC_TYPES = {5, 19, 24}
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


def time_of(text: str) -> float | None:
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


def checksum(body: str) -> str:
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
            if checksum(m["body"]).upper() != m["cs"].upper():
                skipped.add("sentences with a wrong tag-block checksum")
                continue
            fields_ = dict(kv.split(":", 1) for kv in m["body"].split(",") if ":" in kv)
            t = time_of(fields_.get("c", "")) if "c" in fields_ else None
            line = line[m.end():]
        else:
            p = _PREFIX_TIME.match(line)
            if p:
                t = time_of(p["time"])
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
                t = time_of(row[col["time"]])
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
