"""``eval --suite encounters``: its 500 episodes' wall time on 2 workers, and the judge's cost.

The encounter suite is meant to be run after every training change, so it must stay cheap:
the target is 5 minutes for its 500 episodes on 2 cores. Measured as a user runs it
(:func:`.evaluate_suite`, two worker processes, each sailing its episodes on the vector
env), for the shipped weights (network inference each decision) and for ``keep`` (the
simulation alone). The COLREG judge runs once per finished episode; its cost per episode
is timed apart on real tracks, so its share of the suite shows.
"""

from __future__ import annotations

import time
from dataclasses import replace

from ..cases.suite import Suite, load_suite
from ..colreg import judge
from ..config import load_config
from ..rl.suites import evaluate_suite

TARGET_SECONDS = 300.0  # for the 500 episodes, 2 workers
POLICIES = ("learned", "keep")


def _judge_cost(repeats: int = 20) -> tuple[float, int]:
    """ms per judged episode, on one episode of three targets sailed with ``keep``."""
    from ..cases.files import load_case_file
    from ..cosim.orders import KEEP
    from ..cosim.world import load_harbour
    from ..envs.tracks import TrackLog
    from ..envs.traffic import CaseTraffic

    config = load_config()
    cf = load_case_file("encounters/open_sea_3", load_harbour(config.world.map))
    traffic = CaseTraffic(cf, config)
    sim, log = traffic.sim, TrackLog()
    obs = traffic.reset(1)
    log.start(sim)
    while sim.active[0]:
        actions = traffic.neighbour_actions(obs)
        actions[0] = KEEP
        obs, _, _ = sim.step(actions)
        log.sample(sim)
    tracks = log.tracks(sim)
    sim.close()
    t0 = time.perf_counter()
    for _ in range(repeats):
        judge(tracks, config.colreg)
    return 1000.0 * (time.perf_counter() - t0) / repeats, len(tracks.time)


def _quick(suite: Suite) -> Suite:
    """A hundredth of every case's episodes (at least one): a smoke test."""
    return replace(suite, cases=tuple(replace(c, episodes=max(1, c.episodes // 100))
                                      for c in suite.cases))


def report(quick: bool = False) -> str:
    suite = load_suite("encounters")
    if quick:
        suite = _quick(suite)
    config = load_config()
    lines = [f"## `eval --suite encounters`: {suite.episodes} episodes, 2 workers", "",
             "| policy | wall s | episodes/s | decisions/s | collision-free |",
             "| --- | ---: | ---: | ---: | ---: |"]
    walls = {}
    for policy in POLICIES:
        t0 = time.perf_counter()
        r = evaluate_suite(config, suite, policy, workers=2)
        walls[policy] = wall = time.perf_counter() - t0
        decisions = sum(c["steps"] * c["episodes"] for c in r["cases"])
        lines.append(f"| {policy} | {wall:.0f} | {suite.episodes / wall:.2f} | "
                     f"{decisions / wall:,.0f} | {r['summary']['collision_free']:.0%} |")
    ms, samples = _judge_cost()
    judged = ms * suite.episodes / 1000.0 / 2  # two workers
    lines += ["", f"COLREG judge: {ms:.1f} ms per episode ({samples} samples, 3 targets), "
              f"{judged:.1f} s of the learned run's {walls['learned']:.0f} s "
              f"({judged / walls['learned']:.1%})"]
    if not quick:
        worst = max(walls.values())
        lines.append(f"target: the 500 episodes in <= {TARGET_SECONDS:.0f} s: "
                     f"{'met' if worst <= TARGET_SECONDS else 'NOT met'} "
                     f"(slowest policy {worst:.0f} s)")
    return "\n".join(lines)


if __name__ == "__main__":
    print(report())
