"""``ilfas-cosim run --case NAME``: the run's nodes as separate processes on the bus.

It starts the simulator (which listens on the bus endpoint and records), the case
orchestrator and the policy process(es) of ``[bus] policies`` (by default one for every
ship; or the autonomous ship and the neighbours apart), which connect to it.
It shows live progress from the simulator's JSON lines, prints a summary per episode, and
shuts every process down: at the end, on Ctrl-C, or when one fails. Each node's log is
``recordings/<run_id>/logs/<node>.log``.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from .bus.session import AUTH_ENV, new_credentials, resolve_listen
from .config import Config
from .cosim.encounters import contact_words
from .errors import ConfigError, CosimError
from .stopping import PARENT_ENV, StopSignals

EXIT_NODE_FAILED = 3
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143  # 128 + SIGTERM, as a shell reports a process it terminated


def new_run_id(case: str) -> str:
    """``20261217-034350-inward_2-3ec9``; a case given as a path, or in a folder of cases
    (``imazu/imazu_05``), is named by its file."""
    name = Path(case).stem if str(case).endswith(".toml") else Path(case).name
    return f"{time.strftime('%Y%m%d-%H%M%S')}-{name}-{secrets.token_hex(2)}"


@dataclass
class Node:
    name: str
    proc: subprocess.Popen
    log: Path

    def last_line(self) -> str:
        try:
            lines = [ln for ln in self.log.read_text().splitlines() if ln.strip()]
        except OSError:
            return ""
        errors = [ln for ln in lines if ln.startswith("error:")]
        return (errors or lines or [""])[-1]


LOST = {"recorder_lost": "recording writer died; the episode's file was finished by the "
                         "simulator up to its last step"}


def _command(*args: str) -> list[str]:
    return [sys.executable, "-m", "ilfas_cosim", *args]


def launch(config: Config, config_path: str | None, case: str, episodes: int, seed: int,
           policy: str, record: bool = True, quiet: bool = False,
           out: TextIO | None = None, control: str | None = None,
           live: tuple[str, int] | None = None, parallel: int = 1) -> tuple[int, list[dict]]:
    """Run the case over the bus; returns (exit status, episode summaries, in the order the
    episodes ended). ``control``: a learned Control checkpoint for every ship instead of
    the PID autopilots; ``parallel``: episodes in flight at once on the simulator."""
    out = out or sys.stdout
    run_id = new_run_id(case)
    listen = resolve_listen(config.bus.listen)
    logs = _logs_folder(config, run_id)
    common = ["--run-id", run_id] + (["--config", config_path] if config_path else [])
    connect = list(dict.fromkeys([*listen, *config.bus.connect]))
    sim_args = ["--case", case, "--episodes", str(episodes), "--seed", str(seed),
                "--parallel", str(parallel), *_endpoints("--listen", listen),
                *_endpoints("--connect", config.bus.connect),
                *([] if record else ["--no-record"]),
                *(["--control", str(control)] if control else []),
                *(["--live", f"{live[0]}:{live[1]}"] if live else [])]
    specs = [("sim", _command("sim", *common, *sim_args)),
             ("orchestrator", _command("orchestrator", *common,
                                       *_endpoints("--connect", connect))),
             *((f"policy_{name}", _command("policy", *common, "--name", name, "--policy",
                                           policy, *_endpoints("--connect", connect)))
               for name in config.bus.policies)]
    nodes: list[Node] = []
    credentials = new_credentials()  # the run's own: no other process joins its bus
    env = {**os.environ, "PYTHONUNBUFFERED": "1", PARENT_ENV: str(os.getpid()),
           AUTH_ENV: str(credentials)}
    progress = _Progress(quiet, out)
    status = 0
    # the nodes run in sessions of their own: a SIGTERM to run must stop them too
    stop = StopSignals(signal.SIGTERM)
    try:
        for name, cmd in specs:  # inside the try: a stop while they start stops those started
            log = logs / f"{name}.log"
            stdout = subprocess.PIPE if name == "sim" else subprocess.DEVNULL
            fh = open(log, "w")  # noqa: SIM115 - the child writes it; closed by the OS
            nodes.append(Node(name, subprocess.Popen(cmd, stdout=stdout, stderr=fh, env=env,
                                                     text=True, start_new_session=True), log))
        sim = nodes[0]
        if not quiet:
            flight = f", {parallel} in flight" if parallel > 1 else ""
            print(f"run {run_id}: {case}, {episodes} episode(s){flight}, bus "
                  f"{', '.join(listen)}, {len(nodes)} processes (pids "
                  f"{', '.join(str(n.proc.pid) for n in nodes)})"
                  + (f", live view ws://{live[0]}:{live[1]}" if live else ""), file=out)
        for line in sim.proc.stdout:
            progress.read(line)
        if sim.proc.wait() != 0:
            status = EXIT_NODE_FAILED
    except KeyboardInterrupt:
        status = EXIT_TERMINATED if stop.received == signal.SIGTERM else EXIT_INTERRUPTED
        if not quiet:
            print("\ninterrupted: stopping the nodes (the recording in progress is kept)",
                  file=out)
    finally:
        progress.close()
        failed = _shutdown(nodes)
        shutil.rmtree(credentials.parent, ignore_errors=True)
        stop.restore()
    if status == 0 and failed:
        status = EXIT_NODE_FAILED
    if not quiet:
        _report(status, nodes, progress.summaries, logs, out)
    return status, progress.summaries


def _endpoints(flag: str, values: list[str]) -> list[str]:
    return [x for v in values for x in (flag, v)]


def _logs_folder(config: Config, run_id: str) -> Path:
    """The run's folder of node logs, made now: one that cannot be written fails before
    any node starts."""
    logs = Path(config.recording.dir) / run_id / "logs"
    try:
        logs.mkdir(parents=True, exist_ok=True)
        (logs / ".write-test").write_bytes(b"")
        (logs / ".write-test").unlink()
    except OSError as e:
        raise ConfigError(f"[recording] dir {config.recording.dir}: cannot write there "
                          f"({e.strerror or type(e).__name__}); set [recording] dir to a "
                          "folder you can write") from None
    return logs


class _Progress:
    """What the simulator prints, one JSON event a line: a bar for the oldest episode in
    flight, a summary line per episode that ends, and the summaries kept."""

    def __init__(self, quiet: bool, out: TextIO) -> None:
        self.quiet, self.out = quiet, out
        self.summaries: list[dict] = []
        self.bar, self.episode = None, None

    def read(self, line: str) -> None:
        try:
            msg = json.loads(line)
        except json.JSONDecodeError:
            return
        event = msg.get("event")
        if event == "start" and not self.quiet and self.bar is None:
            from tqdm import tqdm

            self.episode = msg["episode"]
            # disable=None: off when stderr is no terminal, so a log holds the summary
            # lines, not redraws
            self.bar = tqdm(desc=f"episode {msg['episode']}", unit="step", leave=False,
                            file=sys.stderr, dynamic_ncols=True, disable=None)
        elif event == "progress" and self.bar is not None and msg["episode"] == self.episode:
            self.bar.n = msg["step"]
            self.bar.set_postfix_str(f"t = {msg['time']:.0f} s", refresh=True)
        elif event == "end":
            if self.bar is not None and msg["episode"] == self.episode:
                self.close()
            self.summaries.append(msg)
            if not self.quiet:
                print(_summary_line(msg), file=self.out)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _shutdown(nodes: list[Node]) -> list[Node]:
    """Stop the nodes still running, the simulator first (SIGINT: it closes the episode's
    file); the other nodes that failed."""
    if nodes and nodes[0].proc.poll() is None:  # interrupted, or a failure here
        _signal(nodes[0], signal.SIGINT)
        try:
            nodes[0].proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            _signal(nodes[0], signal.SIGKILL)
            nodes[0].proc.wait()
    grace = 10.0 if nodes and nodes[0].proc.returncode == 0 else 2.0
    return _stop_others(nodes[1:], grace=grace)


def _report(status: int, nodes: list[Node], summaries: list[dict], logs: Path,
            out: TextIO) -> None:
    """The run's last lines: why nodes failed, dropped messages, where the recordings are."""
    if status == EXIT_NODE_FAILED:
        lost = [s["outcome"] for s in summaries if s["outcome"].endswith("_lost")]
        for n in nodes:
            rc = n.proc.returncode
            if rc in (0, None, -signal.SIGTERM) or (n is nodes[0] and lost):
                continue
            if rc is not None and rc < 0:  # killed: its log's tail is no reason (at most
                # the resource tracker's note on the shared memory it left)
                reason = f"killed by {signal.Signals(-rc).name}"
            else:
                reason = n.last_line().removeprefix("error: ") or f"exit status {rc}"
            print(f"error: node {n.name} failed: {reason} (log: {n.log})", file=sys.stderr)
        if lost:
            why = LOST.get(lost[0], lost[0].replace("_", " "))
            print(f"error: the run stopped: {why} (logs: {logs})", file=sys.stderr)
    dropped = max((s.get("dropped", 0) for s in summaries), default=0)
    if dropped:
        print(f"warning: the simulator dropped {dropped} message(s) that were not its run's "
              "answers (malformed, foreign, stale, or for a ship that does not exist)",
              file=sys.stderr)
    rec = {Path(s["recording"]).parent for s in summaries if s.get("recording")}
    if rec:
        print(f"recordings: {', '.join(str(r) for r in rec)}", file=out)


def _summary_line(s: dict) -> str:
    d = s["min_distance"]
    dist = "-" if d in (None, "inf") or (isinstance(d, float) and d == float("inf")) \
        else f"{float(d):.0f} m"
    return (f"episode {s['episode']}: {s['outcome']:17s} {s['steps']:5d} steps "
            f"{float(s['sim_time']):6.0f} s sim  min distance {dist:>7s}  lane "
            f"{100 * float(s['lane_compliance']):3.0f}%  actions {s['speed_actions']} speed / "
            f"{s['steering_actions']} steering{contact_words(s.get('contact'))}  -> "
            f"{s.get('recording') or 'not recorded'}")


def _signal(node: Node, sig: int) -> None:
    try:
        os.killpg(node.proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _stop_others(nodes: list[Node], grace: float) -> list[Node]:
    """Wait for the nodes to leave on their own (the simulator said shutdown), then stop
    them. Returns the ones that failed on their own."""
    deadline = time.monotonic() + grace
    for n in nodes:
        try:
            n.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            _signal(n, signal.SIGTERM)
    for n in nodes:
        try:
            n.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            _signal(n, signal.SIGKILL)
            n.proc.wait()
    return [n for n in nodes if n.proc.returncode not in (0, -signal.SIGTERM, None)]


def preflight(config: Config, case: str, control: str | None = None) -> None:
    """Build the run's simulation once here, then close it: a bad case, map, vessel or
    environment FMU fails as one line before any node starts, not in a node's log."""
    from .cases.files import load_case_file
    from .cosim.world import load_harbour
    from .envs.traffic import CaseTraffic
    from .rl.control_layer import control_layer

    harbour = load_harbour(config.world.map)
    CaseTraffic(load_case_file(case, harbour), config,
                control=control_layer(control, config)).sim.close()


def check_case(case: str) -> None:
    """Fail fast, before starting processes, on an unknown case."""
    from .cases.files import find_case_file

    find_case_file(case)
    if not isinstance(case, str):
        raise CosimError("case must be a name")
