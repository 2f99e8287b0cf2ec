"""What ships sense: single-layer LiDAR, own-ship GNSS/heading, AIS-tracked neighbours.

All vectorised over ships: the LiDAR intersects every ray of every ship with every visible
edge in one numpy expression; the AIS tracker runs one filterpy Kalman filter per *target*
ship (AIS is broadcast, so every observer sees the same reports), and each observer derives
relative position, velocity, CPA and TCPA from its own state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from .geometry import hull_outlines, lidar_ranges

__all__ = ["AisTracker", "Gnss", "Lidar", "cpa_tcpa", "hull_outlines"]


@dataclass
class Lidar:
    """Single-layer scanner: ``rays`` beams over 360 deg from the bow, clockwise.

    It sees static structures taller than ``mount_height`` and other ships' hull outlines;
    a beam that hits nothing within ``max_range`` reads ``max_range``.
    """

    rays: int = 32
    max_range: float = 300.0
    mount_height: float = 3.0

    def __post_init__(self) -> None:
        if self.rays < 1 or not self.max_range > 0:
            raise ValueError(f"LiDAR needs rays >= 1 and max_range > 0 (got rays={self.rays}, "
                             f"max_range={self.max_range})")
        self.angles = np.arange(self.rays) * (2 * math.pi / self.rays)

    def scan(self, north: np.ndarray | float, east: np.ndarray | float,
             heading: np.ndarray | float, static_segments: np.ndarray,
             ship_segments: np.ndarray | None = None) -> np.ndarray:
        """Ranges (N, rays) for N ships; ``ship_segments`` (N, k, 4) are excluded for their
        own ship (a ship does not see itself). Runs the C kernel."""
        north, east, heading = (np.atleast_1d(np.asarray(x, float)) for x in
                                (north, east, heading))
        return lidar_ranges(north, east, heading, self.angles, self.max_range,
                            static_segments, ship_segments)

    def scan_reference(self, north: np.ndarray | float, east: np.ndarray | float,
                       heading: np.ndarray | float, static_segments: np.ndarray,
                       ship_segments: np.ndarray | None = None) -> np.ndarray:
        """The same ranges in vectorised numpy (the reference the kernel is tested against)."""
        north, east, heading = (np.atleast_1d(np.asarray(x, float)) for x in
                                (north, east, heading))
        n = north.size
        edges, seen = self._candidates(north, east, static_segments, ship_segments)
        if not edges.shape[1]:
            return np.full((n, self.rays), self.max_range)
        theta = heading[:, None] + self.angles[None, :]
        return self._hit(north, east, np.cos(theta), np.sin(theta), edges)

    def _candidates(self, north: np.ndarray, east: np.ndarray, static_segments: np.ndarray,
                    ship_segments: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Per ship, only the edges whose bounding box comes within range: (N, M, 4), padded
        with NaN edges (which never hit). Culling keeps the ray test small (M ~ 10 instead of
        every edge of the map and every other hull), which is what makes it cheap."""
        n = north.size
        parts = [static_segments.reshape(-1, 4)]
        own = [np.zeros((n, len(parts[0])), bool)]
        if ship_segments is not None and n > 1:
            k = ship_segments.shape[1]
            parts.append(ship_segments.reshape(n * k, 4))
            own.append(np.repeat(np.eye(n, dtype=bool), k, axis=1))
        seg = np.concatenate(parts)
        r = self.max_range
        lo_n = np.minimum(seg[:, 0], seg[:, 2]) - r
        hi_n = np.maximum(seg[:, 0], seg[:, 2]) + r
        lo_e = np.minimum(seg[:, 1], seg[:, 3]) - r
        hi_e = np.maximum(seg[:, 1], seg[:, 3]) + r
        nn, ee = north[:, None], east[:, None]
        near = (nn >= lo_n) & (nn <= hi_n) & (ee >= lo_e) & (ee <= hi_e)
        near &= ~np.concatenate(own, 1)
        m = int(near.sum(1).max()) if near.size else 0
        order = np.argsort(~near, axis=1, kind="stable")[:, :m]  # near edges first
        edges = seg[order]  # (N, M, 4)
        edges[~np.take_along_axis(near, order, 1)] = np.nan
        return edges, near

    def _hit(self, north: np.ndarray, east: np.ndarray, dn: np.ndarray, de: np.ndarray,
             seg: np.ndarray) -> np.ndarray:
        """Nearest hit of ray p + t·d (per ship, per beam) on edges a + s·(b − a), seg (N, M, 4).

        With q = a − p and × the 2-D cross product: t = (q × e)/(d × e), s = (q × d)/(d × e);
        q × e does not depend on the beam, so it is computed once per ship and edge.
        """
        an, ae = seg[..., 0], seg[..., 1]
        en, ee = seg[..., 2] - an, seg[..., 3] - ae
        qn, qe = an - north[:, None], ae - east[:, None]
        q_x_e = (qn * ee - qe * en)[:, None, :]
        dn3, de3 = dn[..., None], de[..., None]
        with np.errstate(divide="ignore", invalid="ignore"):
            denom = dn3 * ee[:, None, :] - de3 * en[:, None, :]
            t = q_x_e / denom
            s = (qn[:, None, :] * de3 - qe[:, None, :] * dn3) / denom
            t[~((t >= 0) & (s >= 0) & (s <= 1))] = self.max_range
        return np.minimum(t.min(axis=-1, initial=self.max_range), self.max_range)


@dataclass
class Gnss:
    """Own-ship position and heading with optional white noise (std in m and rad)."""

    position_std: float = 0.0
    heading_std: float = 0.0

    def measure(self, north: np.ndarray, east: np.ndarray, heading: np.ndarray,
                rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.position_std > 0:
            north = north + rng.normal(0, self.position_std, np.shape(north))
            east = east + rng.normal(0, self.position_std, np.shape(east))
        if self.heading_std > 0:
            heading = heading + rng.normal(0, self.heading_std, np.shape(heading))
        return north, east, heading


class AisTracker:
    """Constant-velocity Kalman tracking (filterpy) of every ship from noisy AIS positions.

    ``report_interval`` [s] is how often a ship's AIS position arrives; between reports the
    filter only predicts. ``position_std`` is the report noise [m]. Every target shares the
    motion model (F, Q), the report model (H, R), the initial covariance and the report
    schedule, so the covariance and Kalman gain are the same for all of them at every step
    and do not depend on the data: a filterpy ``KalmanFilter`` computes that gain sequence
    once (and for later episodes it is replayed), and the (N, 4) state estimates advance with
    it as one array, giving what N separate filters give at the cost of none.
    """

    def __init__(self, n_ships: int, dt: float, report_interval: float = 2.0,
                 position_std: float = 5.0, accel_std: float = 0.2) -> None:
        self.dt = dt
        self.every = max(1, round(report_interval / dt))
        self.position_std = position_std
        self.n = n_ships
        kf = KalmanFilter(dim_x=4, dim_z=2)  # state: north, east, v_north, v_east
        kf.F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1.0]])
        kf.H = np.array([[1, 0, 0, 0], [0, 1, 0, 0.0]])
        kf.R = np.eye(2) * position_std**2
        q1 = Q_discrete_white_noise(dim=2, dt=dt, var=accel_std**2)
        kf.Q = np.zeros((4, 4))
        kf.Q[np.ix_([0, 2], [0, 2])] = q1
        kf.Q[np.ix_([1, 3], [1, 3])] = q1
        kf.x = np.zeros(4)  # flat state (filterpy defaults to a column)
        kf.P = self.initial_covariance(position_std)
        self.kf = kf
        self._FT = kf.F.T.copy()
        self._gains: list[np.ndarray | None] = []  # K.T per step since reset (None: no report)
        self._covariances: list[np.ndarray] = []
        self._steady: int | None = None
        self.estimates = np.zeros((n_ships, 4))
        self._count = 0

    @staticmethod
    def initial_covariance(position_std: float) -> np.ndarray:
        return np.diag([position_std**2] * 2 + [1.0, 1.0])

    @property
    def covariance(self) -> np.ndarray:
        """Every target's current covariance P (4, 4)."""
        if not self._count:
            return self.initial_covariance(self.position_std)
        return self._covariances[self._index(self._count)]

    def reset(self, north: np.ndarray, east: np.ndarray, v_north: np.ndarray,
              v_east: np.ndarray) -> None:
        self.estimates[:] = np.stack([north, east, v_north, v_east], -1)
        self._count = 0

    def _gain(self, step: int) -> np.ndarray | None:
        """K.T of step ``step`` (1-based) since reset, computed by filterpy on first need;
        once the covariance repeats from one report cycle to the next (steady state), the
        last cycle is replayed, so long episodes need no more memory."""
        while self._steady is None and len(self._gains) < step:
            kf = self.kf
            if not self._gains:
                kf.P = self.initial_covariance(self.position_std)
            kf.predict()
            gain = None
            if len(self._gains) % self.every == self.every - 1:
                kf.update(kf.H @ kf.x)  # the gain does not depend on the measurement
                gain = kf.K.T.copy()
            self._gains.append(gain)
            self._covariances.append(kf.P.copy())
            c, e = self._covariances, self.every
            if len(c) > 2 * e and len(c) % e == 0 and np.allclose(c[-1], c[-1 - e],
                                                                   rtol=1e-13, atol=0.0):
                self._steady = len(c) - e  # steps after this index repeat with period e
        return self._gains[self._index(step)]

    def _index(self, step: int) -> int:
        if self._steady is not None and step > len(self._gains):
            step = self._steady + (step - 1 - self._steady) % self.every + 1
        return step - 1

    def update(self, north: np.ndarray, east: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Advance one decision period; returns (N, 4) estimates (a buffer reused in place)."""
        self._count += 1
        gain = self._gain(self._count)
        x = self.estimates
        x[:] = x @ self._FT
        if gain is not None:
            z = np.stack([north, east], -1) + rng.normal(0.0, self.position_std, (self.n, 2))
            x += (z - x[:, :2]) @ gain
        return x


def cpa_tcpa(rel_pos: np.ndarray, rel_vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest point of approach distance [m] and time to it [s] (0 if opening)."""
    vv = np.einsum("...i,...i->...", rel_vel, rel_vel)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(vv > 1e-9, -np.einsum("...i,...i->...", rel_pos, rel_vel) / vv, 0.0)
    t = np.maximum(t, 0.0)
    closest = rel_pos + rel_vel * t[..., None]
    return np.linalg.norm(closest, axis=-1), t
