"""The duty a bridge officer holds toward each ship in sight, for the Sailing observation.

A skipper names an encounter once, when the risk of collision appears, and keeps the duty
that goes with it until the ships have passed: give way (head-on, crossing from starboard,
overtaking: rules 13-15) or stand on (crossing from port, overtaken: rule 17). The
observation's CPA/TCPA say where a ship will pass; they do not say which rule applies, and
after an alteration has cleared the CPA they no longer show that the alteration must be held.
This watch carries both, the way the scripted ``colreg`` pilot keeps its watch, from what
the AIS picture (the tracker's estimates) shows, so the policy sees what that pilot acts on.

Risk, as the pilot judges it: within ``detection_range``, a closest approach ahead
(0 <= TCPA <= ``risk_tcpa``) with the hulls passing within ``domain_open_water`` own lengths.
A duty ends when the ships have passed (TCPA < 0) or drawn out of range. A stopped ship
gives no duty here, as in the rewards' ``rule_duties`` (the pilot keeps clear of one too,
by good seamanship rather than by rules 13-17).
"""

from __future__ import annotations

import numpy as np

from .encounters import ENCOUNTERS, course_over_ground, encounter_matrix

NONE, GIVE_WAY, STAND_ON = 0, 1, 2
GIVE_WAY_KINDS = ("head-on", "crossing from starboard", "overtaking")
STAND_ON_KINDS = ("crossing from port", "overtaken")
_DUTY_OF_KIND = np.array([GIVE_WAY if k in GIVE_WAY_KINDS else
                          STAND_ON if k in STAND_ON_KINDS else NONE for k in ENCOUNTERS],
                         np.int8)
FEATURES = 2  # per tracked ship: give-way duty held, stand-on duty held


def pairwise_cpa(position: np.ndarray, velocity: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, N, 2) positions of j relative to i, the straight-line TCPA [s] of every pair
    (negative once passed) and the relative velocities (N, N, 2), from (N, 2) arrays."""
    p = position[None, :, :] - position[:, None, :]
    v = velocity[None, :, :] - velocity[:, None, :]
    return p, -(p * v).sum(-1) / np.maximum((v * v).sum(-1), 1e-12), v


class DutyWatch:
    """Every ship's duty toward every other, (N, N) of NONE / GIVE_WAY / STAND_ON."""

    def __init__(self, length: np.ndarray, domain: float, risk_tcpa: float,
                 detection_range: float) -> None:
        self.length = np.asarray(length, float)
        self.domain, self.risk_tcpa, self.range = domain, risk_tcpa, detection_range
        n = len(self.length)
        self.duty = np.zeros((n, n), np.int8)
        self._half = 0.5 * (self.length[:, None] + self.length[None, :])
        self._eye = np.eye(n, dtype=bool)

    def reset(self) -> None:
        self.duty[:] = NONE

    def update(self, tracks: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """One decision's watch on the picture ``tracks`` (N, 4: north, east, v north,
        v east); ``heading`` (N,) gives a stopped ship's course. Returns ``duty``."""
        pos, vel = tracks[:, :2], tracks[:, 2:4]
        p, tcpa, v = pairwise_cpa(pos, vel)
        rng = np.hypot(p[..., 0], p[..., 1])
        cpa = np.hypot(p[..., 0] + v[..., 0] * tcpa, p[..., 1] + v[..., 1] * tcpa)
        near = (rng <= self.range) & ~self._eye
        self.duty[(tcpa < 0.0) | ~near] = NONE  # passed, or out of sight
        risk = near & (tcpa >= 0.0) & (tcpa <= self.risk_tcpa) & \
            (cpa - self._half < self.domain * self.length[:, None])
        new = risk & (self.duty == NONE)
        if new.any():
            speed = np.hypot(vel[:, 0], vel[:, 1])
            kinds = encounter_matrix(pos, course_over_ground(vel, heading), speed)
            self.duty[new] = _DUTY_OF_KIND[np.maximum(kinds, 0)][new]
        return self.duty

    def block(self, north: np.ndarray, east: np.ndarray, tracks: np.ndarray, k: int
              ) -> np.ndarray:
        """(N, FEATURES k): each ship's duties toward its k nearest tracked ships, in the
        track block's order (squared range from (north, east), ties by index)."""
        n = len(north)
        out = np.zeros((n, FEATURES * k), np.float32)
        slots = min(k, n - 1)
        if slots <= 0:
            return out
        dn = tracks[None, :, 0] - north[:, None]
        de = tracks[None, :, 1] - east[:, None]
        d2 = dn * dn + de * de
        d2[self._eye] = np.inf
        order = np.argsort(d2, axis=1, kind="stable")[:, :slots]
        held = np.take_along_axis(self.duty, order, axis=1)
        out[:, 0:FEATURES * slots:FEATURES] = held == GIVE_WAY
        out[:, 1:FEATURES * slots:FEATURES] = held == STAND_ON
        return out
