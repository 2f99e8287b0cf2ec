"""``train``'s options (:class:`TrainConfig`, with the PPO settings in one dataclass beside
them) and their checks against the curriculum they run, each a one-line error before any
rollout."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..cases.curriculum import Curriculum
from ..errors import CosimError
from ..models import checkpoint
from .ppo import PPOConfig


@dataclass
class TrainConfig:
    curriculum: str = "ilfas"
    out: Path = Path("runs/ilfas")
    seed: int = 0
    workers: int = 2
    algo: str = "ppo"
    self_play: bool = False
    max_env_steps: int = 1_000_000
    max_minutes: float = 30.0
    until: str | None = None  # stop once this stage is passed
    from_stage: str | None = None  # begin the curriculum here (after init_sailing's stages)
    checkpoint_every: int = 10  # iterations
    keep_every: int = 0  # env steps between kept copies of the weights (0: keep none)
    validate: str | None = None  # a suite each kept copy sails; the best is best.pt
    live: tuple[str, int] | None = None  # serve one rollout slot's episodes to Foxglove
    ray: str | None = None  # rollout workers as Ray actors: "local", or a cluster's address
    control: str | None = None  # a learned Control checkpoint, reused unchanged (else PID)
    init_sailing: str | None = None  # start Sailing from these weights (another harbour's)
    ppo: PPOConfig = field(default_factory=PPOConfig)


def check_options(tc: TrainConfig, curriculum: Curriculum) -> None:
    """What ``tc`` asks of ``curriculum`` that it cannot give: an unknown ``--from-stage``
    or ``--until`` stage, a Control file that is none, an unknown algorithm, a taught stage
    under COMA, or a start part-way through a curriculum that anchors replays with nothing
    to anchor them to."""
    first = 0 if tc.from_stage is None else curriculum.stage_index(tc.from_stage,
                                                                    "--from-stage")
    if tc.until is not None:
        curriculum.stage_index(tc.until, "--until")
    if tc.control is not None:
        checkpoint.load(tc.control, fmt=checkpoint.CONTROL_FORMAT)
    if tc.algo not in ("ppo", "coma"):
        raise CosimError(f"unknown algorithm '{tc.algo}'; use ppo or coma")
    taught = [s.name for s in curriculum.stages if s.teacher]
    if taught and tc.algo != "ppo":
        raise CosimError(f"the curriculum {curriculum.name} teaches stage(s) "
                         f"{', '.join(taught)} by a teacher, which --algo ppo learns "
                         f"from; --algo {tc.algo} does not: use ppo or drop 'teacher'")
    if any(s.anchor > 0 for s in curriculum.stages) and tc.init_sailing is None and first > 0:
        raise CosimError(f"--from-stage {tc.from_stage}: the curriculum "
                         f"{curriculum.name} anchors replays to the weights that "
                         "passed the earlier stages; give them with --reuse sailing=PATH")
