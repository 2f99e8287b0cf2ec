"""The experiment's design: the paper's sections, the two arms, the budgets, the figures
it quotes and the targets, and the run folders' names."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from ...errors import CosimError

SCHEMA_VERSION = 4  # 2: ILFAS's local stage (training[LOCAL], sections[..][LOCAL]);
# 3: over_training, the unseen-traffic sections on the local stage's kept weights;
# 4: Random's cap from ILFAS's steps (budget.random_factor, each run's env_steps_cap)
EVAL_SEED = 10_000  # held out: training episodes use seeds below 100_003 * workers


@dataclass(frozen=True)
class Budget:
    name: str
    seeds: tuple[int, ...]
    steps: int  # env-step cap of ILFAS's 4.2 runs; Random's is at least this
    random_factor: float  # Random's cap: this many times the seed's ILFAS steps to pass
    local_steps: int  # env-step cap of ILFAS's local stage, after 4.2
    local_keep: int  # env steps between the local stage's kept weights (judged over training)
    minutes: float  # wall-time cap of a run of ``steps``; a longer one's grows in proportion
    workers: int  # rollout processes per training run (evaluations use every core)
    rollout: int  # decisions per worker per PPO update
    episodes: int  # evaluation episodes per case and trained policy


BUDGETS = {
    "small": Budget("small", seeds=(0, 1), steps=2_048, random_factor=10.0, local_steps=2_048,
                    local_keep=1_024, minutes=5.0,
                    workers=2, rollout=256, episodes=4),
    "full": Budget("full", seeds=(0, 1, 2), steps=2_000_000, random_factor=10.0,
                   local_steps=1_500_000,
                   local_keep=250_000, minutes=600.0, workers=2, rollout=512, episodes=100),
}


@dataclass(frozen=True)
class Arm:
    """One side of the comparison: a curriculum and the stage that means "learnt"."""

    name: str  # as the paper names it
    curriculum: str
    target_stage: str  # 100 arrivals in 100 exams here is section 4.2's finish line
    local_stage: str | None = None  # trained after 4.2, from its weights


ILFAS = Arm("ILFAS", "ilfas", "dynamic_obstacles", local_stage="pass_in_waterway")
ARMS = (ILFAS, Arm("Random", "random", "random_traffic"))


@dataclass(frozen=True)
class Section:
    number: str
    title: str
    case: str


SECTIONS = (Section("4.1", "Baseline path finding", "route_only"),
            Section("4.3", "Simple Traffic 1", "inward_2"),
            Section("4.4", "Simple Traffic 2", "outward_4"),
            Section("4.5", "Complex Traffic", "complex_8"))
UNSEEN = ("4.4", "4.5")  # traffic the local stage never trains on: judged over training too

# Kim, Park & Cho (2022), section 4, as issue 8 quotes them.
PAPER = {"steps_to_pass": {"ILFAS": [3e6, 5e6], "Random": [25e6, 50e6]},
         "success": {"4.3": {"ILFAS": 0.95, "Random": 0.90},
                     "4.4": {"ILFAS": 0.70, "Random": 0.60},
                     "4.5": {"ILFAS": 0.53, "Random": 0.30}}}
TARGETS = {"steps_ratio": 10.0, "success": {"4.3": 0.99, "4.4": 0.95, "4.5": 0.90}}
MEASURES = ("success", "collisions", "timeouts", "left_map", "speed_actions", "steering_actions",
            "lane_compliance", "recreation_zone_time", "min_distance", "steps")


# The weights shipped in the package, made by the ILFAS curriculum (data/sailing.json says
# how): evaluated beside the experiment's own runs, whatever its budget.
SHIPPED_RUN = "shipped"
LOCAL = "ILFAS_local"  # ILFAS after its local stage: the policy the targets judge
PAPER_POLICY = {LOCAL: "ILFAS", "Random": "Random"}  # whose figure the paper's column shows
POLICY_LABEL = {"ILFAS": "ILFAS, global stages", LOCAL: "ILFAS, + local stage",
                "Random": "Random", SHIPPED_RUN: "ILFAS, shipped weights"}


def run_name(arm: Arm, seed: int) -> str:
    return f"{arm.curriculum}-seed{seed}"


def local_run_name(seed: int) -> str:
    return f"{run_name(ILFAS, seed)}-local"


def policy_runs(seeds: tuple[int, ...]) -> dict[str, list[str]]:
    """The run folders whose weights each evaluated policy stands for, one per seed."""
    runs = {arm.name: [run_name(arm, s) for s in seeds] for arm in ARMS}
    runs[LOCAL] = [local_run_name(s) for s in seeds]
    return runs


def load_budget(name: str, seeds: str | None = None) -> Budget:
    if name not in BUDGETS:
        raise CosimError(f"unknown --budget '{name}'; use {' or '.join(BUDGETS)}")
    budget = BUDGETS[name]
    if seeds:
        try:
            picked = tuple(int(s) for s in seeds.split(","))
        except ValueError:
            raise CosimError(f"--seeds {seeds}: write seeds as integers separated by "
                             "commas, e.g. --seeds 0,1") from None
        budget = Budget(**(asdict(budget) | {"seeds": picked}))
    return budget
