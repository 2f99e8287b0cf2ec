"""Each ship's reports cleaned into a track in the map's frame: sorted, duplicates and
outliers dropped, cut at the first long gap."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...cosim.world import EARTH_RADIUS, Harbour
from .reports import Report, Skipped

MAX_JUMP_SPEED = 25.0  # m/s: a report farther than this from the one before is an outlier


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


def from_local(harbour: Harbour, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """WGS84 lat, lon [deg] of map positions (north, east): ``to_wgs84``'s projection."""
    return harbour.lat_lon(pos[..., 0], pos[..., 1])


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
