"""The ``colreg`` scripted pilot keeps clear by the rules where holding course collides: it
turns to starboard for a head-on ship and passes astern of one crossing from starboard,
stands on for one crossing from port, and the judge finds each rule kept."""

import pytest

from ilfas_cosim.config import load_config
from ilfas_cosim.rl.evaluate import evaluate

CASE = """
name = "{name}"
map = "open_sea.geojson"
[own]
start = [-2000.0, 0.0, 0.0]
speed = 3.0
goal = [1500.0, 0.0]

[[targets]]
name = "target"
vessel = "ferry"
{placement}
cpa = 0.0
tcpa = 500.0
avoid = {avoid}
"""


def _sail(tmp_path, policy, placement, avoid="false", episodes=2):
    path = tmp_path / "meeting.toml"
    path.write_text(CASE.format(name="meeting", placement=placement, avoid=avoid))
    cfg = load_config(overrides={"simulation": {"max_time": 1500.0}})
    return evaluate(cfg, str(path), policy, episodes, seed=7)


@pytest.mark.parametrize("placement, rule", [
    ('type = "head-on"\ncourse = 180.0\nspeed_ratio = 1.0', "14"),
    ('type = "crossing from starboard"\ncourse = 270.0\nspeed_ratio = 1.0', "15/16"),
])
def test_it_gives_way_by_the_rule_where_holding_course_collides(tmp_path, placement, rule):
    keep = _sail(tmp_path, "keep", placement)
    assert keep["collisions"] == 1.0  # the meeting is a collision course
    fig = _sail(tmp_path, "colreg", placement)
    assert fig["collisions"] == 0.0 and fig["success"] == 1.0
    judged = fig["colreg"]["rules"][rule]
    assert judged["applicable"] == 2 and judged["complied"] == 2
    assert fig["colreg"]["outside_domain"] == 1.0
    assert fig["reversals_per_minute"] < 1.0  # one decisive alteration, not a weave


def test_it_stands_on_for_a_ship_that_gives_way(tmp_path):
    fig = _sail(tmp_path, "colreg", 'type = "crossing from port"\ncourse = 60.0\n'
                'speed_ratio = 1.0', avoid="true")
    assert fig["collisions"] == 0.0
    judged = fig["colreg"]["rules"]["17"]
    assert judged["applicable"] == 2 and judged["complied"] == 2
