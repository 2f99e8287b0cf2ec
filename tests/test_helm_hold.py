"""[simulation] helm_hold: a heading order the other way within the hold of the last one is
not obeyed, the observation says how long the hold still runs, and weights trained without
the block are widened to it."""

import numpy as np
import pytest
import torch

from ilfas_cosim.config import load_config
from ilfas_cosim.cosim.orders import KEEP
from ilfas_cosim.cosim.world import load_harbour
from ilfas_cosim.envs.episode import SailingEpisode
from ilfas_cosim.envs.observation import layout, obs_size
from ilfas_cosim.errors import ConfigError
from ilfas_cosim.models import checkpoint
from ilfas_cosim.models.networks import SailingNet
from tests.helm_orders import helm_orders_config

PORT, STARBOARD = KEEP - 1, KEEP + 1


def held(hold: float) -> object:
    return helm_orders_config(simulation={"helm_hold": hold})  # the hold column is last


def sail(config, turns: list[int]) -> tuple[list[float], list[float], dict]:
    """The own ship's target heading and last observation feature after each order."""
    ep = SailingEpisode(config, load_harbour(config.world.map))
    ep.reset("route_only", 1)
    sim = ep.sim
    headings, last = [], []
    for t in turns:
        obs, *_ = ep.step(np.array([[KEEP, t]]))
        headings.append(float(sim.target_heading[0]))
        last.append(float(obs[0, -1]))
    return headings, last, sim.metrics.summary(0)


def test_the_other_way_waits_out_the_hold_and_the_observation_counts_it_down():
    cfg = held(12.0)  # four decisions of 3 s
    step = np.radians(5.0)
    turns = [STARBOARD, PORT, PORT, PORT, PORT, KEEP]
    headings, last, m = sail(cfg, turns)
    h0 = headings[0] - step
    # starboard obeyed; port refused at 3, 6 and 9 s after it; obeyed at 12 s
    assert np.allclose(np.diff([h0, *headings]), [step, 0, 0, 0, -step, 0], atol=1e-9)
    assert m["helm_held"] == 3 and m["helm_reversals"] == 1 and m["steering_actions"] == 2
    # the share of the hold left at the next order, signed by the helm's last side
    assert np.allclose(last[:4], [0.75, 0.5, 0.25, 0.0])
    assert np.allclose(last[4:], [-0.75, -0.5])


def test_the_same_side_is_always_obeyed_and_extends_the_hold():
    headings, last, m = sail(held(30.0), [STARBOARD, PORT] * 6)
    assert m["steering_actions"] == 6 and m["helm_reversals"] == 0 and m["helm_held"] == 6
    assert min(last) > 0  # every starboard order starts the hold again


def test_off_the_helm_obeys_every_order_and_the_layout_is_unchanged():
    plain = helm_orders_config()
    _, _, m = sail(plain, [STARBOARD, PORT] * 3)
    assert m["helm_reversals"] == 5 and m["helm_held"] == 0
    assert "helm_hold" not in layout(plain)
    assert obs_size(held(30.0)) == obs_size(plain) + 1
    assert layout(held(30.0))["helm_hold"] == 30.0


def test_ships_sailed_by_the_case_are_not_held():
    cfg = held(30.0)
    ep = SailingEpisode(cfg, load_harbour(cfg.world.map))
    ep.reset("inward_2", 1)
    sim = ep.sim
    assert sim.scripted[1:].all()
    n = len(sim.ids)
    for t in (STARBOARD, PORT):
        a = np.full((n, 2), KEEP)
        a[:, 1] = t
        sim.step(a)
    assert sim.metrics.helm_held[0] == 1 and not sim.metrics.helm_held[1:].any()


def test_weights_without_the_block_are_widened_and_compute_what_they_did(tmp_path,
                                                                       helm_order_weights):
    shipped = helm_order_weights
    cfg = held(30.0)
    old = SailingNet(obs_size(helm_orders_config()))
    old.load_state_dict(checkpoint.load(shipped)["model"])
    both = helm_orders_config(simulation={"helm_hold": 30.0}, sensors={"duties": True})
    for c in (cfg, both):  # the hold alone, and after the duties block
        wide = checkpoint.load_widened(shipped, layout(c))
        assert wide["layout"] == layout(c)
        new = SailingNet(obs_size(c))
        new.load_state_dict(wide["model"])
        x = torch.randn(32, obs_size(c))
        torch.testing.assert_close(new.log_pmf(x), old.log_pmf(x[:, :old.obs_size]))
        torch.testing.assert_close(new.value(x), old.value(x[:, :old.obs_size]))
    # weights with the hold, widened to the duties too: the duties' zeros go before the hold
    held_path = tmp_path / "held.pt"
    checkpoint.save(held_path, checkpoint.load_widened(shipped, layout(cfg)))
    wide = checkpoint.load_widened(held_path, layout(both))
    w, k = wide["model"]["actor.0.weight"], 2 * both.sensors.tracked_ships
    narrow = checkpoint.load(held_path)["model"]["actor.0.weight"]
    assert torch.equal(w[:, -1], narrow[:, -1]) and not w[:, -1 - k:-1].any()
    # trained with one hold: refused for another, and plain loading does not widen
    with pytest.raises(checkpoint.CheckpointError, match="observation layout"):
        checkpoint.load_widened(held_path, {**layout(cfg), "helm_hold": 60.0})
    with pytest.raises(checkpoint.CheckpointError, match="observation layout"):
        checkpoint.load(shipped, layout(cfg))


def test_a_negative_hold_is_one_line(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[simulation]\nhelm_hold = -3\n")
    with pytest.raises(ConfigError, match=r"helm_hold = -3.* must be >= 0"):
        load_config(path)
