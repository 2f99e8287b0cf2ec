"""Choosing weights honestly: every kept set of a run sailed on the validation suite.

A run's weights swing along it (seed 0 of session 24 made ``outward_4`` 27% to 94% to 0%
between kept sets), so its last weights are one draw from a swinging curve, and choosing
among kept sets by a test suite makes the test a training set. ``train --validate SUITE``
sails each set it keeps on that suite (``validation``: its own cases and seeds, no test's)
as ``eval --suite`` does, logs the figures to ``validation.csv``, draws them in
``curves.png``, and copies the best set to ``best.pt``. Best is the highest
:func:`score`; ties go to the later set.
"""

from __future__ import annotations

import csv
import math
import shutil
from pathlib import Path

from ..cases.suite import Suite, load_suite
from ..config import Config
from ..errors import ConfigError
from .suites import evaluate_suite

FIELDS = ("env_steps", "weights", "score", "collision_free", "success", "rules_kept",
          "outside_domain", "reversals_per_minute", "steering_actions")
TEST_SUITES = ("imazu", "encounters", "paper")  # never for choosing weights


def check_validation_suite(name: str) -> Suite:
    """The suite ``train --validate`` may use: any but a test suite (one error line)."""
    suite = load_suite(name)
    if suite.name in TEST_SUITES:
        raise ConfigError(f"--validate {name}: '{suite.name}' is a test suite; weights are "
                          "chosen on the validation suite (--validate validation), never on "
                          "a test")
    return suite


def score(summary: dict) -> float:
    """One number per kept set, higher is better: the mean of the collision-free share, the
    arrival share and the share of episodes in which every encounter kept its rule."""
    return (summary["collision_free"] + summary["success"] + summary["complied_episodes"]) / 3


def validate(config: Config, suite: Suite, weights: Path, env_steps: int, folder: Path,
             workers: int) -> dict:
    """Sail ``weights`` on ``suite``; append its row to ``folder/validation.csv``; keep
    ``folder/best.pt`` the best set so far. Returns the row."""
    s = evaluate_suite(config, suite, str(weights), workers=workers)["summary"]
    row = {"env_steps": env_steps, "weights": str(weights), "score": round(score(s), 4),
           "collision_free": round(s["collision_free"], 4), "success": round(s["success"], 4),
           "rules_kept": round(s["complied_episodes"], 4),
           "outside_domain": None if s["outside_domain"] is None
           else round(s["outside_domain"], 4),
           "reversals_per_minute": round(s["reversals_per_minute"], 3),
           "steering_actions": round(s["steering_actions"], 1)}
    path = folder / "validation.csv"
    rows = read_rows(path)
    new = not path.exists()
    with open(path, "a", newline="") as fh:
        writer = csv.DictWriter(fh, FIELDS)
        if new:
            writer.writeheader()
        writer.writerow(row)
    if all(row["score"] >= float(r["score"]) for r in rows):
        shutil.copyfile(weights, folder / "best.pt")
    return row


def read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path) as fh:
        return list(csv.DictReader(fh))


def best(path: Path) -> dict | None:
    """The best row of a ``validation.csv`` (the later of equals), or None."""
    rows = read_rows(path)
    if not rows:
        return None
    return max(reversed(rows), key=lambda r: float(r["score"]))


def draw(ax: object, path: Path) -> None:
    """The validation figures over env steps, on a curves panel of their own."""
    rows = read_rows(path)
    if not rows:
        return
    x = [float(r["env_steps"]) for r in rows]
    for key, label in (("score", "score"), ("collision_free", "collision-free"),
                       ("rules_kept", "every rule kept")):
        y = [float(r[key]) if r[key] not in ("", "None") else math.nan for r in rows]
        ax.plot(x, y, "o-", ms=3, lw=1, label=label)
    ax.set_ylim(0.0, 1.02)
    ax.legend(fontsize=7)
