"""Curricula (paper 3.3, 4.2): stages of cases, promotion by success, replay of earlier stages.

A curriculum file (``cases/curricula/<name>.toml``)::

    name = "ilfas"
    [promotion]                  # defaults for every stage
    window = 100                 # success rate over the last N episodes of the stage ...
    threshold = 1.0              # ... at least this promotes (the paper: 100 of 100)
    replay = 0.2                 # share of episodes that replay earlier stages' cases
    replay_by = "weight"         # ... drawn by case weight, or "failures": by weight times
                                 # how often each case failed in its recent replays
    missions_by = "uniform"      # a many-mission case's training episodes draw their
                                 # mission uniformly, or "failures": by how often each
                                 # mission failed in its recent training episodes
    exams = 0.25                 # share sailed greedily as exams; if > 0 only exams count
    final_exam_after = 20        # once the last N exams passed, sit a final exam (0: never)
    [[stages]]
    name = "route"
    kind = "global"              # global (route, fixed, dynamic) or local (specific skills)
    cases = { route_only = 1.0 } # case name = weight
    [[stages]]
    name = "dynamic_obstacles"
    cases = { inward_2 = 1.0, dock_standby = 1.0 }
    window = 50                  # any promotion key may be overridden per stage
    rewards = { close_quarters = -0.5 }  # [rewards] keys in force while this stage trains
    anchor = 1.0                 # replays also imitate the weights the stage began with

:class:`.curriculum_run.CurriculumRun` deals the episodes: each is a case of the current
stage (drawn by weight) or, at the stage's replay share, a case of an earlier stage (against
catastrophic forgetting). With ``replay_by = "failures"`` a replayed case is drawn by its
weight times its recent failure rate (plus a floor), so the replays go where forgetting
shows: a local stage of departures that starts to forget how to enter replays the arrivals
more. Only the current stage's own episodes count towards promotion. With ``missions_by =
"failures"``, the same goes one level down: a training episode of a case with several own
missions (the route stage's ways in and out) is dealt the mission by its recent failure
rate, so a ship that keeps missing one berth practises that approach. Exams and finals still
draw missions uniformly: they judge the ship as it will be used. With ``exams``, that share
of them is sailed as an exam: the policy as it will be used (greedy actions), its steps
counted but not trained on, and only exams fill the promotion window. A sampling policy that
is right 98% of the time rarely strings 100 successes together, while the ship it will
become has long been ready.

A stage's ``rewards`` table overrides keys of the config's ``[rewards]`` for every episode
the stage deals, its replays and exams included: a local stage teaches its skill by what it
pays for (a stronger collision-risk term where ships pass close, a rule penalty where a
rule is the lesson) without changing what the global stages learnt under.

Replay alone did not keep what the route stage learnt: a local stage's ship came to miss
two berth approaches by 20 m and ground, and once a sampling policy never arrives there,
replaying the approach only repeats the grounding (0 of 50 replays). With ``anchor = w`` the
trainer also pulls the policy, on the states of replayed episodes, towards the policy the
stage began with (the weights that passed the earlier stages): w times KL(begin || now),
summed over the speed and heading heads. That is distillation on the ship's own states, as
in DAgger: the teacher answers where the learner actually sails. The stage's own cases are
left free to learn their skill.

With ``final_exam_after = N``, the window is not filled from the exams scattered through
training. Once the last N exams have passed (at the threshold's rate), the stage sits a
**final exam**: every episode it deals is an exam, and the trainer leaves the weights alone
(:attr:`.CurriculumRun.in_final`) until the final is decided. It deals as training does, so
at the stage's replay share it examines the earlier stages' cases too: a ship that has
forgotten them does not pass. It passes at ``threshold`` over
``window`` exams and promotes; it fails as soon as it no longer can, and training resumes
until N more exams have passed. So the weights that pass are the weights that sailed all 100
exams, and a ready ship is proven in one window of episodes instead of the four a quarter
share of exams needs.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from ..config import RewardsConfig, reward_range_error
from ..errors import ConfigError
from ..tomlcompat import read_toml
from .files import cases_dir, find_case_file

KINDS = ("global", "local")


@dataclass(frozen=True)
class Stage:
    name: str
    kind: str
    cases: dict[str, float]  # case name -> weight
    window: int
    threshold: float
    replay: float
    max_episodes: int | None = None  # give up (and promote) after this many, if set
    exams: float = 0.0  # share of the stage's episodes sailed as greedy exams
    replay_by: str = "weight"  # or "failures": weight x recent failure rate of the case
    final_exam_after: int = 0  # passed exams in a row that start a final exam (0: never)
    missions_by: str = "uniform"  # or "failures": a training episode's own mission by the
    # recent failure rate of each
    rewards: dict[str, float] = field(default_factory=dict)  # [rewards] keys in force while
    # the stage trains
    anchor: float = 0.0  # weight of KL(stage-start policy || policy) on replayed episodes
    teacher: str | None = None  # a scripted pilot (TEACHERS) whose orders the stage's own
    imitation: float = 0.0  # episodes are also taught, with this weight: -log π(teacher's)


@dataclass(frozen=True)
class Curriculum:
    name: str
    description: str
    stages: tuple[Stage, ...]
    source: Path | None = None

    def case_names(self) -> list[str]:
        return sorted({c for s in self.stages for c in s.cases})

    def stage_index(self, name: str, option: str) -> int:
        """The place of stage ``name``; one ConfigError line naming ``option`` (the flag
        or field that gave it) and the stages there are, if it has none of that name."""
        names = [s.name for s in self.stages]
        if name not in names:
            raise ConfigError(f"{option}: the curriculum {self.name} has no stage "
                              f"'{name}'; stages: {', '.join(names)}")
        return names.index(name)

    def digest(self) -> str:
        """SHA-256 of what deals the episodes (stages, cases, promotion), not of the file's
        wording: a checkpoint resumes only under the curriculum it began with."""
        stages = [asdict(s) for s in self.stages]
        for s in stages:  # a key at its default leaves the digest as it was before the key
            if s["missions_by"] == "uniform":
                del s["missions_by"]
            if not s["rewards"]:
                del s["rewards"]
            if s["anchor"] == 0.0:
                del s["anchor"]
            if s["teacher"] is None:
                del s["teacher"], s["imitation"]
        return hashlib.sha256(json.dumps(stages, sort_keys=True).encode()).hexdigest()


def curricula_dir() -> Path:
    return cases_dir() / "curricula"


def list_curricula() -> list[Path]:
    return sorted(curricula_dir().glob("*.toml"))


def find_curriculum(name: str | Path) -> Path:
    p = Path(name)
    if p.suffix == ".toml" and p.is_file():
        return p
    candidate = curricula_dir() / f"{name}.toml"
    if candidate.is_file():
        return candidate
    known = [c.stem for c in list_curricula()]
    raise ConfigError(f"no curriculum named '{name}' (looked for {candidate}); known: "
                      f"{', '.join(known)}, or give a path to a .toml file")


_PROMOTION = {"window": 100, "threshold": 1.0, "replay": 0.2, "max_episodes": None,
              "exams": 0.0, "final_exam_after": 0, "anchor": 0.0}
PROMOTION_KEYS = ("replay_by", "missions_by", *_PROMOTION)  # what [promotion] or a stage
# may set
REPLAY_BY = ("weight", "failures")
TEACHERS = ("colreg",)  # the pilots a stage may imitate (teach-student, as Control learns)
MISSIONS_BY = ("uniform", "failures")


def _missions_by(path: Path, table: dict, where: str, base: str) -> str:
    v = table.get("missions_by", base)
    if v not in MISSIONS_BY:
        raise ConfigError(f"{path}: {where}.missions_by must be 'uniform' or 'failures', "
                          f"got {v!r}")
    return v


def _replay_by(path: Path, table: dict, where: str, base: str) -> str:
    v = table.get("replay_by", base)
    if v not in REPLAY_BY:
        raise ConfigError(f"{path}: {where}.replay_by must be 'weight' or 'failures', got {v!r}")
    return v


def _rewards(path: Path, table: dict, where: str) -> dict[str, float]:
    """A stage's ``rewards`` overrides, checked as the config's ``[rewards]`` is."""
    v = table.get("rewards", {})
    if not isinstance(v, dict):
        raise ConfigError(f"{path}: {where}.rewards must be a table of [rewards] keys, e.g. "
                          "rewards = { close_quarters = -0.5 }")
    # arrival_radius says what arriving is, and so what promotes: that stays the config's
    known = [f.name for f in fields(RewardsConfig) if f.name != "arrival_radius"]
    for key, x in v.items():
        if key == "arrival_radius":
            raise ConfigError(f"{path}: {where}.rewards: arrival_radius decides what counts as "
                              "an arrival, for every stage alike; set it in the config's "
                              "[rewards]")
        if key not in known:
            raise ConfigError(f"{path}: {where}.rewards: unknown key {key!r}; known: "
                              f"{', '.join(known)}")
        if not isinstance(x, (int, float)) or isinstance(x, bool) or not math.isfinite(x):
            raise ConfigError(f"{path}: {where}.rewards.{key} must be a number, got {x!r}")
        problem = reward_range_error(key, float(x))
        if problem:
            raise ConfigError(f"{path}: {where}.rewards.{key} {problem}, got {x!r}")
    return {k: float(x) for k, x in v.items()}


def _teacher(path: Path, table: dict, where: str) -> tuple[str | None, float]:
    """A stage's ``teacher`` and the weight of imitating it (1 unless ``imitation`` says)."""
    teacher, weight = table.get("teacher"), table.get("imitation")
    if teacher is None:
        if weight is not None:
            raise ConfigError(f"{path}: {where}.imitation needs a teacher, e.g. "
                              f"teacher = \"{TEACHERS[0]}\"")
        return None, 0.0
    if teacher not in TEACHERS:
        raise ConfigError(f"{path}: {where}.teacher must be one of {', '.join(TEACHERS)} "
                          f"(a scripted pilot), got {teacher!r}")
    weight = 1.0 if weight is None else weight
    if not isinstance(weight, (int, float)) or isinstance(weight, bool) \
            or not math.isfinite(weight) or weight <= 0:
        raise ConfigError(f"{path}: {where}.imitation must be a number > 0, got {weight!r}")
    return teacher, float(weight)


def _promotion(path: Path, table: dict, where: str, base: dict) -> dict:
    out = dict(base)
    for key in _PROMOTION:
        if key not in table:
            continue
        v = table[key]
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise ConfigError(f"{path}: {where}.{key} must be a number, got {v!r}")
        out[key] = v
    if not (isinstance(out["window"], int) and out["window"] >= 1):
        raise ConfigError(f"{path}: {where}.window must be a whole number >= 1")
    if not 0 < out["threshold"] <= 1:
        raise ConfigError(f"{path}: {where}.threshold must be in (0, 1] (a success rate)")
    if not 0 <= out["replay"] < 1:
        raise ConfigError(f"{path}: {where}.replay must be in [0, 1) (a share of episodes)")
    if not 0 <= out["exams"] < 1:
        raise ConfigError(f"{path}: {where}.exams must be in [0, 1) (a share of episodes)")
    if not out["anchor"] >= 0:
        raise ConfigError(f"{path}: {where}.anchor must be >= 0 (0: replays are not anchored)")
    fa = out["final_exam_after"]
    if not (isinstance(fa, int) and fa >= 0):
        raise ConfigError(f"{path}: {where}.final_exam_after must be a whole number >= 0 "
                          "(0: no final exam)")
    me = out["max_episodes"]
    if me is not None and not (isinstance(me, int) and me >= out["window"]):
        raise ConfigError(f"{path}: {where}.max_episodes must be a whole number >= window")
    return out


def load_curriculum(name: str | Path, check_cases: bool = True) -> Curriculum:
    """Read a curriculum; every problem is one ConfigError line naming file and field."""
    path = find_curriculum(name)
    data = read_toml(path, "curriculum")
    unknown = set(data) - {"name", "description", "promotion", "stages"}
    if unknown:
        raise ConfigError(f"{path}: unknown field(s) {', '.join(sorted(unknown))}; a curriculum "
                          "has name, description, [promotion], [[stages]]")
    promotion = data.get("promotion", {})
    if not isinstance(promotion, dict):
        raise ConfigError(f"{path}: promotion must be a table: [promotion] with window, "
                          "threshold, replay, replay_by, exams, max_episodes")
    extra = set(promotion) - set(PROMOTION_KEYS)
    if extra:
        raise ConfigError(f"{path}: promotion: unknown field(s) {', '.join(sorted(extra))}; "
                          f"known: {', '.join(PROMOTION_KEYS)}")
    base = _promotion(path, promotion, "promotion", _PROMOTION)
    base_replay_by = _replay_by(path, promotion, "promotion", "weight")
    base_missions_by = _missions_by(path, promotion, "promotion", "uniform")
    rows = data.get("stages")
    if not isinstance(rows, list) or not rows:
        raise ConfigError(f"{path}: no [[stages]]; a curriculum needs at least one stage")
    stages = []
    for k, row in enumerate(rows):
        where = f"stages[{k}]"
        if not isinstance(row, dict):
            raise ConfigError(f"{path}: {where} must be a table: [[stages]] with name, cases")
        extra = set(row) - {"name", "kind", "cases", "rewards", "teacher", "imitation",
                            *PROMOTION_KEYS}
        if extra:
            raise ConfigError(f"{path}: {where}: unknown field(s) {', '.join(sorted(extra))}")
        if not isinstance(row.get("name"), str):
            raise ConfigError(f"{path}: {where}.name: missing or not a string")
        kind = row.get("kind", "global")
        if kind not in KINDS:
            raise ConfigError(f"{path}: {where}.kind must be 'global' or 'local', got {kind!r}")
        cases = row.get("cases")
        if not isinstance(cases, dict) or not cases:
            raise ConfigError(f"{path}: {where}.cases must be a table of case = weight, e.g. "
                              "cases = { inward_2 = 1.0 }")
        for case, w in cases.items():
            if not isinstance(w, (int, float)) or isinstance(w, bool) or not w > 0:
                raise ConfigError(f"{path}: {where}.cases.{case}: weight must be > 0")
            if check_cases:
                try:
                    find_case_file(case)
                except ConfigError as e:
                    raise ConfigError(f"{path}: {where}.cases: {e}") from None
        p = _promotion(path, row, where, base)
        stages.append(Stage(row["name"], kind, {c: float(w) for c, w in cases.items()},
                            int(p["window"]), float(p["threshold"]), float(p["replay"]),
                            p["max_episodes"], float(p["exams"]),
                            _replay_by(path, row, where, base_replay_by),
                            int(p["final_exam_after"]),
                            _missions_by(path, row, where, base_missions_by),
                            _rewards(path, row, where), float(p["anchor"]),
                            *_teacher(path, row, where)))
    names = [st.name for st in stages]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ConfigError(f"{path}: stage name(s) {', '.join(twice)} used twice; --until and "
                          "--from-stage name a stage, so name every stage apart")
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            raise ConfigError(f"{path}: {key} must be a string, got {data[key]!r}")
    return Curriculum(data.get("name", path.stem), data.get("description", ""), tuple(stages),
                      path)
