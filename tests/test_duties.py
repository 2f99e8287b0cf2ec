"""The duty watch in the observation (``[sensors] duties``): which rule each ship holds
toward each other, held from the risk until the ships have passed."""

import math

import numpy as np
import pytest
import torch

from ilfas_cosim.config import load_config
from ilfas_cosim.cosim.duties import GIVE_WAY, NONE, STAND_ON, DutyWatch
from ilfas_cosim.cosim.world import load_harbour
from ilfas_cosim.envs.episode import SailingEpisode
from ilfas_cosim.envs.observation import layout, obs_size
from ilfas_cosim.errors import ConfigError
from ilfas_cosim.models import checkpoint
from ilfas_cosim.models.networks import SailingNet
from ilfas_cosim.paths import project_root
from tests.helm_orders import helm_orders_config

L = 100.0  # both ships' length [m]


def watch() -> DutyWatch:
    return DutyWatch(np.array([L, L]), domain=2.0, risk_tcpa=900.0, detection_range=4000.0)


def picture(own: tuple, other: tuple) -> np.ndarray:
    """Tracks (2, 4) from (north, east, course [deg], speed [m/s]) of each ship."""
    rows = []
    for n, e, course, speed in (own, other):
        c = math.radians(course)
        rows.append([n, e, speed * math.cos(c), speed * math.sin(c)])
    return np.array(rows)


def heading(*courses: float) -> np.ndarray:
    return np.radians(courses)


def test_a_crossing_gives_own_the_give_way_duty_and_the_other_stand_on():
    w = watch()
    # own northbound, the other from starboard westbound, both aiming at (1000, 0)
    duty = w.update(picture((0, 0, 0, 5), (1000, 1000, 270, 5)), heading(0, 270))
    assert duty[0, 1] == GIVE_WAY and duty[1, 0] == STAND_ON


def test_head_on_gives_both_the_give_way_duty():
    w = watch()
    duty = w.update(picture((0, 0, 0, 5), (2000, 20, 180, 5)), heading(0, 180))
    assert duty[0, 1] == GIVE_WAY and duty[1, 0] == GIVE_WAY


def test_no_duty_without_risk_or_out_of_range():
    w = watch()
    # parallel courses 2 km apart: no closing CPA within the domain
    assert (w.update(picture((0, 0, 0, 5), (0, 2000, 0, 5)), heading(0, 0)) == NONE).all()
    # a collision course, but 6 km off: beyond the detection range
    far = picture((0, 0, 0, 5), (6000, 6000, 270, 5))
    assert (w.update(far, heading(0, 270)) == NONE).all()


def test_the_duty_is_held_after_the_alteration_clears_and_ends_when_passed():
    w = watch()
    w.update(picture((0, 0, 0, 5), (1000, 1000, 270, 5)), heading(0, 270))
    # own has altered hard to starboard: the CPA clears the domain, the duty is still held
    altered = picture((100, 0, 90, 5), (1000, 900, 270, 5))
    assert w.update(altered, heading(90, 270))[0, 1] == GIVE_WAY
    # the other is now astern and opening: passed
    passed = picture((0, 0, 0, 5), (-800, -500, 270, 5))
    assert w.update(passed, heading(0, 270))[0, 1] == NONE
    w.update(picture((0, 0, 0, 5), (1000, 1000, 270, 5)), heading(0, 270))
    w.reset()
    assert (w.duty == NONE).all()


def test_the_block_follows_the_track_blocks_order():
    lengths = np.array([L, L, L])
    w = DutyWatch(lengths, 2.0, 900.0, 4000.0)
    w.duty[0] = [NONE, STAND_ON, GIVE_WAY]
    tracks = np.array([[0, 0, 0, 0], [900, 0, 0, 0], [300, 0, 0, 0]], float)
    block = w.block(tracks[:, 0], tracks[:, 1], tracks, k=3)
    # ship 0's nearest is ship 2 (give way), then ship 1 (stand on); the third slot is empty
    assert block[0].tolist() == [1, 0, 0, 1, 0, 0]
    assert block.shape == (3, 6)


@pytest.fixture(scope="module")
def duties_config(tmp_path_factory):
    text = (project_root() / "config.toml").read_text()
    assert "duties = false" in text
    path = tmp_path_factory.mktemp("duties") / "config.toml"
    assert "\ncourse_orders = true" in text  # the duties block alone, before any course column
    path.write_text(text.replace("duties = false", "duties = true")
                    .replace("\ncourse_orders = true", "\ncourse_orders = false"))
    return load_config(path)


def test_the_observation_carries_the_block_only_when_asked(duties_config):
    plain = helm_orders_config()
    k = plain.sensors.tracked_ships
    assert obs_size(duties_config) == obs_size(plain) + 2 * k
    assert "duties" not in layout(plain) and layout(duties_config)["duties"] is True
    ep = SailingEpisode(duties_config, load_harbour(duties_config.world.map))
    obs = ep.reset("training/encounter_1", 3)
    held = []
    for _ in range(60):
        obs, *_, result = ep.step(np.array([[1, 1]]))
        held.append(obs[0, -2 * k:].copy())
        if result is not None:
            break
    held = np.array(held)
    assert set(np.unique(held)) <= {0.0, 1.0}
    assert held.any(), "an encounter case gives the own ship a duty within three minutes"
    # the LiDAR block is where it was: the duties come after it
    plain_ep = SailingEpisode(plain, load_harbour(plain.world.map))
    assert np.array_equal(plain_ep.reset("training/encounter_1", 3)[0],
                          ep.reset("training/encounter_1", 3)[0, :obs_size(plain)])


def test_weights_without_the_block_are_widened_and_compute_what_they_did(duties_config,
                                                                       helm_order_weights):
    shipped = helm_order_weights
    wide = checkpoint.load_widened(shipped, layout(duties_config))
    assert wide["layout"] == layout(duties_config)
    old = SailingNet(obs_size(helm_orders_config()))
    old.load_state_dict(checkpoint.load(shipped)["model"])
    new = SailingNet(obs_size(duties_config))
    new.load_state_dict(wide["model"])
    x = torch.randn(64, obs_size(duties_config))
    torch.testing.assert_close(new.log_pmf(x), old.log_pmf(x[:, :old.obs_size]))
    torch.testing.assert_close(new.value(x), old.value(x[:, :old.obs_size]))
    # but only the block is added: another layout is still refused in one line
    other = {**layout(duties_config), "lidar_rays": 16}
    with pytest.raises(checkpoint.CheckpointError, match="observation layout"):
        checkpoint.load_widened(shipped, other)
    # and plain weights are not widened for a plain config
    assert checkpoint.load_widened(shipped, layout(helm_orders_config()))["layout"] == \
        layout(helm_orders_config())


def test_duties_must_be_true_or_false(tmp_path):
    text = (project_root() / "config.toml").read_text().replace("duties = false", "duties = 1")
    path = tmp_path / "config.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"\[sensors\]\.duties must be true or false"):
        load_config(path)
