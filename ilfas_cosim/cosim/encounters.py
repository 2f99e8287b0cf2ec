"""How two ships met, in the terms of the collision regulations (COLREGs rules 13-15).

A success rate says that a ship failed; the encounter says how. A ship that runs into the
stern of a slower ship ahead has not learnt to follow; one struck on its starboard bow by a
crossing ship did not give way where rule 15 asks it to. ``eval`` counts its collisions by
encounter and ``run`` names it per episode.

Seen from ``own``, with the other ship's relative bearing taken from own's bow:

| encounter | when |
| --- | --- |
| ``other stopped`` | the other ship lies still (under 0.3 m/s over ground) |
| ``own stopped`` | own lies still and the other comes onto it |
| ``overtaking`` | own comes up from more than 22.5 degrees abaft the other's beam (rule 13) |
| ``overtaken`` | the other comes up so on own |
| ``head-on`` | courses within 22.5 degrees of reciprocal, the other ahead (rule 14) |
| ``crossing from starboard`` | the rest, the other to starboard: own gives way (rule 15) |
| ``crossing from port`` | the rest, the other to port: the other gives way |
"""

from __future__ import annotations

import math

import numpy as np

from .geometry import wrap_pi

STOPPED = 0.3  # m/s over ground: below this a ship has no course to speak of
ABAFT_BEAM = math.radians(112.5)  # rule 13: more than 22.5 degrees abaft the beam
RECIPROCAL = math.radians(157.5)  # courses this far apart are "nearly reciprocal"

ENCOUNTERS = ("other stopped", "own stopped", "overtaking", "overtaken", "head-on",
              "crossing from starboard", "crossing from port")


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def encounter(own_position: tuple[float, float], own_course: float, own_speed: float,
              other_position: tuple[float, float], other_course: float,
              other_speed: float) -> str:
    """The encounter (one of :data:`ENCOUNTERS`) of ``own`` with ``other``. Positions are
    north, east [m]; courses [rad] over ground (a stopped ship's heading will do); speeds
    [m/s] over ground."""
    if other_speed < STOPPED:
        return "other stopped"
    if own_speed < STOPPED:
        return "own stopped"
    dn, de = other_position[0] - own_position[0], other_position[1] - own_position[1]
    bearing = math.atan2(de, dn)  # true bearing of other from own
    relative = _wrap(bearing - own_course)  # of other, from own's bow; + is starboard
    seen_by_other = _wrap(bearing + math.pi - other_course)  # of own, from other's bow
    if abs(seen_by_other) > ABAFT_BEAM:
        return "overtaking"
    if abs(relative) > ABAFT_BEAM:
        return "overtaken"
    if abs(_wrap(other_course - own_course)) > RECIPROCAL and abs(relative) < math.pi / 2:
        return "head-on"
    return "crossing from starboard" if relative > 0.0 else "crossing from port"


def contact_words(contact: dict | None) -> str:
    """``, with slow_tug (overtaking, 3.0 against 1.0 m/s)`` for a collision's contact (see
    ``HarbourSim.contacts``), ``""`` for none."""
    if not contact:
        return ""
    return (f", with {contact['with']} ({contact['encounter']}, {contact['speed']:.1f} "
            f"against {contact['other_speed']:.1f} m/s)")


def encounter_matrix(position: np.ndarray, course: np.ndarray,
                     speed: np.ndarray) -> np.ndarray:
    """:func:`encounter` of every ship (row) with every other (column), as indices into
    :data:`ENCOUNTERS` (-1 on the diagonal): the same rules, vectorised, for rewards that
    are paid every decision. ``position`` (N, 2) north, east; ``course``, ``speed`` (N,)."""
    dn = position[None, :, 0] - position[:, None, 0]
    de = position[None, :, 1] - position[:, None, 1]
    bearing = np.arctan2(de, dn)  # of column from row
    relative = wrap_pi(bearing - course[:, None])
    seen_by_other = wrap_pi(bearing + math.pi - course[None, :])
    crossing = np.where(relative > 0.0, ENCOUNTERS.index("crossing from starboard"),
                        ENCOUNTERS.index("crossing from port"))
    head_on = (np.abs(wrap_pi(course[None, :] - course[:, None])) > RECIPROCAL) & \
        (np.abs(relative) < math.pi / 2)
    out = np.where(head_on, ENCOUNTERS.index("head-on"), crossing)
    out = np.where(np.abs(relative) > ABAFT_BEAM, ENCOUNTERS.index("overtaken"), out)
    out = np.where(np.abs(seen_by_other) > ABAFT_BEAM, ENCOUNTERS.index("overtaking"), out)
    out = np.where(speed[:, None] < STOPPED, ENCOUNTERS.index("own stopped"), out)
    out = np.where(speed[None, :] < STOPPED, ENCOUNTERS.index("other stopped"), out)
    np.fill_diagonal(out, -1)
    return out


def course_over_ground(velocity: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """(N,) course over ground [rad] of ships moving at ``velocity`` (N, 2) north, east;
    a (nearly) stopped ship's course is its ``heading``."""
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    return np.where(speed > STOPPED, np.arctan2(velocity[:, 1], velocity[:, 0]), heading)
