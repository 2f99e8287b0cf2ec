"""What the experiments share: a training run that resumes, skips or refuses by its folder."""

from __future__ import annotations

from ..errors import CosimError
from ..rl.train import Trainer


def train_or_resume(trainer: Trainer, progress: bool) -> dict:
    """A run of an experiment: resumed if its folder holds a checkpoint, skipped if that
    run is done, refused if it was trained under another step cap. Its summary."""
    folder, steps = trainer.out, trainer.tc.max_env_steps
    try:
        resumed = trainer.resume()
    except CosimError as e:  # train's advice (--out, --restart) is not the experiment's
        raise CosimError(f"{e}; here: delete {folder} to train it again") from None
    if resumed and trainer.began_with_cap not in (None, steps):
        # its learning rate anneals over the cap: carried on to another, it would restart
        raise CosimError(f"{folder} was trained with a cap of {trainer.began_with_cap:,} env "
                         f"steps, this experiment gives it {steps:,} (an older budget or "
                         f"rule); delete {folder} to train it again, or give another --out")
    if resumed and trainer.done is not None:
        return trainer.summary(trainer.done)  # finished earlier: nothing to train
    return trainer.train(progress=progress)
