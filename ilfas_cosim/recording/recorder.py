"""The recorder: every episode of the simulation into ``<dir>/<run_id>/<case>-ep<NNNN>.mcap``.

It observes the simulation after every decision and packs what it needs (states,
observations, actions, targets, commands, rewards, environment, case events) into one bytes
record (``steps.py``), put into a shared-memory ring (``ring.py``) that a writer process
(``writer.py``) drains, encoding the topics (``episode_file.py``) in chunks of steps. So the
simulation pays about ten microseconds per step, and the encoding runs on another core. A
writer thread would hold the GIL against the simulation: measured, it tripled the step
time; a pipe write per step cost 30 us. If the writer dies, the simulation finishes the file
itself from the ring (``writer.finish_from_ring``); if the simulation dies, the writer sees
its pipe close, writes what is left in the ring and finishes the file.
Attachments (config, case file, map, vessel presets, FMU hashes) go in first, so even a
crashed episode can be re-simulated. The ``episode`` metadata (outcome, steps) goes in at
the end.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import pickle
import time
from dataclasses import asdict, is_dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..cache import file_hash
from ..config import Config
from ..envs.harbour import HarbourSim
from ..errors import ConfigError, CosimError, WriterDied
from ..fmi.presets import Vessel
from .ring import ByteRing, RingClosed
from .steps import MAX_SLOTS, pack_step
from .topics import (
    SCHEMA_VERSION,
    map_message,
)
from .writer import finish_from_ring, writer_main


def _jsonable(x: Any) -> Any:
    if is_dataclass(x):
        return {k: _jsonable(v) for k, v in asdict(x).items()}
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    return x


def control_record(sim: HarbourSim) -> dict:
    """Which Control layer gave the hulls their commands: offline retraining names it as
    the logging Control, and ``control eval`` compares against it."""
    control = getattr(sim, "control", None)
    if control is None:
        return {"kind": "pid", "name": "PID autopilot"}
    return {"kind": "learned", "name": Path(control.path).name, "path": str(control.path),
            "sha256": file_hash(Path(control.path))}


def _vessel_record(v: Vessel) -> dict:
    """A vessel preset as recorded: enough to rebuild it without the preset table."""
    return {"name": v.name, "service_speed": v.service_speed, "service_revs": v.service_revs,
            "speed_step": v.speed_step, "heading_step": v.heading_step,
            "parameters": dict(v.parameters)}


RING_BYTES = 4 << 20  # about 2,000 steps of inward_2 in flight
WRITER_START_TIMEOUT = 60.0  # s for the writer process to import and say it is ready


class Recorder:
    """Records the episodes of one run; ``start``/``step``/``end`` per episode. Episodes in
    flight at once (``run --parallel``) each record through a :meth:`slot` of one recorder,
    so one writer process encodes them all."""

    def __init__(self, root: Path, run_id: str, live: tuple[str, int] | None = None
                 ) -> None:
        self.dir = Path(root) / run_id
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ConfigError(f"cannot create the recording folder {self.dir}: {e.strerror}; "
                              "set [recording] dir in the config") from None
        self.run_id = run_id
        ctx = mp.get_context("spawn")  # never fork a process that runs zenoh threads
        self._conn, child = ctx.Pipe()
        try:
            self._ring = ByteRing(RING_BYTES)
        except OSError as e:
            raise CosimError(f"cannot allocate {RING_BYTES >> 20} MB of shared memory for the "
                             f"recorder ({e.strerror}); free /dev/shm or run with --no-record"
                             ) from None
        served = None if live is None else (live[0], live[1], f"ilfas-cosim {run_id}")
        self._proc = ctx.Process(target=writer_main, args=(child, self._ring.name, served),
                                 name="mcap-writer", daemon=True)
        self._proc.start()
        child.close()
        # wait until it runs: steps sent before would only pile up in the pipe
        try:
            reply = self._conn.recv_bytes() if self._conn.poll(WRITER_START_TIMEOUT) else b""
        except (EOFError, OSError):
            reply = b""
        ready = reply == b"ready"
        if reply.startswith(b"error: "):  # it said why (the live view's port, say)
            self._proc.join(timeout=10)
            self._conn.close()
            self._ring.close(unlink=True)
            raise CosimError(reply.decode()[len("error: "):])
        if not ready:  # leave no process or shared memory behind
            self._proc.kill()
            self._proc.join(timeout=10)
            self._conn.close()
            self._ring.close(unlink=True)
            raise CosimError(f"the recording writer process did not start within "
                             f"{WRITER_START_TIMEOUT:g} s; run with --no-record, or see its "
                             "error above")
        self.path: Path | None = None  # the last episode's file
        self.writer_cpu = 0.0  # s of the writer's CPU time spent on the last episode
        self._episodes: dict[int, dict] = {}  # per slot: the episode it records
        self._unfinished = 0  # files told to end that the writer has not reported finished

    def slot(self, k: int, wait: bool = True) -> RecorderSlot:
        """The recorder of the ``k``-th episode in flight (``start``/``step``/``end``);
        ``wait=False``: its episodes' ends do not wait for the writer (see :meth:`end`)."""
        if not 0 <= k < MAX_SLOTS:
            raise ValueError(f"a recorder has slots 0 to {MAX_SLOTS - 1}, not {k}")
        return RecorderSlot(self, k, wait)

    # -- called by the simulation ----------------------------------------------------------------
    def start(self, sim: HarbourSim, case_name: str, episode: int, seed: int, case_text: str,
              config: Config, extra: dict | None = None, slot: int = 0) -> Path:
        """Open the episode's file and write its attachments and the map."""
        self.path = self.dir / f"{case_name}-ep{episode:04d}.mcap"
        ex = sim.execution
        fmus = {"hull": ex.hulls[0].fmu_path, "environment": ex.env.fmu_path}
        if ex.autopilots:
            fmus["autopilot"] = ex.autopilots[0].fmu_path
        hashes = {role: {"file": str(p), "sha256": file_hash(p)} for role, p in fmus.items()}
        vessels = resources.files("ilfas_cosim").joinpath("data/vessels.toml").read_bytes()
        config_text = Path(config.source).read_bytes() if config.source else b""
        info = {"case": case_name, "episode": episode, "seed": seed, "run_id": self.run_id,
                "ships": sim.ids, "schema_version": SCHEMA_VERSION,
                "step_period": config.simulation.decision_period,
                "control": control_record(sim),
                "vessels": [_vessel_record(v) for v in ex.vessels], **(extra or {})}
        origin = (sim.harbour.origin_lat, sim.harbour.origin_lon)
        self._episodes[slot] = {"ids": list(sim.ids), "shape": (sim.length, sim.beam),
                                "origin": origin, "path": self.path}
        self._send({"kind": "start", "slot": slot, "path": self.path, "ids": list(sim.ids),
                    "length": sim.length, "beam": sim.beam, "attachments": [
                        ("config.toml", "application/toml", config_text),
                        ("config.json", "application/json",
                         json.dumps(_jsonable(config), indent=1).encode()),
                        ("case.toml", "application/toml", case_text.encode()),
                        ("harbour.geojson", "application/geo+json",
                         Path(sim.harbour.source).read_bytes()),
                        ("vessels.toml", "application/toml", vessels),
                        ("fmu_hashes.json", "application/json",
                         json.dumps(hashes, indent=1).encode()),
                        ("episode.json", "application/json", json.dumps(info).encode())],
                    "origin": origin,
                    "map": map_message(json.dumps(sim.harbour.to_wgs84()))})
        return self.path

    def step(self, sim: HarbourSim, step: int, obs: np.ndarray, actions: np.ndarray,
             rewards: np.ndarray, events: list[dict], slot: int = 0) -> None:
        """Hand the state after decision ``step`` to the writer; :class:`WriterDied` if it
        is gone (the simulation must not sail on unrecorded)."""
        if not self._proc.is_alive():
            raise WriterDied("recording writer died")
        try:
            self._ring.put(pack_step(slot, step, sim.execution.time, sim, obs, actions,
                                     rewards, events), self._proc.is_alive)
        except RingClosed:
            raise WriterDied("recording writer died") from None

    def end(self, summary: dict, slot: int = 0, wait: bool = True) -> Path:
        """Write the ``episode`` metadata and finish the file: waits for the writer, or with
        ``wait=False`` leaves it to finish while the simulation sails on (:meth:`finish`
        waits for every such file). If the writer has died, this process finishes the file
        from what it left and the ring."""
        self.path = self._episodes[slot]["path"]
        if not self._proc.is_alive():
            return finish_from_ring(self._ring, self._episodes[slot], summary, slot)
        self._send({"kind": "end", "slot": slot, "summary": summary})
        self._unfinished += 1
        if wait:
            self.finish()
        return self.path

    def finish(self, timeout: float = 60.0) -> None:
        """Wait until the writer has finished every file it was told to end."""
        deadline = time.monotonic() + timeout
        while self._unfinished:
            if not self._conn.poll(max(0.0, deadline - time.monotonic())):
                raise CosimError(f"the recording writer did not finish {self.path} within "
                                 f"{timeout:g} s")
            self._reply()

    def _reply(self) -> None:
        """Read one word from the writer: a finished file, or why it failed."""
        try:
            reply = self._conn.recv_bytes()
        except EOFError:
            raise CosimError("the recording writer process died") from None
        if not reply.startswith(b"ok "):
            raise CosimError(reply.decode()[len("error: "):])
        self._unfinished -= 1
        self.writer_cpu = float(reply[3:])

    def close(self) -> None:
        try:
            self._send({"kind": "stop"})
        except (OSError, CosimError):
            pass
        self._proc.join(timeout=30)
        if self._proc.is_alive():  # stuck: it ignores SIGTERM, so exit would wait for ever
            self._proc.kill()
            self._proc.join(timeout=5)
        self._conn.close()
        self._ring.close(unlink=True)

    def _send(self, job: dict) -> None:
        try:
            while self._conn.poll():  # files finished meanwhile, or a failure reported
                self._reply()
        except EOFError:
            raise CosimError("the recording writer process died") from None
        try:
            self._ring.put(pickle.dumps(job), self._proc.is_alive)
        except RingClosed:
            raise CosimError("the recording writer process died") from None


class RecorderSlot:
    """One episode in flight's view of a shared :class:`Recorder`: what the episode loop
    calls (``start``/``step``/``end``), its records tagged with the slot."""

    def __init__(self, recorder: Recorder, slot: int, wait: bool = True) -> None:
        self.recorder, self.index, self.wait = recorder, slot, wait

    def start(self, sim: HarbourSim, case_name: str, episode: int, seed: int, case_text: str,
              config: Config, extra: dict | None = None) -> Path:
        return self.recorder.start(sim, case_name, episode, seed, case_text, config, extra,
                                   slot=self.index)

    def step(self, sim: HarbourSim, step: int, obs: np.ndarray, actions: np.ndarray,
             rewards: np.ndarray, events: list[dict]) -> None:
        self.recorder.step(sim, step, obs, actions, rewards, events, slot=self.index)

    def end(self, summary: dict) -> Path:
        return self.recorder.end(summary, slot=self.index, wait=self.wait)
