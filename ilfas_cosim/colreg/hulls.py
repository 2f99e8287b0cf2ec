"""Distances between hull outlines (rectangles of length and beam about each pose) and
straight-line CPA/TCPA: the geometry the domain and the closest approach are judged by."""

from __future__ import annotations

import numpy as np

# ---------------------------------------------------------------------------- hull geometry

_BOW = np.array([1.0, 1.0, -1.0, -1.0])  # the corners, as half lengths forward ...
_STARBOARD = np.array([1.0, -1.0, -1.0, 1.0])  # ... and half beams to starboard


def _corners(pose: np.ndarray, half_l: np.ndarray,
             half_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """North and east (..., 4) of the hull rectangle's corners."""
    c, s = np.cos(pose[..., 2])[..., None], np.sin(pose[..., 2])[..., None]
    x, y = _BOW * half_l[..., None], _STARBOARD * half_b[..., None]
    return pose[..., 0, None] + x * c - y * s, pose[..., 1, None] + x * s + y * c


def _in_frame(north: np.ndarray, east: np.ndarray,
              pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (..., 4) forward of and to starboard of a ship's midship."""
    dn, de = north - pose[..., 0, None], east - pose[..., 1, None]
    c, s = np.cos(pose[..., 2])[..., None], np.sin(pose[..., 2])[..., None]
    return dn * c + de * s, de * c - dn * s


def _apart(x: np.ndarray, y: np.ndarray, half_l: np.ndarray,
           half_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For another hull's corners ``x``, ``y`` (..., 4) in this hull's frame: whether one of
    this hull's sides separates them from it, and their least distance to it."""
    outside = ((x.min(-1) > half_l) | (x.max(-1) < -half_l)
               | (y.min(-1) > half_b) | (y.max(-1) < -half_b))
    gap = np.hypot(np.maximum(np.abs(x) - half_l[..., None], 0.0),
                   np.maximum(np.abs(y) - half_b[..., None], 0.0)).min(-1)
    return outside, gap


def hull_distance(pose_a: np.ndarray, length_a: np.ndarray | float, beam_a: np.ndarray | float,
                  pose_b: np.ndarray, length_b: np.ndarray | float,
                  beam_b: np.ndarray | float) -> np.ndarray:
    """The distance [m] between two ships' hull rectangles (length x beam, centred on the
    pose's north, east and turned to its heading), 0 where they touch or overlap. Poses are
    (..., 3); lengths and beams broadcast against the leading dimensions.

    Exact: two convex outlines overlap unless a side of one separates them (the separating
    axis theorem); apart, their distance is the least from a corner of one to the other."""
    pose_a, pose_b = np.asarray(pose_a, float), np.asarray(pose_b, float)
    shape = np.broadcast_shapes(pose_a.shape[:-1], pose_b.shape[:-1], np.shape(length_a),
                                np.shape(beam_a), np.shape(length_b), np.shape(beam_b))
    la, ba, lb, bb = (np.broadcast_to(0.5 * np.asarray(v, float), shape)
                      for v in (length_a, beam_a, length_b, beam_b))
    pose_a, pose_b = np.broadcast_to(pose_a, shape + (3,)), np.broadcast_to(pose_b, shape + (3,))
    b_outside, b_gap = _apart(*_in_frame(*_corners(pose_b, lb, bb), pose_a), la, ba)
    a_outside, a_gap = _apart(*_in_frame(*_corners(pose_a, la, ba), pose_b), lb, bb)
    return np.where(a_outside | b_outside, np.minimum(a_gap, b_gap), 0.0)


def cpa_tcpa(position: np.ndarray, velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The straight-line closest approach [m] and its time [s] (negative: it has passed) of
    targets at ``position`` (..., 2) moving at ``velocity`` (..., 2), both relative to own.
    Without relative motion the CPA is the range, now (TCPA 0)."""
    closing = (velocity * velocity).sum(-1)
    tcpa = np.where(closing > 1e-12, -(position * velocity).sum(-1) / np.maximum(closing, 1e-12),
                    0.0)
    return np.linalg.norm(position + velocity * tcpa[..., None], axis=-1), tcpa
