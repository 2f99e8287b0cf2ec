"""Geometry of the decision step: hull outlines, and the C kernels for LiDAR ray casting and
point-in-area tests (``geometry.c``).

The kernels do what the numpy reference implementations in :mod:`.sensors` and :mod:`.world`
do (tests hold them equal); they exist because a nine-ship decision step is otherwise a few
hundred sub-microsecond numpy calls, each paying a microsecond or more of overhead.
"""

from __future__ import annotations

import ctypes
from functools import cache
from pathlib import Path

import numpy as np

_SOURCE = Path(__file__).with_name("geometry.c")
_P = ctypes.c_void_p
_I = ctypes.c_int
_D = ctypes.c_double


@cache
def _kernel() -> ctypes.CDLL:
    from ..native import load_kernel

    dll = load_kernel(_SOURCE)
    dll.ilfas_lidar.argtypes = [_I, _P, _P, _P, _I, _P, _D, _I, _P, _I, _P, _P, _P, _P]
    dll.ilfas_lidar.restype = None
    dll.ilfas_locate.argtypes = [_I, _P, _P, _I, _P, _P, _P]
    dll.ilfas_locate.restype = None
    return dll


def _c(a: np.ndarray, dtype=np.float64) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=dtype)


def lidar_ranges(north: np.ndarray, east: np.ndarray, heading: np.ndarray,
                 angles: np.ndarray, max_range: float, static_edges: np.ndarray,
                 ship_edges: np.ndarray | None) -> np.ndarray:
    """(N, rays) nearest hits within ``max_range`` (else ``max_range``); ship i skips
    ``ship_edges[i]`` (its own hull)."""
    north, east, heading, angles = _c(north), _c(east), _c(heading), _c(angles)
    n, rays = north.size, angles.size
    static_edges = _c(static_edges.reshape(-1, 4))
    if ship_edges is None or n < 2:
        ship_edges, k = np.zeros((0, 4)), 0
    else:
        ship_edges, k = _c(ship_edges), ship_edges.shape[1]
    out = np.empty((n, rays))
    scratch = np.empty(2 * rays)
    _kernel().ilfas_lidar(n, north.ctypes.data, east.ctypes.data, heading.ctypes.data, rays,
                          angles.ctypes.data, max_range, len(static_edges),
                          static_edges.ctypes.data, k, ship_edges.ctypes.data, out.ctypes.data,
                          scratch.ctypes.data, scratch[rays:].ctypes.data)
    return out


def locate_points(north: np.ndarray, east: np.ndarray, edges: np.ndarray,
                  starts: np.ndarray) -> np.ndarray:
    """(P, A) booleans: point p inside area a, whose edges are ``edges[starts[a]:starts[a+1]]``
    (``starts`` has A + 1 entries)."""
    north, east = _c(north), _c(east)
    edges, starts = _c(edges), _c(starts, np.int32)
    out = np.empty((north.size, starts.size - 1), np.uint8)
    _kernel().ilfas_locate(north.size, north.ctypes.data, east.ctypes.data, starts.size - 1,
                           starts.ctypes.data, edges.ctypes.data, out.ctypes.data)
    return out.view(bool)


def hull_outlines(north, east, heading, length, beam) -> np.ndarray:
    """Edges of each ship's rectangular waterline outline: (N, 4, 4) as n0, e0, n1, e1."""
    c, s = np.cos(heading), np.sin(heading)
    hl, hb = 0.5 * np.asarray(length), 0.5 * np.asarray(beam)
    # corners in body frame (x forward, y starboard): bow-stbd, bow-port, stern-port, stern-stbd
    xs = np.stack([hl, hl, -hl, -hl], -1)
    ys = np.stack([hb, -hb, -hb, hb], -1)
    cn = north[:, None] + xs * c[:, None] - ys * s[:, None]
    ce = east[:, None] + xs * s[:, None] + ys * c[:, None]
    corners = np.stack([cn, ce], -1)
    return np.concatenate([corners, np.roll(corners, -1, axis=1)], -1)


def wrap_pi(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
