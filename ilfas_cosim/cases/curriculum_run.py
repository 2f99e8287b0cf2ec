"""A curriculum as it runs: the episodes it deals, stage by stage, and the promotions its
exams decide (the rules are :mod:`.curriculum`'s docstring). Its state is a plain dict, so
a training checkpoint resumes it exactly."""

from __future__ import annotations

from collections import deque
from collections.abc import Collection, Iterable
from dataclasses import dataclass, field

import numpy as np

from .curriculum import Curriculum, Stage

REPLAY_MEMORY = 50  # replays per case that its failure rate is judged on
REPLAY_FLOOR = 0.05  # added to every failure rate: a case that never fails still replays


def _failure_rate(seen: Collection[bool]) -> float:
    """Failures among ``seen`` outcomes, one success and one failure assumed."""
    return (len(seen) - sum(seen) + 1) / (len(seen) + 2)


@dataclass
class Episode:
    case: str
    stage: int
    replay: bool
    exam: bool = False  # sail it greedily, do not train on it; it judges promotion
    final: int = 0  # the number of the final exam it belongs to (0: none)
    mission: int | None = None  # which of the case's own missions (None: the case draws)
    rewards: dict[str, float] = field(default_factory=dict)  # the dealing stage's overrides
    anchor: float = 0.0  # a replay: the weight of its pull to the stage-start policy
    teacher: str | None = None  # the stage's own training episode: the pilot it imitates
    imitation: float = 0.0  # ... and the weight of that


@dataclass
class CurriculumRun:
    """Deals episodes stage by stage; :meth:`record` each episode's success."""

    curriculum: Curriculum
    seed: int = 0
    stage: int = 0
    episodes: int = 0
    stage_episodes: int = 0
    history: list[tuple[str, int, bool, bool]] = field(default_factory=list)  # case, stage,
    # replay, success
    promotions: list[int] = field(default_factory=list)  # episode count at each move on
    given_up: list[int] = field(default_factory=list)  # stages that moved on unpassed
    # (max_episodes), so a record can tell a promotion from a stage given up
    finals: int = 0  # final exams begun, over all stages
    in_final: bool = False  # a final exam is on: deal only exams, train nothing
    missions: dict[str, int] = field(default_factory=dict)  # case -> its own missions, for
    # missions_by = "failures" (cases not named have one)

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        self._window: deque[bool] = deque(maxlen=self.current.window)
        self._ready = self._ready_record()
        self._replays: dict[str, deque[bool]] = {}  # case -> outcomes of its last replays
        self._missions: dict[str, deque[bool]] = {}  # "case#k" -> its last training outcomes

    def state_dict(self) -> dict:
        """Everything a resumed run needs to deal on exactly as this one would have."""
        return {"stage": self.stage, "episodes": self.episodes,
                "stage_episodes": self.stage_episodes,
                "history": [list(h) for h in self.history], "promotions": list(self.promotions),
                "given_up": list(self.given_up), "window": list(self._window),
                "rng": self._rng.bit_generator.state,
                "finals": self.finals, "in_final": self.in_final, "ready": list(self._ready),
                "missions": {k: list(v) for k, v in self._missions.items()}}

    def load_state_dict(self, s: dict) -> None:
        self.stage, self.episodes = s["stage"], s["episodes"]
        self.stage_episodes = s["stage_episodes"]
        self.history = [tuple(h) for h in s["history"]]
        self.promotions = list(s["promotions"])
        self.given_up = list(s.get("given_up", []))
        self._window = deque(s["window"], maxlen=self.current.window)
        self._rng.bit_generator.state = s["rng"]
        self.finals, self.in_final = s.get("finals", 0), s.get("in_final", False)
        self._ready = self._ready_record(s.get("ready", ()))
        self._missions = {k: deque(v, maxlen=REPLAY_MEMORY)
                          for k, v in s.get("missions", {}).items()}
        self._replays = {}
        for case, _, replay, success in self.history:
            if replay:
                self._remember_replay(case, success)

    def _remember_replay(self, case: str, success: bool) -> None:
        self._replays.setdefault(case, deque(maxlen=REPLAY_MEMORY)).append(bool(success))

    def replay_failure_rate(self, case: str) -> float:
        """Failures in the case's recent replays, with one success and one failure assumed
        (so an unseen case counts as 0.5 and one bad episode is not the whole story)."""
        return _failure_rate(self._replays.get(case, ()))

    def mission_failure_rate(self, case: str, mission: int) -> float:
        """As :meth:`replay_failure_rate`, over the mission's recent training episodes."""
        return _failure_rate(self._missions.get(f"{case}#{mission}", ()))

    def _deal_mission(self, case: str) -> int | None:
        """A training episode's own mission under ``missions_by = "failures"``."""
        n = self.missions.get(case, 1)
        if self.current.missions_by != "failures" or n < 2:
            return None
        w = np.array([REPLAY_FLOOR + self.mission_failure_rate(case, k) for k in range(n)])
        return int(self._rng.choice(n, p=w / w.sum()))

    @property
    def current(self) -> Stage:
        return self.curriculum.stages[min(self.stage, len(self.curriculum.stages) - 1)]

    @property
    def finished(self) -> bool:
        return self.stage >= len(self.curriculum.stages)

    @property
    def success_rate(self) -> float:
        """The share of successes in the record that decides what comes next: a final's
        exams while one is on; before it, the last ``final_exam_after`` exams that decide
        when it begins; without finals, the sliding window that promotes."""
        record = (self._ready if self.current.final_exam_after and not self.in_final
                  else self._window)
        return sum(record) / len(record) if record else 0.0

    def _draw(self, cases: dict[str, float]) -> str:
        names = list(cases)
        w = np.array([cases[n] for n in names])
        return names[int(self._rng.choice(len(names), p=w / w.sum()))]

    def start_at(self, name: str) -> None:
        """Begin at stage ``name`` as though the stages before it were passed: for a run
        that starts from weights trained on them. Their cases still replay."""
        self.stage = self.curriculum.stage_index(name, "--from-stage")
        self._new_stage()

    def _new_stage(self) -> None:
        self.stage_episodes = 0
        self.in_final = False
        self._window = deque(maxlen=self.current.window)
        self._ready = self._ready_record()

    def _ready_record(self, outcomes: Iterable[bool] = ()) -> deque[bool]:
        """The current stage's last exams outside a final, which decide when it sits one."""
        return deque(outcomes, maxlen=max(1, self.current.final_exam_after))

    def next_episode(self) -> Episode:
        """The case of the next episode (the last stage's, once finished)."""
        stage = self.current
        index = min(self.stage, len(self.curriculum.stages) - 1)
        final = self.finals if self.in_final else 0  # a final's episodes are all exams
        if index > 0 and not self.finished and self._rng.random() < stage.replay:
            earlier: dict[str, float] = {}
            for s in self.curriculum.stages[:index]:
                for c, w in s.cases.items():
                    earlier[c] = earlier.get(c, 0.0) + w
            if stage.replay_by == "failures":
                earlier = {c: w * (REPLAY_FLOOR + self.replay_failure_rate(c))
                           for c, w in earlier.items()}
            case = self._draw(earlier)
            return Episode(case, index, True, bool(final), final,
                           None if final else self._deal_mission(case), stage.rewards,
                           stage.anchor)
        if final:
            return Episode(self._draw(stage.cases), index, False, True, final,
                           rewards=stage.rewards)
        exam = not self.finished and stage.exams > 0 and self._rng.random() < stage.exams
        case = self._draw(stage.cases)
        return Episode(case, index, False, bool(exam), 0,
                       None if exam else self._deal_mission(case), stage.rewards,
                       teacher=None if exam else stage.teacher,
                       imitation=0.0 if exam else stage.imitation)

    def record(self, episode: Episode, success: bool) -> bool:
        """Count an episode; True when it moved the run to the next stage: promoted, or
        given up at the stage's ``max_episodes`` (then the stage is in ``given_up``)."""
        self.episodes += 1
        self.history.append((episode.case, episode.stage, episode.replay, bool(success)))
        if episode.replay:
            self._remember_replay(episode.case, success)
        if episode.mission is not None:
            self._missions.setdefault(f"{episode.case}#{episode.mission}",
                                      deque(maxlen=REPLAY_MEMORY)).append(bool(success))
        in_final = self.in_final and episode.final == self.finals
        if (episode.replay and not in_final) or self.finished or episode.stage != self.stage:
            return False
        self.stage_episodes += 1
        stage = self.current
        if stage.final_exam_after == 0:
            if stage.exams == 0 or episode.exam:
                self._window.append(bool(success))
        elif self.in_final:
            if in_final:  # the stage's own cases and the replayed earlier ones alike
                self._window.append(bool(success))
                failures = len(self._window) - sum(self._window)
                if failures > stage.window * (1 - stage.threshold) + 1e-9:
                    self.in_final = False  # failed: back to training, N more passes to retry
                    self._window.clear()
                    self._ready.clear()
        elif episode.final == 0 and (stage.exams == 0 or episode.exam):
            self._ready.append(bool(success))
            if (len(self._ready) == stage.final_exam_after
                    and sum(self._ready) >= stage.threshold * len(self._ready) - 1e-9):
                self.in_final = True
                self.finals += 1
                self._window.clear()
        full = len(self._window) == stage.window
        give_up = stage.max_episodes is not None and self.stage_episodes >= stage.max_episodes
        passed = full and sum(self._window) >= stage.threshold * stage.window - 1e-9
        if passed or give_up:
            if not passed:
                self.given_up.append(self.stage)
            self.stage += 1
            self.promotions.append(self.episodes)
            self._new_stage()
            return True
        return False
