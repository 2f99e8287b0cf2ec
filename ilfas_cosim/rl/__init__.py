"""The learning layers: Sailing (PPO, COMA), Control, training and evaluation."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..config import Config
    from ..fmi.presets import Vessel
    from .control import LearnedControl

NUM_ENVS = 8  # episodes a rollout worker sails at once (PPOConfig.num_envs' default)


def control_layer(path: str | Path | None,
                  config: Config) -> Callable[[list[Vessel]], LearnedControl] | None:
    """What :class:`.HarbourSim` takes as its ``control``: the Control checkpoint at ``path``
    (checked now, for ``config``'s periods) built for the ships' vessels; None without a
    path (the PID autopilots), and then torch is not imported."""
    if not path:
        return None
    from .control import LearnedControl, load_control

    load_control(path, config)

    def build(vessels: list[Vessel]) -> LearnedControl:
        return LearnedControl(path, vessels, config)

    return build
