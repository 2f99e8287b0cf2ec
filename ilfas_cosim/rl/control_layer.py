"""The learned Control layer as :class:`.HarbourSim` takes it: a builder for the ships'
vessels, from a checkpoint's path checked once. Torch is imported only when there is a
path, so the PID autopilots' runs do without it."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..config import Config
    from ..fmi.presets import Vessel
    from .control import LearnedControl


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
