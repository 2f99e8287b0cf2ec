"""Full Sailing decision steps per second: FMUs, LiDAR, tracking, observations, rewards.

One decision = one ``HarbourSim.step``: ten 0.1 s communication steps of every hull, its
autopilot and the environment FMU (the bench pins 1 s decisions so that its figures compare
across versions; the default 3 s decision runs thirty), then geometry, LiDAR, AIS tracking,
observations, rules, rewards and ends for every ship. Ships take random Sailing actions
(seeded). Rounds of each size are interleaved so noise on this shared machine hits all sizes
alike; medians reported.
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass

import numpy as np

from ..config import load_config
from ..cosim.scenario import Scenario, ShipSpec, load_scenario
from ..cosim.world import load_harbour
from ..envs.harbour import HarbourSim
from ..fmi.presets import get_preset

TARGET_STEPS_PER_S = 1000.0
BENCH_DECISION_PERIOD = 1.0  # s
TOP_LEVEL = ("FMUs", "hull", "ends", "rule", "observe")  # phases that do not contain others
RING_CENTRE = (-800.0, 0.0)  # open water south of the breakwaters


def ring_traffic(n: int) -> Scenario:
    """``n`` ships on a 450 m ring in the outer harbour, half of them circling each way, so
    every ship has neighbours in LiDAR range and crossing traffic to track."""
    ships = []
    presets = ["autonomous_ship", "ferry", "fishing_boat", "tug", "yacht"]
    for k in range(n):
        a = 2 * math.pi * k / n
        north = RING_CENTRE[0] + 450.0 * math.cos(a)
        east = RING_CENTRE[1] + 450.0 * math.sin(a)
        heading = a + (math.pi / 2 if k % 2 == 0 else -math.pi / 2)
        vessel = get_preset(presets[k % len(presets)])
        goal = np.array([RING_CENTRE[0] - 450.0 * math.cos(a),
                         RING_CENTRE[1] - 450.0 * math.sin(a)])
        ships.append(ShipSpec("own" if k == 0 else f"ship_{k}", vessel,
                              (north, east, heading % (2 * math.pi)), 2.0, goal))
    return Scenario(f"ring_{n}", tuple(ships))


def _sim(scenario: Scenario | str) -> HarbourSim:
    config = load_config(overrides={"simulation": {"decision_period": BENCH_DECISION_PERIOD}})
    harbour = load_harbour(config.world.map)
    if isinstance(scenario, str):
        scenario = load_scenario(scenario, harbour)
    return HarbourSim(config, harbour, scenario)


def _decisions(sim: HarbourSim, count: int, rng: np.random.Generator) -> float:
    """Seconds per decision over ``count`` decisions (episodes restart every 200)."""
    actions = rng.integers(0, 3, (count, len(sim.ids), 2))
    t0 = time.perf_counter()
    for k in range(count):
        if k % 200 == 0:
            sim.reset(int(rng.integers(2**31)))
        sim.step(actions[k])
    return (time.perf_counter() - t0) / count


@dataclass
class Phase:
    name: str
    seconds: float


def breakdown(sim: HarbourSim, repeats: int = 300) -> list[Phase]:
    """Where one decision's time goes: each phase timed alone on the same state."""
    sim.reset(0)
    for _ in range(5):
        sim.step(np.ones((len(sim.ids), 2), int))
    st = sim.execution.states
    ex = sim.execution
    steps = sim.config.steps_per_decision
    phases = {
        "FMUs (hulls + autopilots + environment)": lambda: ex.algorithm.run(steps,
                                                                            ex.step_size),
        "hull geometry + areas (C)": lambda: sim.geometry.update(ex.environment[0],
                                                                 ex.environment[1]),
        "ends (grounding, contact, map edge)": lambda: sim._ends(sim._goal_distance()),
        "rule metrics (lanes, zone, distances)": lambda: sim.metrics.sample(ex, 0.0),
        "LiDAR (C)": sim.geometry.scan,
        "AIS tracking (filterpy)": lambda: sim.tracker.update(st[:, 0], st[:, 1], sim.rng),
        "nearest tracked ships (C)": lambda: sim.geometry.nearest(sim.tracker.estimates),
        "observe (all of Formula 1)": sim.observe,
    }
    out = []
    for name, fn in phases.items():
        t0 = time.perf_counter()
        for _ in range(repeats):
            fn()
        out.append(Phase(name, (time.perf_counter() - t0) / repeats))
    return out


TARGET_FLOOR_RATIO = 3.0  # a full decision at the default period over its physics alone


def _floor_and_vector(count: int, rounds: int, num_envs: int = 8) -> dict[str, float]:
    """Seconds per episode-decision of demo_traffic at the config's own decision period:
    the physics floor (the C kernel alone: every hull, autopilot and the environment for
    the decision period), one episode's full decision (:meth:`.SailingEpisode.step`, as
    the per-episode workers sail it, orchestrator and follower included), and the same
    in a :class:`.SailingBatch` of ``num_envs`` episodes, per episode. Interleaved."""
    from ..envs.episode import SailingEpisode
    from ..envs.vector import SailingBatch

    config = load_config()
    harbour = load_harbour(config.world.map)
    one = SailingEpisode(config, harbour, transforms=list)
    batch = SailingBatch(config, harbour, num_envs, transforms=list)
    rng = np.random.default_rng(1)
    steps = config.steps_per_decision
    samples: dict[str, list[float]] = {"floor": [], "episode": [], "vector": []}

    def restart(slot: SailingEpisode) -> None:
        slot.reset("demo_traffic", int(rng.integers(2**31)))

    try:
        restart(one)
        for s in batch.slots:
            restart(s)
        for _ in range(rounds):
            ex = one.sim.execution
            t0 = time.perf_counter()
            for _ in range(count):
                ex.algorithm.run(steps, ex.step_size)  # the kernel alone: no bookkeeping
            samples["floor"].append((time.perf_counter() - t0) / count)
            restart(one)
            t0 = time.perf_counter()
            for _ in range(count):
                *_, result = one.step(rng.integers(0, 3, (1, 2)))
                if result is not None:
                    restart(one)
            samples["episode"].append((time.perf_counter() - t0) / count)
            per = max(1, count // num_envs)
            t0 = time.perf_counter()
            for _ in range(per):
                *_, results = batch.step(rng.integers(0, 3, (num_envs, 1, 2)))
                for s, r in zip(batch.slots, results):
                    if r is not None:
                        restart(s)
            samples["vector"].append((time.perf_counter() - t0) / (per * num_envs))
    finally:
        one.close()
        batch.close()
    return {k: statistics.median(v) for k, v in samples.items()}


def floor_lines(quick: bool = False, num_envs: int = 8) -> list[str]:
    f = _floor_and_vector(40 if quick else 300, 2 if quick else 5, num_envs)
    period = load_config().simulation.decision_period
    ratio = f["vector"] / f["floor"]
    return [f"## Decision against its physics floor (demo_traffic, {period:g} s decisions, "
            "the default)", "",
            "| path | us per episode-decision | × physics floor |", "| --- | ---: | ---: |",
            f"| physics floor: the C kernel alone, same hulls, same simulated time | "
            f"{f['floor'] * 1e6:,.0f} | 1.00 |",
            f"| one episode at a time (per-episode workers) | {f['episode'] * 1e6:,.0f} | "
            f"{f['episode'] / f['floor']:.2f} |",
            f"| vector env, {num_envs} episodes in one process | {f['vector'] * 1e6:,.0f} | "
            f"{ratio:.2f} |", "",
            f"vector env: {ratio:.2f}x the floor; target <= {TARGET_FLOOR_RATIO:g}x: "
            f"{'met' if ratio <= TARGET_FLOOR_RATIO else 'NOT met'} "
            f"(one episode at a time: {f['episode'] / f['floor']:.2f}x)"]


def report(quick: bool = False) -> str:
    count, rounds = (60, 2) if quick else (400, 5)
    rng = np.random.default_rng(0)
    sims = {"demo_traffic (1 + 8)": _sim("demo_traffic")}
    sizes = (2, 4, 8, 16)
    for n in sizes:
        sims[f"ring {n}"] = _sim(ring_traffic(n))
    samples: dict[str, list[float]] = {k: [] for k in sims}
    for _ in range(rounds):
        for name, sim in sims.items():
            samples[name].append(_decisions(sim, count, rng))
    med = {k: statistics.median(v) for k, v in samples.items()}
    main = med["demo_traffic (1 + 8)"]
    lines = ["## Decision steps (one core, random Sailing actions, "
             f"{BENCH_DECISION_PERIOD:g} s decisions)", "",
             f"demo_traffic, 1 + 8 ships: {1 / main:,.0f} decision steps/s "
             f"({main * 1e6:,.0f} us each); target >= {TARGET_STEPS_PER_S:,.0f}: "
             f"{'met' if 1 / main >= TARGET_STEPS_PER_S else 'NOT met'}", "",
             "| ships | us / decision | ratio to 2 ships | us per ship |",
             "| ---: | ---: | ---: | ---: |"]
    base = med["ring 2"]
    for n in sizes:
        m = med[f"ring {n}"]
        lines.append(f"| {n} | {m * 1e6:,.0f} | {m / base:.2f} | {m * 1e6 / n:,.0f} |")
    phases = breakdown(sims["demo_traffic (1 + 8)"], repeats=100 if quick else 400)
    lines += ["", "Where the time goes (demo_traffic, each phase timed alone):", "",
              "| phase | us | share of a decision |", "| --- | ---: | ---: |"]
    for p in phases:
        lines.append(f"| {p.name} | {p.seconds * 1e6:,.0f} | {p.seconds / main:.0%} |")
    top = sum(p.seconds for p in phases if p.name.split()[0] in TOP_LEVEL)
    rest = max(main - top, 0.0)
    lines.append(f"| rest: targets, rewards, bookkeeping, resets | {rest * 1e6:,.0f} | "
                 f"{rest / main:.0%} |")
    lines.append("(observe contains LiDAR, AIS tracking and the nearest tracked ships)")
    for sim in sims.values():
        sim.close()
    lines += ["", *floor_lines(quick)]
    return "\n".join(lines)


if __name__ == "__main__":
    print(report())
