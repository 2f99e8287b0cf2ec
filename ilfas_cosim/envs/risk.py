"""What the rewards judge while the ships sail: the worst collision risk of each ship (a
radar's CPA/TCPA alarm) and the duties the collision regulations give it at this decision.
The judge of ``ilfas_cosim.colreg`` rules on the same encounters after the episode."""

from __future__ import annotations

import numpy as np

from ..cosim.duties import GIVE_WAY_KINDS, STAND_ON_KINDS, pairwise_cpa
from ..cosim.encounters import ENCOUNTERS, course_over_ground, encounter_matrix


def _pairwise_cpa(position: np.ndarray, velocity: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, N, 2) relative positions (j seen from i), and the straight-line TCPA (0 once
    passed) and CPA [m] of every pair, from positions and velocities (N, 2) over ground."""
    p, tcpa, v = pairwise_cpa(position, velocity)
    tcpa = np.maximum(tcpa, 0.0)
    return p, tcpa, np.linalg.norm(p + v * tcpa[..., None], axis=-1)


def collision_risk(position: np.ndarray, velocity: np.ndarray, cpa_limit: float,
                   tcpa_limit: float, radius: np.ndarray | None = None) -> np.ndarray:
    """Per ship, the worst collision risk in [0, 1] over the others, as a radar's CPA/TCPA
    alarm judges it: (1 - CPA / cpa_limit) x (1 - TCPA / tcpa_limit), each clipped at 0,
    and never less than 1 - distance / cpa_limit. ``position`` and ``velocity`` over ground
    are (N, 2) north, east. That floor is what a ship alongside on a parallel course (TCPA 0)
    scores; without it a slow merge into her side (CPA 0, TCPA long) would score less than
    holding that course, and a policy learns to close in sideways.

    With ``radius`` (N,), CPA and distance are measured between circles of those radii
    round the ships, not between their centres: a 72 m ship 55 m astern of a tug is all
    but touching her, which between centres reads as a fair berth."""
    p, tcpa, cpa = _pairwise_cpa(position, velocity)
    distance = np.linalg.norm(p, axis=-1)
    if radius is not None:
        apart = radius[:, None] + radius[None, :]
        cpa = np.maximum(cpa - apart, 0.0)
        distance = np.maximum(distance - apart, 0.0)
    risk = np.clip(1.0 - cpa / cpa_limit, 0.0, 1.0) * np.clip(1.0 - tcpa / tcpa_limit, 0.0, 1.0)
    np.maximum(risk, 1.0 - distance / cpa_limit, out=risk)
    np.fill_diagonal(risk, 0.0)
    return risk.max(axis=1)


_GIVE_WAY = np.isin(np.arange(len(ENCOUNTERS)), [ENCOUNTERS.index(k) for k in GIVE_WAY_KINDS])
_STAND_ON = np.isin(np.arange(len(ENCOUNTERS)), [ENCOUNTERS.index(k) for k in STAND_ON_KINDS])


def rule_duties(position: np.ndarray, velocity: np.ndarray, heading: np.ndarray,
                length: np.ndarray, domain: float, tcpa_limit: float, stand_on_acts: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per ship, whether the collision regulations ask it, this decision, to give way (it
    is the give-way ship, rules 13-15, or meets head-on, rule 14), whether they ask it to
    stand on (rule 17: the stand-on ship, the give-way ship not yet clearly failing), and
    how far ahead of the bow of a ship it should pass astern of it is (rule 15: the cosine
    of its bearing off that ship's course, 0 from abeam aft). All only at risk: the meeting
    predicted (straight on, over ground) to pass within ``domain`` own lengths hull to
    hull, within ``tcpa_limit`` seconds. The judge of ``ilfas_cosim.colreg`` applies the
    same rules after the episode; this is what a reward can pay while it sails."""
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    course = course_over_ground(velocity, heading)
    kinds = encounter_matrix(position, course, speed)
    p, tcpa, cpa = _pairwise_cpa(position, velocity)
    hull_cpa = cpa - 0.5 * (length[:, None] + length[None, :])
    risk = (tcpa <= tcpa_limit) & (hull_cpa < domain * length[:, None])
    np.fill_diagonal(risk, False)
    safe = np.maximum(kinds, 0)
    give = (risk & _GIVE_WAY[safe]).any(1)
    stand = (risk & _STAND_ON[safe] & (tcpa > stand_on_acts)).any(1)
    # own (row) seen from the other's (column) bow: ahead of it is crossing ahead
    off_bow = np.arctan2(-p[..., 1], -p[..., 0]) - course[None, :]
    crossing = risk & (kinds == ENCOUNTERS.index("crossing from starboard"))
    ahead = np.where(crossing, np.maximum(np.cos(off_bow), 0.0), 0.0).max(1)
    return give, stand, ahead
