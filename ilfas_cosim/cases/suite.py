"""Suites: named lists of cases, with their episodes and seeds fixed, for ``eval --suite``.

A figure is only comparable run to run, and policy to policy, if it was sailed on the same
episodes. A suite file (``cases/suites/<name>.toml``) fixes them:

```toml
name = "imazu"
description = "The 22 Imazu situations on open sea"
seed = 1_000_000_000_000        # the first case's first seed
[[cases]]
case = "imazu/imazu_01"         # a case name (under cases/) or a path
episodes = 5                    # sailed with seeds seed, seed + 1, ... (a case may set seed)
```

Each case without its own ``seed`` takes the suite's ``seed`` plus 10,000 times its place
in the list. Suite seeds start at 10^12: training draws its episodes' seeds far below
that, so a suite never sails an episode a policy trained on (docs/training.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError
from ..tomlcompat import read_toml
from .files import cases_dir, find_case_file

SEED_STRIDE = 10_000  # seeds between the cases of a suite
TRAINING_SEEDS_BELOW = 10**12  # every suite seed is at least this


@dataclass(frozen=True)
class SuiteCase:
    case: str
    episodes: int
    seed: int


@dataclass(frozen=True)
class Suite:
    name: str
    description: str
    cases: tuple[SuiteCase, ...]
    source: Path

    @property
    def episodes(self) -> int:
        return sum(c.episodes for c in self.cases)


def suites_dir() -> Path:
    return cases_dir() / "suites"


def list_suites() -> list[str]:
    return sorted(p.stem for p in suites_dir().glob("*.toml"))


def load_suite(name: str) -> Suite:
    """A suite by name (``cases/suites/NAME.toml``) or path; one error line otherwise."""
    path = Path(name)
    if path.suffix != ".toml":
        path = suites_dir() / f"{name}.toml"
    if not path.is_file():
        raise ConfigError(f"no suite named '{name}' (looked for {path}); known suites: "
                          f"{', '.join(list_suites())}")
    data = read_toml(path, "suite")

    def fail(where: str, msg: str) -> None:
        raise ConfigError(f"{path}: {where}: {msg}")

    unknown = set(data) - {"name", "description", "seed", "cases"}
    if unknown:
        fail("top level", f"unknown field(s) {', '.join(sorted(unknown))}; a suite has name, "
                          "description, seed and [[cases]]")
    seed = data.get("seed")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < TRAINING_SEEDS_BELOW:
        fail("seed", f"must be an integer >= {TRAINING_SEEDS_BELOW:_} (clear of training's "
                     f"seeds), got {seed!r}")
    rows = data.get("cases")
    if not isinstance(rows, list) or not rows:
        fail("cases", "give at least one [[cases]] table with case and episodes")
    cases = []
    for k, row in enumerate(rows):
        where = f"cases[{k}]"
        if not isinstance(row, dict) or set(row) - {"case", "episodes", "seed"}:
            fail(where, "must be a table of case, episodes and optionally seed")
        case, episodes = row.get("case"), row.get("episodes")
        if not isinstance(case, str):
            fail(f"{where}.case", f"must be a case name or path, got {case!r}")
        try:
            find_case_file(case)
        except ConfigError as e:
            fail(f"{where}.case", str(e))
        if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
            fail(f"{where}.episodes", f"must be an integer >= 1, got {episodes!r}")
        first = row.get("seed", seed + SEED_STRIDE * k)
        if not isinstance(first, int) or isinstance(first, bool) or \
                first < TRAINING_SEEDS_BELOW:
            fail(f"{where}.seed", f"must be an integer >= {TRAINING_SEEDS_BELOW:_}, got "
                                  f"{first!r}")
        cases.append(SuiteCase(case, episodes, first))
    names = [c.case for c in cases]
    if len(set(names)) != len(names):
        fail("cases", "a case is listed twice; list it once with more episodes")
    return Suite(str(data.get("name", path.stem)), str(data.get("description", "")),
                 tuple(cases), path)
