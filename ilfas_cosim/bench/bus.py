"""Decision steps per second of a case in one process vs over zenoh, with and without
recording, in one run (``ilfas-cosim bench bus``).

- in-process: simulator, orchestrator, own-ship policy and scripted follower in one process;
- zenoh: ``ilfas-cosim run``'s four processes in lockstep over loopback;
- recording: the MCAP recorder (its writer process) on or off.

Steps per second are measured inside the episodes (process start-up excluded). Rounds
alternate between the four set-ups so noise on this shared machine hits all alike; medians.
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path

from ..cases.model import load_case_file
from ..cases.traffic import CaseTraffic
from ..config import load_config
from ..cosim.world import load_harbour
from ..episodes import LocalAgents, run_episode
from ..launcher import launch
from ..recording.recorder import Recorder

CASE = "inward_2"
TARGET_BUS_SHARE = 0.5
TARGET_RECORDING_COST = 0.10


def _in_process(config, record: bool, folder: Path) -> float:
    harbour = load_harbour(config.world.map)
    traffic = CaseTraffic(load_case_file(CASE, harbour), config, harbour)
    recorder = Recorder(folder, "bench-inproc") if record else None
    try:
        s = run_episode(traffic, LocalAgents(traffic), 0, 0, recorder)
    finally:
        if recorder is not None:
            recorder.close()
        traffic.sim.close()
    return s.steps / s.wall_time


def _over_bus(config, config_path: Path, record: bool) -> float:
    status, summaries = launch(config, str(config_path), CASE, 1, 0, "scripted",
                               record=record, quiet=True)
    if status != 0 or not summaries:
        raise RuntimeError(f"the bus run failed (status {status})")
    s = summaries[0]
    return s["steps"] / s["wall_time"]


def report(quick: bool = False) -> str:
    rounds, max_time = (1, 300.0) if quick else (3, 900.0)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = folder / "config.toml"
        path.write_text(f'[simulation]\nmax_time = {max_time}\n[recording]\n'
                        f'dir = "{folder / "rec"}"\n')
        config = load_config(path)
        samples: dict[str, list[float]] = {k: [] for k in
                                           ("in-process", "in-process + recording", "zenoh",
                                            "zenoh + recording")}
        _in_process(config, False, folder / "rec")  # warm-up: caches, FMU extraction
        for _ in range(rounds):
            samples["in-process"].append(_in_process(config, False, folder / "rec"))
            samples["zenoh"].append(_over_bus(config, path, False))
            samples["in-process + recording"].append(_in_process(config, True, folder / "rec"))
            samples["zenoh + recording"].append(_over_bus(config, path, True))
    med = {k: statistics.median(v) for k, v in samples.items()}
    share = med["zenoh"] / med["in-process"]
    cost_in = 1 - med["in-process + recording"] / med["in-process"]
    cost_bus = 1 - med["zenoh + recording"] / med["zenoh"]
    lines = [f"## {CASE}: in one process vs over zenoh, recording on and off", "",
             f"- zenoh / in-process: {share:.0%} of the steps/s (target >= "
             f"{TARGET_BUS_SHARE:.0%}: {'met' if share >= TARGET_BUS_SHARE else 'NOT met'})",
             f"- recording costs {cost_in:.0%} in-process, {cost_bus:.0%} over zenoh (target "
             f"<= {TARGET_RECORDING_COST:.0%}: "
             f"{'met' if max(cost_in, cost_bus) <= TARGET_RECORDING_COST else 'NOT met'})", "",
             "| set-up | decision steps/s | us per step |", "| --- | ---: | ---: |"]
    for k, v in med.items():
        lines.append(f"| {k} | {v:,.0f} | {1e6 / v:,.0f} |")
    lines.append(f"({rounds} round(s) of one {max_time:.0f} s episode each; medians)")
    return "\n".join(lines)


if __name__ == "__main__":
    print(report())
