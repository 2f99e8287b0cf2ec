"""Where a training run reports itself as it goes: ``metrics.csv`` (one row per iteration,
appended across resumes), TensorBoard events (``tb/``, when TensorBoard is installed), a
progress bar on a terminal or a status line every :data:`STATUS_EVERY_S` s into a log, and
at the end ``curves.png``."""

from __future__ import annotations

import csv
import math
import sys
from collections.abc import Callable
from pathlib import Path

from .curves import plot_curves

STATUS_EVERY_S = 300.0  # s between the status lines written instead of a bar into a log
CSV_FIELDS = ("iteration", "env_steps", "agent_steps", "wall_time", "steps_per_s", "stage",
              "stage_name", "success_rate", "episodes", "episode_return", "episode_length",
              "value", "outcomes", "policy_loss", "value_loss", "entropy", "approx_kl",
              "clip_fraction", "anchor_kl", "imitation")


def _tensorboard(folder: Path):  # noqa: ANN202 - TensorBoard's writer, if installed
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(folder))


class TrainLog:
    """The run's reports in ``out``; ``fresh``: a new ``metrics.csv`` (else appended to)."""

    def __init__(self, out: Path, total_steps: int, env_steps: int, fresh: bool,
                 progress: bool, log: Callable[[str], None]) -> None:
        self.csv_path, self.curves_path, self.log = out / "metrics.csv", out / "curves.png", log
        new = fresh or not self.csv_path.exists()
        self._fh = open(self.csv_path, "w" if new else "a", newline="")  # noqa: SIM115
        self._csv = csv.DictWriter(self._fh, CSV_FIELDS)
        if new:
            self._csv.writeheader()
        self._tb = _tensorboard(out / "tb")
        self.total = total_steps
        self._bar = None
        if progress:
            from tqdm import tqdm

            self._bar = tqdm(total=total_steps, initial=env_steps, unit="step",
                             dynamic_ncols=True, file=sys.stderr,
                             disable=None)  # off when stderr is no terminal: a log gets lines
        # into a log, instead of the bar's redraws: where the run stands every few minutes
        self._status_due = 0.0 if self._bar is not None and self._bar.disable else math.inf

    def write(self, row: dict, wall: float, in_final: bool) -> None:
        """One iteration's row: into the CSV and TensorBoard, onto the bar or a status line."""
        env_steps = row["env_steps"]
        self._csv.writerow(row)
        self._fh.flush()
        if self._tb is not None:
            for k, v in row.items():
                if isinstance(v, (int, float)) and k not in ("iteration", "env_steps"):
                    self._tb.add_scalar(k, v, env_steps)
        if wall >= self._status_due:
            self._status_due = wall + STATUS_EVERY_S
            self.log(f"{env_steps:,} of {self.total:,} env steps, {row['steps_per_s']:.0f}/s, "
                     f"stage {row['stage_name']}, success {row['success_rate']:.0%}")
        if self._bar is not None:
            self._bar.update(env_steps - self._bar.n)
            final = " (final exam)" if in_final else ""
            self._bar.set_postfix_str(f"stage {row['stage_name']}{final}, success "
                                      f"{row['success_rate']:.0%}, {row['steps_per_s']:.0f} "
                                      "steps/s")

    def close(self) -> None:
        """Close the bar and the files; draw ``curves.png`` from the whole CSV."""
        if self._bar is not None:
            self._bar.close()
        self._fh.close()
        if self._tb is not None:
            self._tb.close()
        plot_curves(self.csv_path, self.curves_path)
