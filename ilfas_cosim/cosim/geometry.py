"""Geometry of the decision step, computed by the C kernels of ``geometry.c``.

Hull outlines, which map areas every midship point and hull corner lies in, LiDAR ranges and
the nearest tracked ships' relative kinematics. The kernels do what the numpy references
(:func:`hull_outlines`, :meth:`Lidar.scan_reference <.sensors.Lidar.scan_reference>`,
:meth:`Harbour.locate_reference <.world.Harbour.locate_reference>`) do, and tests hold them
equal; they exist because a nine-ship decision is otherwise a few hundred sub-microsecond
numpy calls that each pay a microsecond or more of overhead. :class:`DecisionGeometry` binds
every buffer once, so a hot-path call passes cached pointers (as fmpy's ``fmi2.py`` reuses
its buffers) instead of converting numpy arrays on every call.
"""

from __future__ import annotations

import ctypes
from functools import cache
from pathlib import Path

import numpy as np

from .execution import Execution, Observer

_SOURCE = Path(__file__).with_name("geometry.c")
_P = ctypes.c_void_p
_I = ctypes.c_int
_D = ctypes.c_double
TRACK_FEATURES = 7
POINTS = 5  # midship + four hull corners


@cache
def _kernel() -> ctypes.CDLL:
    from ..native import load_kernel

    dll = load_kernel(_SOURCE)
    signatures = {
        "ilfas_hull_points": [_I, _P, _I, _P, _P, _D, _D, _P, _P, _P],
        "ilfas_locate": [_I, _P, _I, _P, _P, _P],
        "ilfas_lidar": [_I, _P, _I, _I, _P, _D, _I, _P, _I, _P, _P, _P, _P],
        "ilfas_nearest_tracks": [_I, _P, _I, _P, _P, _I, _P, _I, _P, _P],
    }
    for name, argtypes in signatures.items():
        fn = getattr(dll, name)
        fn.argtypes, fn.restype = argtypes, None
    return dll


def _ptr(a: np.ndarray) -> ctypes.c_void_p:
    assert a.flags.c_contiguous, "kernel buffers must be C-contiguous"
    return ctypes.c_void_p(a.ctypes.data)


def _c(a: np.ndarray, dtype: type[np.generic] = np.float64) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=dtype)


class DecisionGeometry(Observer):
    """Per-decision geometry of N ships in buffers bound once.

    ``states`` is the execution's (N, 8) state array (north, east, heading, u, v, ...), read
    in place. After :meth:`update`: ``points`` (N, 5, 2) midship and hull corners,
    ``outlines`` (N, 4, 4) hull edges, ``velocity`` (N, 2) over ground, ``inside`` (N, 5, A)
    which map areas hold each point, ``distance`` (N, N) between the ships' midships. As an
    observer of the execution it updates at reset and at the end of every decision (every
    ``every`` communication steps: libcosim's observers take such a decimation factor), so
    what comes after it (the rule metrics, rewards, ends, sensors) sees this decision's.
    :meth:`scan` fills ``ranges`` (N, rays) and :meth:`nearest` fills ``tracks_block``
    (N, 7 k) from the measured ``pose`` (N, 3), which is ``states`` itself unless GNSS noise
    is on.
    """

    def __init__(self, states: np.ndarray, length: np.ndarray, beam: np.ndarray,
                 area_edges: np.ndarray, area_starts: np.ndarray, lidar_angles: np.ndarray,
                 lidar_range: float, static_edges: np.ndarray, tracked: int,
                 every: int = 1) -> None:
        n = len(states)
        self.n = n
        self.states = states
        self.every = every
        self.distance = np.zeros((n, n))
        hl, hb = 0.5 * np.asarray(length)[:, None], 0.5 * np.asarray(beam)[:, None]
        # body frame (x forward, y starboard): midship, bow-stbd, bow-port, stern-port, stern-stbd
        self._body_x = _c(hl * [0, 1, 1, -1, -1])
        self._body_y = _c(hb * [0, 1, -1, -1, 1])
        self.points = np.zeros((n, POINTS, 2))
        self.outlines = np.zeros((n, 4, 4))
        self.velocity = np.zeros((n, 2))
        self._edges, self._starts = _c(area_edges.reshape(-1, 4)), _c(area_starts, np.int32)
        self.inside = np.zeros((n, POINTS, len(self._starts) - 1), bool)
        self.angles = _c(lidar_angles)
        self.max_range = float(lidar_range)
        self._static = _c(static_edges.reshape(-1, 4))
        self.ranges = np.zeros((n, self.angles.size))
        self._scratch = np.zeros(2 * max(self.angles.size, n))
        self._order = np.zeros(max(n, 1), np.int32)
        self.k = tracked
        self.tracks_block = np.zeros((n, TRACK_FEATURES * tracked), np.float32)
        self.pose = np.zeros((n, 3))
        k = _kernel()
        self._states_ptr, self._stride = _ptr(states), states.shape[1]
        self._pose_ptr = _ptr(self.pose)
        self._hull = (k.ilfas_hull_points, n, self._states_ptr, self._stride,
                      _ptr(self._body_x), _ptr(self._body_y))
        self._hull_out = (_ptr(self.points), _ptr(self.outlines), _ptr(self.velocity))
        self._locate = (k.ilfas_locate, n * POINTS, _ptr(self.points), len(self._starts) - 1,
                        _ptr(self._starts), _ptr(self._edges), _ptr(self.inside))
        beams = ctypes.c_void_p(self._scratch.ctypes.data + 8 * self.angles.size)
        self._scan_tail = (self.angles.size, _ptr(self.angles), self.max_range,
                           len(self._static), _ptr(self._static), 4 if n > 1 else 0,
                           _ptr(self.outlines), _ptr(self.ranges), _ptr(self._scratch), beams)
        self._lidar_fn, self._nearest_fn = k.ilfas_lidar, k.ilfas_nearest_tracks
        self._velocity_ptr, self._block_ptr = _ptr(self.velocity), _ptr(self.tracks_block)
        self._scratch_ptr, self._order_ptr = _ptr(self._scratch), _ptr(self._order)
        self._tracks: np.ndarray | None = None

    def update(self, current_north: float, current_east: float) -> None:
        """Hull points, outlines, velocity over ground and area membership for ``states``."""
        fn, *args = self._hull
        fn(*args, current_north, current_east, *self._hull_out)
        fn, *args = self._locate
        fn(*args)
        st = self.states
        self.distance = np.hypot(st[None, :, 0] - st[:, None, 0], st[None, :, 1] - st[:, None, 1])

    def on_reset(self, execution: Execution) -> None:
        self.update(execution.environment[0], execution.environment[1])

    def after_step(self, execution: Execution) -> None:
        if execution.step_count % self.every == 0:  # a decision ended
            self.update(execution.environment[0], execution.environment[1])

    def _pose(self, measured: bool) -> tuple[ctypes.c_void_p, int]:
        return (self._pose_ptr, 3) if measured else (self._states_ptr, self._stride)

    def scan(self, measured: bool = False) -> np.ndarray:
        """LiDAR ranges from the true pose, or from ``pose`` when ``measured``."""
        self._lidar_fn(self.n, *self._pose(measured), *self._scan_tail)
        return self.ranges

    def nearest(self, tracks: np.ndarray, measured: bool = False) -> np.ndarray:
        """The k nearest of ``tracks`` (N, 4) estimates for every ship, as (N, 7 k)."""
        if self._tracks is not tracks:
            self._tracks, self._tracks_ptr = tracks, _ptr(tracks)
        self.tracks_block[:] = 0.0
        self._nearest_fn(self.n, *self._pose(measured), self._velocity_ptr, self._tracks_ptr,
                         self.k, self._block_ptr, TRACK_FEATURES * self.k, self._scratch_ptr,
                         self._order_ptr)
        return self.tracks_block


def lidar_ranges(north: np.ndarray, east: np.ndarray, heading: np.ndarray,
                 angles: np.ndarray, max_range: float, static_edges: np.ndarray,
                 ship_edges: np.ndarray | None) -> np.ndarray:
    """(N, rays) nearest hits within ``max_range`` (else ``max_range``); ship i skips
    ``ship_edges[i]`` (its own hull). Allocates: for one-off calls."""
    pose = _c(np.stack([north, east, heading], -1))
    angles = _c(angles)
    n, rays = len(pose), angles.size
    static_edges = _c(static_edges.reshape(-1, 4))
    if ship_edges is None or n < 2:
        ship_edges, k = np.zeros((0, 4)), 0
    else:
        ship_edges, k = _c(ship_edges), ship_edges.shape[1]
    out = np.empty((n, rays))
    scratch = np.empty(2 * rays)
    _kernel().ilfas_lidar(n, _ptr(pose), 3, rays, _ptr(angles), max_range, len(static_edges),
                          _ptr(static_edges), k, _ptr(ship_edges), _ptr(out), _ptr(scratch),
                          ctypes.c_void_p(scratch.ctypes.data + 8 * rays))
    return out


def locate_points(north: np.ndarray, east: np.ndarray, edges: np.ndarray,
                  starts: np.ndarray) -> np.ndarray:
    """(P, A) booleans: point p inside area a, whose edges are ``edges[starts[a]:starts[a+1]]``
    (``starts`` has A + 1 entries). Allocates: for one-off calls."""
    points = _c(np.stack([np.ravel(north), np.ravel(east)], -1))
    edges, starts = _c(edges.reshape(-1, 4)), _c(starts, np.int32)
    out = np.zeros((len(points), starts.size - 1), bool)
    _kernel().ilfas_locate(len(points), _ptr(points), starts.size - 1, _ptr(starts),
                           _ptr(edges), _ptr(out))
    return out


def hull_outlines(north: np.ndarray, east: np.ndarray, heading: np.ndarray, length: np.ndarray,
                  beam: np.ndarray) -> np.ndarray:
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
