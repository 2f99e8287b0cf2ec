"""Learning curves of training runs, as ``curves.png``: return, episode length, critic V(s)
and the stage's exam success over env steps, and the kept weights' validation beside them
when the run has a ``validation.csv``."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

CURVES = (("episode_return", "episode return"), ("episode_length", "episode length [decisions]"),
          ("value", "critic V(s)"), ("success_rate", "stage exam success (readiness or final)"))


def plot_curves(csv_path: Path, png: Path) -> None:
    """Episode return, episode length, V(s) and the stage's success window over env steps."""
    plot_runs([(None, None, csv_path)], png, f"training curves: {csv_path.parent.name}")


def plot_runs(runs: list[tuple[str | None, str | None, Path]], png: Path, title: str) -> None:
    """The curves of :func:`plot_curves` for several runs on one figure: ``(label, colour,
    metrics.csv)`` each; runs without a file yet are left out."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    validation = [csv_path.parent / "validation.csv" for _, _, csv_path in runs
                  if (csv_path.parent / "validation.csv").exists()]
    fig, axes = plt.subplots(2, 3 if validation else 2, figsize=(16 if validation else 11, 7),
                             sharex=True, squeeze=False)
    if validation:  # the kept weights on the validation suite (train --validate)
        from .validation import draw

        extra = axes[0][2]
        for path in validation:
            draw(extra, path)
        extra.set_ylabel("validation suite, kept weights")
        extra.grid(alpha=0.3)
        axes[1][2].axis("off")
        axes = np.array([[axes[0][0], axes[0][1]], [axes[1][0], axes[1][1]]])
    drawn = False
    for label, colour, csv_path in runs:
        if not csv_path.exists():
            continue
        with open(csv_path) as fh:
            rows = list(csv.DictReader(fh))
        if not rows:
            continue
        drawn = True
        x = np.array([float(r["env_steps"]) for r in rows])
        for ax, (key, ylabel) in zip(axes.flat, CURVES):
            y = np.array([float(r[key]) if r[key] not in ("", "nan") else np.nan for r in rows])
            ax.plot(x, y, color=colour, label=label, lw=1, alpha=0.9)
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
    if drawn:
        from matplotlib.ticker import FuncFormatter

        for ax in fig.axes:  # 0.8 M, not 800000 run into its neighbours
            ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1e6:g} M"))
        for ax in axes[1]:
            ax.set_xlabel("env steps")
        if any(label for label, _, _ in runs):
            axes[0][0].legend(fontsize=7)
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(png, dpi=80)
    plt.close(fig)
