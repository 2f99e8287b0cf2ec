"""The harbour world: structures, lanes, zones and destinations from a GeoJSON map.

Maps are GeoJSON FeatureCollections in local metres (x = east, y = north) with a geographic
origin (``properties.origin_lat/lon``), so GIS tools and Foxglove can place them
(:meth:`Harbour.to_wgs84`). Internally everything is NED: ``(north, east)``.
Feature ``kind``s: land, breakwater, quay, pier, buoy (obstacles with ``height`` [m]),
channel_lane (with ``direction`` inbound/outbound and ``heading_deg``), anchorage,
recreation_zone, region (a named stretch of water), destination and berth (points), bounds
(the map edge).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from .geometry import locate_points

OBSTACLE_KINDS = ("land", "breakwater", "quay", "pier", "buoy")
EARTH_RADIUS = 6371008.8


@dataclass(frozen=True)
class Area:
    """A named polygon, vertices as an (n, 2) array of (north, east), closed implicitly."""

    name: str
    kind: str
    vertices: np.ndarray
    height: float = 0.0
    properties: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "edges", polygon_edges(self.vertices))

    def contains(self, north: np.ndarray, east: np.ndarray) -> np.ndarray:
        crossings = _crossings(np.asarray(north, float), np.asarray(east, float), self.edges)
        return np.count_nonzero(crossings, axis=-1) % 2 == 1


def polygon_edges(poly: np.ndarray) -> np.ndarray:
    """(n, 4) edges n0, e0, n1, e1 of a polygon given as (n, 2) vertices."""
    return np.hstack([poly, np.roll(poly, -1, axis=0)])


def _crossings(north: np.ndarray, east: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(P, E) booleans: a ray from each point towards +east crosses each edge."""
    n0, e0, n1, e1 = edges.T
    p_n = north[..., None]
    crosses = (n0 > p_n) != (n1 > p_n)
    with np.errstate(divide="ignore", invalid="ignore"):
        e_at = e0 + (p_n - n0) * (e1 - e0) / (n1 - n0)
    return crosses & (east[..., None] < e_at)


def points_in_polygon(north: np.ndarray, east: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd rule for many points against one polygon (vectorised over points)."""
    return np.count_nonzero(_crossings(north, east, polygon_edges(poly)), axis=-1) % 2 == 1


def _signed_area(v: np.ndarray) -> float:
    n, e = v[:, 0], v[:, 1]
    return 0.5 * float(np.dot(e, np.roll(n, -1)) - np.dot(n, np.roll(e, -1)))


def _segments_intersect(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> bool:
    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> float:
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    d1, d2 = orient(c, d, a), orient(c, d, b)
    d3, d4 = orient(a, b, c), orient(a, b, d)
    return (d1 * d2 < 0) and (d3 * d4 < 0)


def _check_ring(path: Path, name: str, ring: Any) -> np.ndarray:
    where = f"{path}: feature '{name}'"
    try:
        pts = np.asarray(ring, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: polygon coordinates are not numbers") from None
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ConfigError(f"{where}: polygon ring must be a list of [east, north] pairs")
    if not np.isfinite(pts).all():
        raise ConfigError(f"{where}: polygon has non-finite coordinates")
    if len(pts) < 4 or not np.array_equal(pts[0], pts[-1]):
        raise ConfigError(f"{where}: polygon ring must be closed (first point repeated last) "
                          "and have at least 3 corners")
    v = pts[:-1, ::-1].copy()  # (east, north) -> (north, east)
    if abs(_signed_area(v)) < 1e-9:
        raise ConfigError(f"{where}: polygon has zero area")
    k = len(v)
    for i in range(k):
        for j in range(i + 2, k):
            if i == 0 and j == k - 1:
                continue
            if _segments_intersect(v[i], v[(i + 1) % k], v[j], v[(j + 1) % k]):
                raise ConfigError(f"{where}: polygon edges {i} and {j} cross (self-intersecting);"
                                  " fix the vertex order")
    return v


def lat_lon(origin: tuple[float, float], north: np.ndarray, east: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """WGS84 latitude, longitude [deg] of points ``north``, ``east`` [m] of ``origin``
    (lat, lon): the equirectangular projection the charts are drawn in."""
    lat0 = math.radians(origin[0])
    lat = origin[0] + np.degrees(np.asarray(north, float) / EARTH_RADIUS)
    lon = origin[1] + np.degrees(np.asarray(east, float) / (EARTH_RADIUS * math.cos(lat0)))
    return lat, lon


@dataclass
class Harbour:
    """Everything static a ship can meet, with geometry ready for sensors and rules."""

    name: str
    origin_lat: float
    origin_lon: float
    areas: list[Area]
    points: dict[str, tuple[str, np.ndarray]]  # name -> (kind, (north, east))
    bounds: tuple[float, float, float, float]  # north_min, north_max, east_min, east_max
    source: Path | None = None

    def of_kind(self, kind: str) -> list[Area]:
        return [a for a in self.areas if a.kind == kind]

    @property
    def obstacles(self) -> list[Area]:
        return [a for a in self.areas if a.kind in OBSTACLE_KINDS]

    def obstacle_segments(self, min_height: float = -math.inf) -> np.ndarray:
        """Edges of obstacles taller than ``min_height``: (S, 4) as n0, e0, n1, e1."""
        segs = []
        for a in self.obstacles:
            if a.height > min_height:
                v = a.vertices
                segs.append(np.hstack([v, np.roll(v, -1, axis=0)]))
        return np.vstack(segs) if segs else np.zeros((0, 4))

    def point(self, name: str) -> np.ndarray:
        try:
            return self.points[name][1]
        except KeyError:
            raise ConfigError(f"harbour map {self.source}: no destination or berth named "
                              f"'{name}'; known: {', '.join(sorted(self.points))}") from None

    def name_of(self, point: np.ndarray, tolerance: float = 1.0) -> str | None:
        """The name of the destination or berth at ``point`` (north, east), if any."""
        for name, (_, q) in self.points.items():
            if math.hypot(point[0] - q[0], point[1] - q[1]) <= tolerance:
                return name
        return None

    def locate(self, north: np.ndarray, east: np.ndarray) -> np.ndarray:
        """(P, A) booleans: point p lies inside area a (``areas`` order), for all areas in
        one even-odd pass over every edge of the map (the hot path of rules and grounding)."""
        north, east = np.atleast_1d(north).astype(float), np.atleast_1d(east).astype(float)
        self._index()
        return locate_points(north.ravel(), east.ravel(), self._all_edges,
                             self._area_starts).reshape(north.shape + (len(self.areas),))

    def locate_reference(self, north: np.ndarray, east: np.ndarray) -> np.ndarray:
        """:meth:`locate` in vectorised numpy (the reference the C kernel is tested against)."""
        north, east = np.atleast_1d(north).astype(float), np.atleast_1d(east).astype(float)
        self._index()
        if not self.areas:
            return np.zeros(north.shape + (0,), bool)
        crossings = _crossings(north, east, self._all_edges)
        return np.bitwise_xor.reduceat(crossings, self._area_starts[:-1], axis=-1)

    def area_index(self) -> tuple[np.ndarray, np.ndarray]:
        """Every area's edges stacked (E, 4), and where each area's edges start (A + 1,)."""
        self._index()
        return self._all_edges, self._area_starts

    def _index(self) -> None:
        if not hasattr(self, "_all_edges"):
            self._all_edges = (np.vstack([a.edges for a in self.areas]) if self.areas
                               else np.zeros((0, 4)))
            self._area_starts = np.cumsum([0] + [len(a.edges) for a in self.areas])
            self._obstacle_mask = np.array([a.kind in OBSTACLE_KINDS for a in self.areas], bool)

    def on_obstacle(self, north: np.ndarray, east: np.ndarray) -> np.ndarray:
        """True where a point lies inside any obstacle (land, breakwater, quay, pier, buoy)."""
        inside = self.locate(north, east)
        self._index()
        return inside[..., self._obstacle_mask].any(axis=-1)

    def inside_bounds(self, north: np.ndarray, east: np.ndarray) -> np.ndarray:
        n0, n1, e0, e1 = self.bounds
        return (north >= n0) & (north <= n1) & (east >= e0) & (east <= e1)

    def lat_lon(self, north: np.ndarray, east: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """WGS84 latitude, longitude [deg] of map points: equirectangular around the origin,
        the projection :meth:`to_wgs84` draws the chart in."""
        return lat_lon((self.origin_lat, self.origin_lon), north, east)

    def to_wgs84(self) -> dict:
        """The map as standard GeoJSON in longitude/latitude (equirectangular around origin)."""
        lat0 = math.radians(self.origin_lat)

        def ll(n: float, e: float) -> list[float]:
            lat = self.origin_lat + math.degrees(n / EARTH_RADIUS)
            lon = self.origin_lon + math.degrees(e / (EARTH_RADIUS * math.cos(lat0)))
            return [round(lon, 7), round(lat, 7)]

        feats = []
        for a in self.areas:
            ring = [ll(n, e) for n, e in a.vertices] + [ll(*a.vertices[0])]
            feats.append({"type": "Feature", "properties": {"name": a.name, "kind": a.kind,
                                                           "height": a.height},
                          "geometry": {"type": "Polygon", "coordinates": [ring]}})
        for name, (kind, p) in self.points.items():
            feats.append({"type": "Feature", "properties": {"name": name, "kind": kind},
                          "geometry": {"type": "Point", "coordinates": ll(*p)}})
        return {"type": "FeatureCollection", "features": feats}


def load_harbour(path: str | Path) -> Harbour:
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"harbour map {path} does not exist; set [world] map in the config")\
            from None
    except IsADirectoryError:
        raise ConfigError(f"harbour map {path} is a folder; give a GeoJSON file") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"harbour map {path} is not UTF-8 text (byte {e.start}): not a "
                          "GeoJSON map") from None
    except RecursionError:
        raise ConfigError(f"harbour map {path}: nested too deep to read") from None
    except json.JSONDecodeError as e:
        raise ConfigError(f"harbour map {path}: invalid JSON at line {e.lineno} ({e.msg})")\
            from None
    if not isinstance(data, dict) or data.get("type") != "FeatureCollection":
        raise ConfigError(f"harbour map {path}: must be a GeoJSON FeatureCollection")
    props = data.get("properties", {})
    areas: list[Area] = []
    points: dict[str, tuple[str, np.ndarray]] = {}
    bounds = None
    for k, feat in enumerate(data.get("features", [])):
        p = feat.get("properties", {}) or {}
        geom = feat.get("geometry", {}) or {}
        name = p.get("name", f"feature_{k}")
        kind = p.get("kind")
        if kind is None:
            raise ConfigError(f"{path}: feature '{name}' has no 'kind' property")
        if geom.get("type") == "Point":
            coords = geom.get("coordinates")
            if not (isinstance(coords, list) and len(coords) == 2
                    and all(isinstance(c, (int, float)) and math.isfinite(c) for c in coords)):
                raise ConfigError(f"{path}: point '{name}' needs [east, north] coordinates")
            points[name] = (kind, np.array([coords[1], coords[0]], float))
        elif geom.get("type") == "Polygon":
            rings = geom.get("coordinates") or []
            if not rings:
                raise ConfigError(f"{path}: polygon '{name}' has no coordinates")
            v = _check_ring(path, name, rings[0])
            try:
                height = float(p.get("height", 0.0))
            except (TypeError, ValueError):
                raise ConfigError(f"{path}: feature '{name}' has height {p.get('height')!r}; "
                                  "give a number of metres") from None
            if kind in OBSTACLE_KINDS and not height > 0:
                raise ConfigError(f"{path}: obstacle '{name}' needs a positive 'height' [m]")
            if kind == "bounds":
                bounds = (v[:, 0].min(), v[:, 0].max(), v[:, 1].min(), v[:, 1].max())
            else:
                areas.append(Area(name, kind, v, height, p))
        else:
            raise ConfigError(f"{path}: feature '{name}' has geometry {geom.get('type')!r}; "
                              "use Point or Polygon")
    if bounds is None:
        raise ConfigError(f"{path}: no feature of kind 'bounds' gives the map edge")
    return Harbour(name=data.get("name", path.stem), origin_lat=float(props.get("origin_lat", 0)),
                   origin_lon=float(props.get("origin_lon", 0)), areas=areas, points=points,
                   bounds=bounds, source=path)
