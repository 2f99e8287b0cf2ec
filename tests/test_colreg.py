"""The COLREG judge on hand-made tracks: straight legs and steady turns, sampled every 3 s."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from ilfas_cosim.colreg import Tracks, aggregate, hull_distance, judge
from ilfas_cosim.config import ColregConfig

DT = 3.0
OWN = (100.0, 16.0)  # length, beam: the domain is 200 m in open water, 50 m in a channel
TARGET = (80.0, 14.0)


def turn(t, at, by, rate=2.0):
    """A heading offset [deg]: ``by`` degrees taken at ``rate`` deg/s from time ``at``."""
    return by * np.clip((t - at) * rate / abs(by), 0.0, 1.0) if by else np.zeros_like(t)


def track(t, north, east, heading, speed, *turns, speed_from=None):
    """Pose (T, 3) and velocity (T, 2) of a ship starting at ``north``, ``east`` on
    ``heading`` [deg] at ``speed`` [m/s], taking ``turns`` (at, by) and, with ``speed_from``
    (at, factor), changing speed at once to ``factor`` x ``speed``."""
    h = np.radians(heading + sum((turn(t, at, by) for at, by in turns), 0.0 * t))
    v = np.full_like(t, speed)
    if speed_from:
        v[t >= speed_from[0]] *= speed_from[1]
    velocity = v[:, None] * np.stack([np.cos(h), np.sin(h)], -1)
    step = 0.5 * (velocity[1:] + velocity[:-1]) * np.diff(t)[:, None]
    position = np.array([north, east]) + np.concatenate([[[0.0, 0.0]], np.cumsum(step, 0)])
    return np.concatenate([position, h[:, None]], -1), velocity


def tracks(own, *targets, duration=600.0, channel=False, collided_with=None):
    t = np.arange(0.0, duration + DT / 2, DT)
    ships = [track(t, *own)] + [track(t, *target) for target in targets]
    n = len(ships)
    return Tracks(ids=("own",) + tuple(f"ship_{i}" for i in range(1, n)), time=t,
                  pose=np.stack([p for p, _ in ships], 1),
                  velocity=np.stack([v for _, v in ships], 1),
                  length=np.array([OWN[0]] + [TARGET[0]] * (n - 1)),
                  beam=np.array([OWN[1]] + [TARGET[1]] * (n - 1)),
                  active=np.ones((len(t), n), bool), in_channel=np.full(len(t), channel),
                  collided_with=collided_with)


def only(tr, config=None):
    j = judge(tr, config or ColregConfig())
    assert len(j.encounters) == 1
    return j.encounters[0]


# own sails north from the origin at 5 m/s; the target heads for the same point
HEAD_ON = (3000.0, 0.0, 180.0, 5.0)
FROM_STARBOARD = (1500.0, 1500.0, 270.0, 5.0)  # both reach (1500, 0) at 300 s
FROM_PORT = (1500.0, -1500.0, 90.0, 5.0)


# ---------------------------------------------------------------------------- hull distance


def test_hull_distance_parallel_side_by_side_is_offset_less_half_beams():
    a = np.array([0.0, 0.0, 0.3])
    side = np.array([-math.sin(0.3), math.cos(0.3)])
    b = np.concatenate([a[:2] + 50.0 * side + 7.0 * np.array([math.cos(0.3), math.sin(0.3)]),
                        [0.3]])
    assert hull_distance(a, 100.0, 20.0, b, 80.0, 10.0) == pytest.approx(50.0 - 10.0 - 5.0)


def test_hull_distance_end_to_end_rotated_and_corner_to_corner():
    a = np.zeros(3)
    ahead = np.array([200.0, 0.0, math.pi])  # stem to stem: 200 - 50 - 40
    assert hull_distance(a, 100.0, 20.0, ahead, 80.0, 10.0) == pytest.approx(110.0)
    abeam = np.array([0.0, 100.0, math.pi / 2])  # athwart, its bow 80 m east: 80 - 10
    assert hull_distance(a, 100.0, 20.0, abeam, 40.0, 10.0) == pytest.approx(70.0)
    diamond = np.array([0.0, 1.0 + math.sqrt(2.0) + 3.0, math.pi / 4])  # corner to side: 3
    assert hull_distance(a, 2.0, 2.0, diamond, 2.0, 2.0) == pytest.approx(3.0)
    corner = np.array([1.0 + 3.0 + 1.0, 1.0 + 4.0 + 1.0, 0.0])  # corner to corner: 3-4-5
    assert hull_distance(a, 2.0, 2.0, corner, 2.0, 2.0) == pytest.approx(5.0)


def test_hull_distance_is_zero_when_overlapping_even_without_a_corner_inside():
    a = np.zeros(3)
    assert hull_distance(a, 100.0, 20.0, np.array([10.0, 15.0, 0.3]), 80.0, 10.0) == 0.0
    cross = np.array([0.0, 0.0, math.pi / 2])  # a plus sign: edges cross, no corner inside
    assert hull_distance(a, 100.0, 10.0, cross, 100.0, 10.0) == 0.0
    inside = np.array([5.0, 0.0, 1.0])  # wholly inside
    assert hull_distance(a, 100.0, 20.0, inside, 10.0, 4.0) == 0.0


def _outline(p, length, beam, n=200):
    """Points every so often round a hull rectangle's outline, (4n, 2)."""
    s = np.linspace(-0.5, 0.5, n)
    x = np.concatenate([s * length, np.full(n, length / 2), -s * length, np.full(n, -length / 2)])
    y = np.concatenate([np.full(n, beam / 2), s * beam, np.full(n, -beam / 2), -s * beam])
    c, si = math.cos(p[2]), math.sin(p[2])
    return np.stack([p[0] + x * c - y * si, p[1] + x * si + y * c], -1)


def _to_rectangle(points, p, length, beam):
    """Each point's distance to a filled hull rectangle, in the rectangle's own frame."""
    d = points - p[:2]
    c, si = math.cos(p[2]), math.sin(p[2])
    along, across = d[:, 0] * c + d[:, 1] * si, -d[:, 0] * si + d[:, 1] * c
    return np.hypot(np.maximum(np.abs(along) - length / 2, 0.0),
                    np.maximum(np.abs(across) - beam / 2, 0.0))


def _brute(pa, la, ba, pb, lb, bb):
    """Least distance of one's outline points to the other's rectangle, both ways."""
    return min(_to_rectangle(_outline(pa, la, ba), pb, lb, bb).min(),
               _to_rectangle(_outline(pb, lb, bb), pa, la, ba).min())


def test_hull_distance_broadcasts_and_matches_a_dense_outline_sampling():
    rng = np.random.default_rng(3)
    pa = np.column_stack([rng.uniform(-60, 60, (40, 2)), rng.uniform(-4, 4, 40)])
    pb = np.column_stack([rng.uniform(-60, 60, (40, 2)), rng.uniform(-4, 4, 40)])
    la, ba, lb, bb = (rng.uniform(5, 60, 40) for _ in range(4))
    got = hull_distance(pa.reshape(8, 5, 3), la.reshape(8, 5), ba.reshape(8, 5),
                        pb.reshape(8, 5, 3), lb.reshape(8, 5), bb.reshape(8, 5))
    assert got.shape == (8, 5)
    want = [_brute(*args) for args in zip(pa, la, ba, pb, lb, bb)]
    assert (got.ravel() == 0.0).sum() >= 5 and (got.ravel() > 0.0).sum() >= 5
    np.testing.assert_allclose(got.ravel(), want, atol=0.05)
    # one own hull against (T, K) targets, lengths (K,)
    assert hull_distance(pa[:1], la[0], ba[0], pb.reshape(8, 5, 3), lb[:5], bb[:5]).shape == (8, 5)


# ---------------------------------------------------------------------------- rule 14


def test_head_on_with_a_starboard_turn_complies():
    e = only(tracks((0.0, 0.0, 0.0, 5.0, (30.0, 30.0)), HEAD_ON))
    assert (e.kind, e.rule, e.start) == ("head-on", "14", 0.0)
    assert e.tcpa_at_start == pytest.approx(300.0) and e.cpa_at_start == pytest.approx(0.0)
    assert e.complied and e.failures == () and e.outside_domain
    assert e.domain == 200.0 and e.closest_hull > 200.0


def test_head_on_with_a_port_turn_fails_rule_14_naming_it():
    e = only(tracks((0.0, 0.0, 0.0, 5.0, (30.0, -30.0)), HEAD_ON))
    assert e.kind == "head-on" and not e.complied
    assert "rule 14: turned to port" in e.failures
    assert "rule 14: no turn to starboard" in e.failures


def test_head_on_holding_course_passes_close_starboard_to_starboard():
    e = only(tracks((0.0, 0.0, 0.0, 5.0), (3000.0, 40.0, 180.0, 5.0)))
    assert e.failures == ("rule 14: no turn to starboard", "rule 14: passed starboard to starboard")


def test_head_on_in_a_channel_passing_clear_port_to_port_needs_no_turn():
    # two ships in their own lanes of a channel, 150 m apart: predicted clear of the 50 m
    # channel domain, so holding course complies; the same meeting in open water (domain
    # 200 m) asks for the turn
    lanes = (3000.0, -150.0, 180.0, 5.0)
    e = only(tracks((0.0, 0.0, 0.0, 5.0), lanes, channel=True))
    assert e.kind == "head-on" and e.complied, e.failures
    e = only(tracks((0.0, 0.0, 0.0, 5.0), lanes))
    assert e.failures == ("rule 14: no turn to starboard",)


def test_a_turn_to_port_away_from_a_meeting_predicted_clear_is_no_turn_to_port():
    # the route bends to port while a reciprocal ship passes 400 m off to starboard: never
    # at risk, so the bend breaks no rule; the same bend with the ship dead ahead does
    e = only(tracks((0.0, 0.0, 0.0, 5.0, (30.0, -30.0)), (3000.0, 400.0, 180.0, 5.0)))
    assert e.kind == "head-on" and e.complied, e.failures
    e = only(tracks((0.0, 0.0, 0.0, 5.0, (30.0, -30.0)), HEAD_ON))
    assert "rule 14: turned to port" in e.failures


# ---------------------------------------------------------------------------- rules 15 and 16


def test_crossing_from_starboard_predicted_to_pass_clear_astern_needs_no_action():
    # the target crosses own's track 600 m ahead of it: own holds on and passes astern
    e = only(tracks((0.0, 0.0, 0.0, 5.0), (2100.0, 1500.0, 270.0, 5.0), duration=800.0))
    assert e.kind == "crossing from starboard" and e.outside_domain
    assert e.complied, e.failures


def test_crossing_from_starboard_early_turn_astern_complies():
    e = only(tracks((0.0, 0.0, 0.0, 5.0, (30.0, 90.0)), FROM_STARBOARD))
    assert (e.kind, e.rule) == ("crossing from starboard", "15/16")
    assert e.complied, e.failures
    assert e.closest_hull > e.domain


def test_crossing_from_starboard_holding_course_fails():
    e = only(tracks((0.0, 0.0, 0.0, 5.0), FROM_STARBOARD))
    assert not e.complied and not e.outside_domain and e.closest_hull == 0.0
    assert "rule 16: no substantial action" in e.failures
    assert "rule 15: inside the domain" in e.failures


def test_crossing_from_starboard_late_turn_fails_late():
    # TCPA 300 s at the start: the action must come by 150 s; 15 degrees reached at 207 s
    e = only(tracks((0.0, 0.0, 0.0, 5.0, (200.0, 90.0)), FROM_STARBOARD))
    assert "rule 16: late" in e.failures and not e.complied
    assert "rule 16: no substantial action" not in e.failures


def with_own(tr, **speed_from):
    """``tr`` with own's speed changed at once: ``speed_from=(at, factor)``."""
    pose, vel = track(tr.time, *tr.pose[0, 0, :2], math.degrees(tr.pose[0, 0, 2]),
                      float(np.hypot(*tr.velocity[0, 0])), **speed_from)
    return replace(tr, pose=np.concatenate([pose[:, None], tr.pose[:, 1:]], 1),
                   velocity=np.concatenate([vel[:, None], tr.velocity[:, 1:]], 1))


def test_crossing_from_starboard_slowing_down_early_is_a_substantial_action():
    # down to a third of the speed at 30 s: the target crosses 1000 m ahead
    e = only(with_own(tracks((0.0, 0.0, 0.0, 5.0), FROM_STARBOARD), speed_from=(30.0, 0.3)))
    assert e.complied, e.failures


def test_crossing_ahead_fails_crossed_ahead():
    # own at 8 m/s would cross 250 m ahead of a 4 m/s ship; it speeds up early (a substantial
    # action) and crosses about 500 m ahead of her
    tr = tracks((0.0, 0.0, 0.0, 8.0), (1500.0, 1000.0, 270.0, 4.0))
    e = only(with_own(tr, speed_from=(10.0, 1.5)))
    assert e.kind == "crossing from starboard" and e.outside_domain
    assert e.failures == ("rule 15: crossed ahead",)
    assert "rule 15: crossed ahead" in only(tr).failures
    # a starboard turn takes her astern of the same ship
    assert "rule 15: crossed ahead" not in only(tracks((0.0, 0.0, 0.0, 8.0, (10.0, 40.0)),
                                                       (1500.0, 1000.0, 270.0, 4.0))).failures


def test_crossing_from_starboard_port_turn_fails_rule_16():
    e = only(tracks((0.0, 0.0, 0.0, 5.0, (30.0, -60.0)), FROM_STARBOARD))
    assert "rule 16: turned to port" in e.failures


# ---------------------------------------------------------------------------- rule 17


def test_stand_on_keeping_course_complies():
    # the give-way ship turns 60 degrees to starboard and passes astern
    e = only(tracks((0.0, 0.0, 0.0, 5.0), FROM_PORT + ((30.0, 60.0),)))
    assert (e.kind, e.rule) == ("crossing from port", "17")
    assert e.complied, e.failures


def test_stand_on_turning_early_fails_rule_17():
    e = only(tracks((0.0, 0.0, 0.0, 5.0, (30.0, 30.0)), FROM_PORT + ((30.0, 60.0),)))
    assert e.failures == ("rule 17: altered course",)


def test_stand_on_turning_to_port_after_the_give_way_ship_fails_breaks_17c():
    # the give-way ship holds on: 120 s before the CPA (at 180 s) own may act, not to port
    port = only(tracks((0.0, 0.0, 0.0, 5.0, (183.0, -40.0)), FROM_PORT))
    assert port.failures == ("rule 17(c): turned to port",)
    starboard = only(tracks((0.0, 0.0, 0.0, 5.0, (183.0, 40.0)), FROM_PORT))
    assert starboard.complied, starboard.failures
    # the same port turn before the give-way ship has failed is a failure to stand on
    early = only(tracks((0.0, 0.0, 0.0, 5.0, (120.0, -40.0)), FROM_PORT))
    assert "rule 17: altered course" in early.failures


def test_overtaken_stand_on_and_speed():
    # a 7 m/s ship comes up from astern, 30 m to port; own holds course and speed
    overtaker = (-600.0, -30.0, 0.0, 7.0)
    e = only(tracks((0.0, 0.0, 0.0, 4.0), overtaker))
    assert (e.kind, e.rule) == ("overtaken", "17") and e.complied
    slowed = with_own(tracks((0.0, 0.0, 0.0, 4.0), overtaker), speed_from=(30.0, 0.5))
    assert only(slowed).failures == ("rule 17: changed speed",)


# ---------------------------------------------------------------------------- rules 13 and 2


def test_overtaking_within_the_domain_fails_rule_13_but_not_in_a_channel():
    slow_ahead = (600.0, 30.0, 0.0, 3.0)
    e = only(tracks((0.0, 0.0, 0.0, 6.0), slow_ahead))
    assert (e.kind, e.rule) == ("overtaking", "13")
    assert e.closest_hull == pytest.approx(30.0 - 8.0 - 7.0, abs=0.5)
    assert e.failures == ("rule 13: inside the domain",) and not e.outside_domain
    wide = only(tracks((0.0, 0.0, 0.0, 6.0), (600.0, 300.0, 0.0, 3.0)))
    assert wide.complied and wide.outside_domain
    # a channel's domain is half an own length: 50 m; a 75 m pass keeps it
    lane = only(tracks((0.0, 0.0, 0.0, 6.0), (600.0, 90.0, 0.0, 3.0), channel=True))
    assert lane.domain == 50.0 and lane.complied


def test_stopped_ship_is_rule_2():
    e = only(tracks((0.0, 0.0, 0.0, 5.0), (1000.0, 150.0, 90.0, 0.0)))
    assert (e.kind, e.rule) == ("other stopped", "2")
    assert e.failures == ("rule 2: inside the domain",)


# ---------------------------------------------------------------------------- the episode


def test_collision_fails_with_collision_and_ends_the_target():
    tr = tracks((0.0, 0.0, 0.0, 5.0), FROM_STARBOARD, duration=300.0, collided_with="ship_1")
    e = only(tr)
    assert e.failures[0] == "collision" and e.closest_hull == 0.0
    # a target that stops sailing at 150 s never comes close: no encounter with it after
    active = tr.active.copy()
    active[51:, 1] = False
    j = judge(replace(tr, active=active, collided_with=None))
    assert j.closest_centre == pytest.approx(math.hypot(750.0, 750.0), abs=1.0)
    assert j.encounters[0].closest_centre == j.closest_centre


def test_far_targets_are_no_encounter_but_count_in_the_closest_approach():
    # a parallel ship 800 m off: never a risk, closest 800 m
    j = judge(tracks((0.0, 0.0, 0.0, 5.0), (0.0, 800.0, 0.0, 5.0)))
    assert j.encounters == () and j.closest_centre == pytest.approx(800.0)
    assert j.closest_hull == pytest.approx(800.0 - 15.0)
    alone = judge(tracks((0.0, 0.0, 0.0, 5.0)))
    assert alone.closest_centre == math.inf and alone.row()["closest_hull"] is None


def test_encounter_begins_within_detection_range_and_risk_tcpa():
    # a head-on ship 6 km away closing at 10 m/s: within 4 km from 200 s, the next sample
    e = only(tracks((0.0, 0.0, 0.0, 5.0, (230.0, 30.0)), (6000.0, 0.0, 180.0, 5.0),
                    duration=900.0))
    assert e.start == 201.0 and e.tcpa_at_start == pytest.approx(399.0) and e.complied
    # 12 km away and seen from 20 km: its TCPA is 900 s at 300 s
    far = only(tracks((0.0, 0.0, 0.0, 5.0), (12000.0, 0.0, 180.0, 5.0), duration=1500.0),
               ColregConfig(detection_range=20000.0))
    assert far.start == pytest.approx(300.0, abs=DT)


def test_row_and_aggregate_are_json():
    a = judge(tracks((0.0, 0.0, 0.0, 5.0, (30.0, 30.0)), HEAD_ON, FROM_PORT + ((30.0, 60.0),)))
    b = judge(tracks((0.0, 0.0, 0.0, 5.0), FROM_STARBOARD, (600.0, 30.0, 0.0, 3.0)))
    c = judge(tracks((0.0, 0.0, 0.0, 5.0)))
    row = json.loads(json.dumps(b.row()))
    assert row["encounters"] == 2 and row["complied"] == 0 and row["closest_hull"] == 0.0
    assert "ship_1 (crossing from starboard): rule 16: no substantial action" in row["failures"]
    suite = json.loads(json.dumps(aggregate([a, b, c])))
    assert suite["episodes"] == 3 and suite["encounters"] == 4
    assert suite["outside_domain"] == 0.5
    assert suite["rules"]["14"] == {"applicable": 1, "complied": 1, "share": 1.0}
    # own's turn for the head-on ship is a failure to stand on for the one from port
    assert suite["rules"]["17"] == {"applicable": 1, "complied": 0, "share": 0.0}
    assert suite["rules"]["2"]["share"] is None
    assert suite["kinds"] == {"overtaking": 1, "head-on": 1, "crossing from starboard": 1,
                              "crossing from port": 1}
    assert suite["closest_hull"] == 0.0 and suite["mean_closest_hull"] is not None
    late = [f for f in suite["failures"] if f["reason"] == "rule 16: no substantial action"]
    assert late == [{"rule": "15/16", "reason": "rule 16: no substantial action", "count": 1,
                     "ships": ["ship_1"], "episodes": [1]}]
    assert aggregate([])["closest_centre"] is None


def test_the_vectorised_encounter_matrix_agrees_with_encounter_pair_by_pair():
    from ilfas_cosim.cosim.encounters import ENCOUNTERS, encounter, encounter_matrix

    rng = np.random.default_rng(3)
    pos = rng.uniform(-2000.0, 2000.0, (12, 2))
    course = rng.uniform(0.0, 2 * math.pi, 12)
    speed = rng.choice([0.1, 2.0, 4.0, 6.0], 12)
    m = encounter_matrix(pos, course, speed)
    for i in range(12):
        for j in range(12):
            if i != j:
                assert ENCOUNTERS[m[i, j]] == encounter(tuple(pos[i]), course[i], speed[i],
                                                        tuple(pos[j]), course[j], speed[j])
    assert (np.diag(m) == -1).all()


def test_rule_duties_name_the_give_way_and_the_stand_on_ship_while_at_risk():
    from ilfas_cosim.envs.risk import rule_duties

    length = np.array([72.0, 72.0, 72.0])
    # ship 0 heads north; ship 1 comes from its starboard heading west on a collision
    # course (0 gives way, 1 stands on); ship 2 is far off to the west, no risk
    pos = np.array([[0.0, 0.0], [1200.0, 1200.0], [0.0, -3900.0]])
    vel = np.array([[4.0, 0.0], [0.0, -4.0], [4.0, 0.0]])
    heading = np.array([0.0, 1.5 * math.pi, 0.0])
    give, stand, ahead = rule_duties(pos, vel, heading, length, 2.0, 400.0, 120.0)
    assert give.tolist() == [True, False, False] and stand.tolist() == [False, True, False]
    # ship 0 lies 45 degrees off ship 1's bow (its course west, ship 0 to the south-west)
    assert ahead[0] == pytest.approx(math.cos(math.pi / 4)) and ahead[1:].tolist() == [0, 0]
    # nearly there (TCPA 60 s): the give-way ship has clearly failed; the stand-on may act
    give, stand, _ = rule_duties(pos / 5.0, vel, heading, length, 2.0, 400.0, 120.0)
    assert give[0] and not stand[1]
    # beyond the reward's horizon (TCPA 300 s > 200 s): no duty yet
    give, stand, ahead = rule_duties(pos, vel, heading, length, 2.0, 200.0, 120.0)
    assert not give.any() and not stand.any() and not ahead.any()
