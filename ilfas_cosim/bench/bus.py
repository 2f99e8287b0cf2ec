"""Decision steps per second of a case in one process vs over zenoh, with and without
recording, in one run (``ilfas-cosim bench bus``).

- in-process: simulator, orchestrator, own-ship policy and scripted follower in one process;
- zenoh: ``ilfas-cosim run``'s four processes in lockstep over loopback, one episode;
- zenoh, N in flight: ``run --parallel N``, 2N episodes, N at a time in rounds that carry
  every episode in flight (steps/s of all of them together);
- recording: the MCAP recorder (its writer process) on or off;
- zenoh floor: the same lockstep with no work at all — the simulator's message out, one
  answer back from each of the two node processes — i.e. what the bus itself costs here, and
  so the best share of in-process speed any lockstep over it can reach.

Steps per second are measured inside the episodes (process start-up excluded). Rounds
alternate between the four set-ups so noise on this shared machine hits all alike; medians.
"""

from __future__ import annotations

import multiprocessing
import statistics
import tempfile
import threading
import time
from multiprocessing.synchronize import Event
from pathlib import Path

import zenoh

from ..bus.session import free_port, open_session
from ..cases.files import load_case_file
from ..config import Config, load_config
from ..cosim.world import load_harbour
from ..envs.traffic import CaseTraffic
from ..episodes import LocalAgents, run_episode
from ..launcher import launch
from ..recording.recorder import Recorder

CASE = "inward_2"
TARGET_BUS_SHARE = 0.5
TARGET_PARALLEL_SHARE = 0.85
PARALLEL = 16  # episodes in flight for the batched rows (two groups of 8)
TARGET_RECORDING_COST = 0.10


def _in_process(config: Config, record: bool, folder: Path) -> tuple[float, float]:
    """Steps/s, and CPU us per step: the simulation's plus, recording, the writer's."""
    harbour = load_harbour(config.world.map)
    traffic = CaseTraffic(load_case_file(CASE, harbour), config)
    recorder = Recorder(folder, "bench-inproc") if record else None
    try:
        cpu = time.process_time()
        s = run_episode(traffic, LocalAgents(traffic), 0, 0, recorder)
        cpu = time.process_time() - cpu + (recorder.writer_cpu if recorder else 0.0)
    finally:
        if recorder is not None:
            recorder.close()
        traffic.sim.close()
    return s.steps / s.wall_time, cpu / s.steps * 1e6


def _over_bus(config: Config, config_path: Path, record: bool, live: bool = False,
              parallel: int = 1) -> float:
    """Decision steps/s over the bus: of the one episode, or of all 2N with N in flight
    (from the first episode's start to the last one's end)."""
    episodes = 1 if parallel == 1 else 2 * parallel
    status, summaries = launch(config, str(config_path), CASE, episodes, 0, "scripted",
                               record=record, quiet=True, parallel=parallel,
                               live=("127.0.0.1", free_port()) if live else None)
    if status != 0 or len(summaries) != episodes:
        raise RuntimeError(f"the bus run failed (status {status})")
    if parallel == 1:
        return summaries[0]["steps"] / summaries[0]["wall_time"]
    return sum(s["steps"] for s in summaries) / max(s["elapsed"] for s in summaries)


TARGET_LIVE_COST = 0.10  # run --live against run, recording on in both
OBS_BYTES, ACT_BYTES = 2_100, 300  # inward_2's step message and an answer, as encoded


def _echo(endpoint: str, name: str, ready: Event) -> None:
    """A node that does nothing: answers every message at once."""
    session = open_session([], [endpoint])
    pub = session.declare_publisher(f"floor/ans/{name}", express=True,
                                    congestion_control=zenoh.CongestionControl.BLOCK)
    done = threading.Event()

    def on(sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        if data == b"stop":
            done.set()
        else:
            pub.put(data[:4] + bytes(ACT_BYTES))

    sub = session.declare_subscriber("floor/obs", on)
    ready.set()
    done.wait(120)
    del sub
    session.close()


def _floor(answers: int, rounds: int) -> float:
    """us per lockstep round with ``answers`` echo processes."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = open_session([endpoint], [])
    got: set[str] = set()
    cond = threading.Condition()

    def on(sample: zenoh.Sample) -> None:
        with cond:
            got.add(str(sample.key_expr))
            cond.notify_all()

    sub = session.declare_subscriber("floor/ans/*", on)
    pub = session.declare_publisher("floor/obs", express=True,
                                    congestion_control=zenoh.CongestionControl.BLOCK)
    ctx = multiprocessing.get_context("spawn")
    ready = [ctx.Event() for _ in range(answers)]
    procs = [ctx.Process(target=_echo, args=(endpoint, f"n{i}", r), daemon=True)
             for i, r in enumerate(ready)]
    for p in procs:
        p.start()
    try:
        for r in ready:
            r.wait(60)
        time.sleep(0.5)  # let the subscriptions reach us
        payload = bytes(OBS_BYTES)

        def lockstep(n: int) -> float:
            t0 = time.perf_counter()
            for k in range(n):
                with cond:
                    got.clear()
                pub.put(k.to_bytes(4, "little") + payload)
                with cond:
                    if not cond.wait_for(lambda: len(got) == answers, timeout=10):
                        raise RuntimeError("an echo node did not answer")
            return (time.perf_counter() - t0) / n * 1e6

        lockstep(100)
        return lockstep(rounds)
    finally:
        pub.put(b"stop")
        for p in procs:
            p.join(10)
        del sub
        session.close()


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
                                            "zenoh + recording", "zenoh + recording + live",
                                            f"zenoh, {PARALLEL} in flight",
                                            f"zenoh, {PARALLEL} in flight + recording",
                                            "zenoh floor")}
        cpu: dict[bool, list[float]] = {False: [], True: []}  # in-process, CPU us per step
        _in_process(config, False, folder / "rec")  # warm-up: caches, FMU extraction
        for _ in range(rounds):
            for record, key in ((False, "in-process"), (True, "in-process + recording")):
                rate, us = _in_process(config, record, folder / "rec")
                samples[key].append(rate)
                cpu[record].append(us)
            samples["zenoh"].append(_over_bus(config, path, False))
            samples["zenoh + recording"].append(_over_bus(config, path, True))
            samples["zenoh + recording + live"].append(_over_bus(config, path, True, True))
            samples[f"zenoh, {PARALLEL} in flight"].append(
                _over_bus(config, path, False, parallel=PARALLEL))
            samples[f"zenoh, {PARALLEL} in flight + recording"].append(
                _over_bus(config, path, True, parallel=PARALLEL))
            samples["zenoh floor"].append(1e6 / _floor(2, 500 if quick else 2000))
    med = {k: statistics.median(v) for k, v in samples.items()}
    share = med["zenoh"] / med["in-process"]
    flight = med[f"zenoh, {PARALLEL} in flight"] / med["in-process"]
    flight_rec = med[f"zenoh, {PARALLEL} in flight + recording"] / med["in-process + recording"]
    floor_us = 1e6 / med["zenoh floor"]
    best = (1e6 / med["in-process"]) / (1e6 / med["in-process"] + floor_us)
    cost_in = 1 - med["in-process + recording"] / med["in-process"]
    cost_bus = 1 - med["zenoh + recording"] / med["zenoh"]
    cost_live = 1 - med["zenoh + recording + live"] / med["zenoh + recording"]
    cpu_plain, cpu_rec = statistics.median(cpu[False]), statistics.median(cpu[True])
    lines = [f"## {CASE}: in one process vs over zenoh, recording on and off", "",
             f"- zenoh / in-process: {share:.0%} of the steps/s (target >= "
             f"{TARGET_BUS_SHARE:.0%}: {'met' if share >= TARGET_BUS_SHARE else 'NOT met'})",
             f"- zenoh with {PARALLEL} episodes in flight (run --parallel {PARALLEL}) / "
             f"in-process: {flight:.0%}; with recording on in both: {flight_rec:.0%} (target "
             f">= {TARGET_PARALLEL_SHARE:.0%}: "
             f"{'met' if min(flight, flight_rec) >= TARGET_PARALLEL_SHARE else 'NOT met'})",
             f"- the bus alone (zenoh floor, an empty lockstep round) costs {floor_us:,.0f} us "
             f"per step: with nodes that took no time at all, zenoh could reach at most "
             f"{best:.0%} of in-process here",
             f"- recording costs {cost_in:.0%} in-process, {cost_bus:.0%} over zenoh (target "
             f"<= {TARGET_RECORDING_COST:.0%}: "
             f"{'met' if max(cost_in, cost_bus) <= TARGET_RECORDING_COST else 'NOT met'})",
             f"- the live view (run --live, no client connected) costs {cost_live:.0%} of a "
             f"recorded run over zenoh (target <= {TARGET_LIVE_COST:.0%}: "
             f"{'met' if cost_live <= TARGET_LIVE_COST else 'NOT met'})",
             f"- recording's CPU time, which the machine's noise barely touches: "
             f"{cpu_rec / cpu_plain - 1:+.0%} per in-process step ({cpu_plain:,.0f} -> "
             f"{cpu_rec:,.0f} us, the writer process's included), work a second core "
             "can take off the simulation's hands", "",
             "| set-up | decision steps/s | us per step |", "| --- | ---: | ---: |"]
    for k, v in med.items():
        name = "zenoh floor (empty round, 2 answering processes)" if k == "zenoh floor" else k
        lines.append(f"| {name} | {v:,.0f} | {1e6 / v:,.0f} |")
    lines.append(f"({rounds} round(s) of one {max_time:.0f} s episode each; medians)")
    return "\n".join(lines)


if __name__ == "__main__":
    print(report())
