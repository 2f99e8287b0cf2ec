"""The examples run as their docstrings say."""

import importlib.util

from ilfas_cosim.paths import project_root


def _load(name):
    spec = importlib.util.spec_from_file_location(name, project_root() / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_stable_baselines3_trains_on_the_published_id(capsys):
    """SB3's PPO takes ilfas/HarbourSailingRoute-v0 as it is (its env checks included) and
    trains; too few steps to assert learning, so the figures are checked for sense."""
    figures = _load("sb3_ppo").main(["--steps", "512", "--envs", "2", "--episodes", "1"])
    assert figures["steps"] >= 512
    for who in ("trained", "random"):
        assert figures[who]["decisions"] > 0 and 0.0 <= figures[who]["arrival"] <= 1.0
    assert "PPO (Stable-Baselines3)" in capsys.readouterr().out
