"""Control transitions from episode recordings: the dataset of offline Control retraining.

One transition is one ship over one recorded step k → k+1, at the recorded rate:

| field | what | from the recording |
| --- | --- | --- |
| ``state``, ``next_state`` | hull state before and after | ``/ships/<id>/state`` k, k+1 |
| ``target`` | the Sailing target (speed, heading) of the step | ``sailing_action`` row k+1 |
| ``next_target`` | the target of the step after (the same at the episode's end) | row k+2 |
| ``command`` | rudder and propeller commands the hull received | ``control`` row k+1 |
| ``environment`` | current, wind and waves the hulls received | ``/environment`` rows k, k+1 |

Row k of a recording is the state after decision k, with the target and commands that led
to it. A learned Control holds its command through its period, so with a step as long as
the Control period (``decision_period`` = ``control_period``) the recorded command is
exactly the one applied. A PID's command moves inside the step; the last one stands for it.
Steps where a ship is moored (Stay) or no longer sailing are left out.

Files are read one at a time and only these arrays are kept, at most ``limit`` transitions
(reservoir sampling beyond that), so a large set of recordings streams through bounded
memory. A file that does not fit is reported in one line and skipped.
"""

from __future__ import annotations

import glob
import json
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..cache import file_hash
from ..errors import CosimError
from ..fmi.presets import Vessel
from ..recording.reader import Episode, RecordingError, read_episode
from ..recording.topics import SCHEMA_VERSION

FIELDS = {"state": 8, "next_state": 8, "target": 2, "next_target": 2, "command": 2,
          "environment": 7, "next_environment": 7}


class DatasetError(CosimError):
    """No usable Control transitions in the recordings given."""


@dataclass
class Source:
    """One recording and what it gave (or why it was skipped)."""

    path: str
    sha256: str = ""
    transitions: int = 0
    skipped: str | None = None
    complete: bool = True
    case: str = ""
    seed: int | None = None
    environment: str = ""
    control: dict = field(default_factory=dict)

    def line(self) -> str:
        if self.skipped:
            return f"skipped {self.path}: {self.skipped}"
        note = "" if self.complete else " (truncated: its complete steps used)"
        return f"{self.path}: {self.transitions} transitions{note}"


def find_recordings(patterns: Iterable[str]) -> tuple[list[Path], list[str]]:
    """Files named by paths, folders (searched recursively for ``*.mcap``) and globs, in
    order and without repeats; plus one line per pattern that matched nothing."""
    found: dict[Path, None] = {}
    missing = []
    for pattern in patterns:
        p = Path(pattern)
        if p.is_dir():
            hits = sorted(p.rglob("*.mcap"))
        elif p.is_file():
            hits = [p]
        else:
            hits = sorted(Path(h) for h in glob.glob(pattern, recursive=True)
                          if Path(h).is_file())
        if not hits:
            missing.append(f"no recordings match {pattern} (give .mcap files, folders or "
                           "globs such as 'recordings/**/*.mcap')")
        found.update(dict.fromkeys(hits))
    return list(found), missing


def _vessel(record: dict) -> Vessel:
    return Vessel(name=record["name"], description="", source="recording",
                  parameters=dict(record["parameters"]),
                  service_speed=float(record["service_speed"]),
                  service_revs=float(record["service_revs"]),
                  speed_step=float(record["speed_step"]),
                  heading_step=float(record["heading_step"]))


def episode_transitions(ep: Episode) -> Iterator[tuple[Vessel, dict[str, np.ndarray]]]:
    """Per ship of an episode: its vessel and its transitions (arrays of :data:`FIELDS`)."""
    info = ep.info
    env = ep.environment
    envs = np.stack([env[n] for n in env.dtype.names[1:]], -1) if len(env) else None
    states = ep.states()  # (steps + 1, N, 8)
    for k, sid in enumerate(ep.ships):
        sa, co = ep.per_ship["sailing_action"][sid], ep.per_ship["control"][sid]
        rw = ep.per_ship["reward"][sid]
        n = min(len(sa), len(co), len(rw), len(states), len(envs) if envs is not None else 0)
        if n < 2:
            continue
        st = states[:n, k]
        target = np.stack([sa["target_speed"][:n], sa["target_heading"][:n]], -1)
        command = np.stack([co["rudder_cmd"][:n], co["propeller_cmd"][:n]], -1)
        # step k -> k+1: sailing at k, free (not moored) through the step
        keep = (rw["active"][:n - 1] > 0) & (co["mooring"][1:n] <= 0.0)
        idx = np.flatnonzero(keep)
        if not len(idx):
            continue
        nxt = np.minimum(idx + 2, n - 1)
        yield _vessel(info["vessels"][k]), {
            "state": st[idx], "next_state": st[idx + 1], "target": target[idx + 1],
            "next_target": target[nxt], "command": command[idx + 1],
            "environment": envs[idx], "next_environment": envs[idx + 1]}


def _check(ep: Episode) -> str | None:
    """Why an episode cannot give Control transitions, or None."""
    info = ep.info
    if info.get("schema_version") != SCHEMA_VERSION:
        return (f"schema version {info.get('schema_version')}, this version reads "
                f"{SCHEMA_VERSION}; re-record it with this version")
    if "vessels" not in info or "step_period" not in info:
        return ("recorded by an earlier version that did not list its vessels; re-record "
                "it with 'ilfas-cosim run'")
    if not ep.ships or not all(ep.topics.get(f"/ships/{s}/control") for s in ep.ships):
        return "it has no /ships/<id>/control topics (no Control commands recorded)"
    if not ep.topics.get("/environment"):
        return "it has no /environment topic"
    return None


@dataclass
class ControlDataset:
    """Control transitions of many recordings, column arrays of :data:`FIELDS` plus the
    ship's ``vessel`` (an index into ``vessels``) and ``episode`` (an index into
    ``sources``, for the validation split)."""

    arrays: dict[str, np.ndarray]
    vessels: list[Vessel]
    sources: list[Source]
    step_period: float
    seen: int  # transitions read, before the reservoir's limit

    def __len__(self) -> int:
        return len(self.arrays["vessel"])

    @property
    def used(self) -> list[Source]:
        return [s for s in self.sources if not s.skipped]

    def split(self, validation: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Transition indices for training and validation, held out by whole episodes."""
        episodes = np.unique(self.arrays["episode"])
        rng = np.random.default_rng(seed)
        n_val = int(round(validation * len(episodes)))
        if validation > 0 and len(episodes) > 1:
            n_val = min(max(n_val, 1), len(episodes) - 1)
        else:
            n_val = 0
        held = rng.choice(episodes, n_val, replace=False)
        is_val = np.isin(self.arrays["episode"], held)
        return np.flatnonzero(~is_val), np.flatnonzero(is_val)

    def provenance(self) -> dict:
        """What the model was trained from: files, hashes, controls, plug-ins (JSON)."""
        controls = {json.dumps(s.control, sort_keys=True) for s in self.used}
        return {"files": [{k: v for k, v in vars(s).items()} for s in self.sources],
                "transitions": len(self), "transitions_read": self.seen,
                "step_period": self.step_period,
                "environments": sorted({s.environment for s in self.used}),
                "controls": [json.loads(c) for c in sorted(controls)],
                "seeds": sorted({s.seed for s in self.used if s.seed is not None})}


def load_dataset(paths: Iterable[Path], limit: int = 1_000_000, seed: int = 0,
                 report: Callable[[str], None] | None = None) -> ControlDataset:
    """Read ``paths`` one by one into a :class:`ControlDataset`; ``report(line)`` hears a
    line per file. Raises :class:`DatasetError` when no transition is usable."""
    report = report or (lambda line: None)
    sample = _Reservoir(limit, np.random.default_rng(seed))
    vessels: list[Vessel] = []
    keys: dict[tuple, int] = {}
    sources: list[Source] = []
    period = None
    for path in paths:
        src = Source(str(path))
        sources.append(src)
        try:
            ep = read_episode(path)
        except RecordingError as e:
            src.skipped = str(e).removeprefix(f"recording {path} ").removeprefix(
                f"{path} ").removeprefix("is ")
            report(src.line())
            continue
        except Exception as e:  # noqa: BLE001 - a file broken in a way mcap did not foresee
            src.skipped = f"unreadable ({type(e).__name__}: {str(e)[:80]})"
            report(src.line())
            continue
        src.skipped = _check(ep)
        step = ep.info.get("step_period")
        if src.skipped is None and period is not None and abs(step - period) > 1e-9:
            src.skipped = (f"recorded every {step:g} s, the others every {period:g} s; a "
                           "Control learns at one rate: retrain from one rate at a time")
        if src.skipped:
            report(src.line())
            continue
        period = float(step)
        src.sha256, src.complete = file_hash(path), ep.complete
        src.case, src.seed = ep.info.get("case", ""), ep.info.get("seed")
        src.control = ep.info.get("control", {})
        config = json.loads(ep.attachments.get("config.json", b"{}") or b"{}")
        src.environment = Path(config.get("environment", {}).get("fmu", "")).name
        episode = len(sources) - 1
        for vessel, tr in episode_transitions(ep):
            key = (vessel.name, json.dumps(vessel.parameters, sort_keys=True))
            if key not in keys:
                keys[key] = len(vessels)
                vessels.append(vessel)
            m = len(tr["state"])
            block = {**{k: tr[k].astype(np.float32) for k in FIELDS},
                     "vessel": np.full(m, keys[key], np.int32),
                     "episode": np.full(m, episode, np.int32)}
            src.transitions += m
            sample.add(block)
        if not src.transitions:
            src.skipped = "no step where a ship sails free (all moored or ended)"
        report(src.line())
    data = ControlDataset(sample.joined(), vessels, sources, period or 0.0, sample.seen)
    if not len(data):
        raise DatasetError(f"no usable Control transitions in {len(sources)} file(s); record "
                           "episodes with 'ilfas-cosim run --case NAME' first")
    return data


class _Reservoir:
    """A uniform sample of at most ``limit`` rows of all rows seen (Algorithm R, a block at a
    time). Blocks are joined once, when the sample fills or at the end, not per file."""

    def __init__(self, limit: int, rng: np.random.Generator) -> None:
        self.limit, self.rng = limit, rng
        self.blocks: list[dict[str, np.ndarray]] = []
        self.arrays: dict[str, np.ndarray] | None = None
        self.kept = self.seen = 0

    def add(self, block: dict[str, np.ndarray]) -> None:
        m = len(block["vessel"])
        room = max(0, min(m, self.limit - self.kept))
        if room:
            self.blocks.append({k: v[:room] for k, v in block.items()})
            self.kept += room
        if room < m:
            arrays = self.joined()
            index = self.seen + room + np.arange(m - room)  # each row's place in the stream
            slot = (self.rng.random(m - room) * (index + 1)).astype(np.int64)
            take = slot < self.limit
            for k in arrays:
                arrays[k][slot[take]] = block[k][room:][take]
        self.seen += m

    def joined(self) -> dict[str, np.ndarray]:
        if self.blocks:
            parts = ([self.arrays] if self.arrays is not None else []) + self.blocks
            self.arrays = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
            self.blocks = []
        if self.arrays is None:
            self.arrays = {**{k: np.zeros((0, w), np.float32) for k, w in FIELDS.items()},
                           "vessel": np.zeros(0, np.int32), "episode": np.zeros(0, np.int32)}
        return self.arrays
