"""Checkpoints: weights and training state, loaded with ``torch.load(weights_only=True)``.

A checkpoint holds only tensors, numbers, strings, lists and dicts. No pickled classes, so
loading one runs no code. It records the observation layout it was trained on (observation
size, LiDAR rays, tracked ships), and loading checks that layout against the simulator.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from ..config import Config
from ..envs.observation import OPTIONAL_BLOCKS, block_widths
from ..envs.observation import layout as observation_layout
from ..errors import CosimError

FORMAT = "ilfas-sailing-2"  # 2: target heading relative to the bow, look-ahead goal
CONTROL_FORMAT = "ilfas-control-1"


class CheckpointError(CosimError):
    """A checkpoint that cannot be used: corrupt, foreign, or for another layout."""


def layout(config: Config) -> dict:
    """The observation layout ``config`` gives (:func:`ilfas_cosim.envs.observation.layout`)."""
    return observation_layout(config)


def save(path: Path, payload: dict, fmt: str = FORMAT) -> None:
    """Write atomically: an interruption mid-write leaves the previous checkpoint."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save({"format": fmt, **payload}, tmp)
    os.replace(tmp, path)


def load(path: str | Path, expect_layout: dict | None = None, fmt: str = FORMAT) -> dict:
    path = Path(path)
    if not path.is_file():
        made_by = ("'ilfas-cosim control train' or 'control retrain' (e.g. "
                   "runs/<name>/control.pt)" if fmt == CONTROL_FORMAT else
                   "'ilfas-cosim train' (e.g. runs/<name>/sailing.pt)")
        raise CheckpointError(f"checkpoint {path} does not exist; give a file written by "
                              f"{made_by}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises many kinds for a bad file
        reason = _first_words(str(e)) if str(e) else type(e).__name__
        raise CheckpointError(f"checkpoint {path} is corrupt or not a torch file ({reason}); "
                              "retrain or give another file") from None
    found = data.get("format") if isinstance(data, dict) else None
    if isinstance(found, str) and found != fmt and found.rsplit("-", 1)[0] == fmt.rsplit("-", 1)[0]:
        raise CheckpointError(f"checkpoint {path} has format {found}, from another version of "
                              f"ilfas-cosim (this one reads {fmt}); retrain it with this version")
    if found != fmt:
        what = "Control" if fmt == CONTROL_FORMAT else "Sailing"
        raise CheckpointError(f"checkpoint {path} is not an ilfas-cosim {what} checkpoint "
                              f"(format {found or '?'}, expected {fmt})")
    if expect_layout is not None:
        _check_layout(path, data, expect_layout)
    return data


def _check_layout(path: Path, data: dict, expect_layout: dict) -> None:
    if data.get("layout") != expect_layout:
        raise CheckpointError(
            f"checkpoint {path} was trained on observation layout {data.get('layout')}, but "
            f"this config gives {expect_layout}; use the [sensors] and [simulation] "
            "(decision_period, helm_hold, course_orders) settings it was trained with, or "
            "retrain")


def load_widened(path: str | Path, expect_layout: dict) -> dict:
    """:func:`load`, also accepting weights trained on ``expect_layout`` without some of its
    optional blocks (``[sensors] duties``, ``[simulation] helm_hold``): the first layer of
    actor and critic gets zero weights for the new features, so the network computes what
    it did until training moves them. This is how ``train --reuse`` starts a run that adds
    a block from weights that lack it."""
    data = load(path)
    found = data.get("layout")
    if found == expect_layout or not isinstance(found, dict):
        _check_layout(Path(path), data, expect_layout)
        return data
    missing = [b for b in OPTIONAL_BLOCKS if b in expect_layout and b not in found]
    same = {k: v for k, v in expect_layout.items() if k not in missing and k != "obs_size"}
    if not missing or {k: v for k, v in found.items() if k != "obs_size"} != same:
        _check_layout(Path(path), data, expect_layout)  # the refusal
    widths = block_widths(expect_layout)
    base = int(expect_layout["obs_size"]) - sum(widths.values())
    # the found columns in observation order: the base, then the blocks it was trained with
    pieces = [(b in missing, n) for b, n in widths.items()]
    model = dict(data["model"])
    for key in ("actor.0.weight", "critic.0.weight"):
        w = model[key]
        cols, at = [w[:, :base]], base
        for new, n in pieces:
            if new:
                cols.append(torch.zeros(w.shape[0], n, dtype=w.dtype))
            else:
                cols.append(w[:, at:at + n])
                at += n
        model[key] = torch.cat(cols, dim=1)
    return {**data, "model": model, "layout": dict(expect_layout)}


def _first_words(text: str, limit: int = 120) -> str:
    """The first line of ``text``, cut at a word boundary within ``limit`` characters."""
    line = text.splitlines()[0]
    return line if len(line) <= limit else line[:limit].rsplit(" ", 1)[0] + " ..."


def kept_path(folder: Path, env_steps: int) -> Path:
    """Where ``train --keep-every`` keeps the weights it had after ``env_steps``."""
    return Path(folder) / f"sailing-{env_steps:09d}.pt"


def kept_weights(folder: str | Path) -> list[tuple[int, Path]]:
    """The weights kept in ``folder`` (a run's ``weights/``), as (env steps, file), oldest
    first. Files not named by :func:`kept_path` are not kept weights and are left out."""
    kept = []
    for f in Path(folder).glob("sailing-*.pt"):
        steps = f.stem.rpartition("-")[2]
        if steps.isdecimal() and steps.isascii():
            kept.append((int(steps), f))
    return sorted(kept)
