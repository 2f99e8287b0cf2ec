"""The recorder: every episode of the simulation into ``<dir>/<run_id>/<case>-ep<NNNN>.mcap``.

It observes the simulation after every decision and packs what it needs (states,
observations, actions, targets, commands, rewards, environment, case events) into one bytes
record (``steps.py``), put into a shared-memory ring (``ring.py``) that a writer process
drains. The writer encodes the topics (``episode_file.py``) and writes one MCAP chunk per
:data:`CHUNK_STEPS` steps (fewer after :data:`IDLE_FLUSH` s without a step), flushed at
once. So the simulation pays about ten microseconds per step, and the encoding runs on
another core. A writer thread would hold the GIL against the simulation: measured, it
tripled the step time; a pipe write per step cost 30 us. If the simulation dies, the writer
sees its pipe close, writes what is left in the ring and finishes the file.
Attachments (config, case file, map, vessel presets, FMU hashes) go in first, so even a
crashed episode can be re-simulated. The ``episode`` metadata (outcome, steps) goes in at
the end.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import pickle
import signal
import threading
import time
from dataclasses import asdict, is_dataclass
from importlib import resources
from multiprocessing.connection import Connection
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..cache import file_hash
from ..config import Config
from ..envs.harbour import HarbourSim
from ..errors import ConfigError, CosimError, WriterDied
from ..fmi.presets import Vessel
from .episode_file import NS_PER_S, EpisodeFile
from .ring import ByteRing, RingClosed
from .steps import MAX_SLOTS, SLOT, pack_step, unpack_step

if TYPE_CHECKING:
    pass
from .topics import (
    SCHEMA_VERSION,
    map_message,
)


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
CHUNK_STEPS = 16  # steps per chunk: a chunk per step doubles the writer's work
WRITER_NICENESS = 10  # the simulation goes first; the ring holds what the writer has not
# encoded yet, and an episode's end waits for it (many episodes in flight: many writers)
IDLE_FLUSH = 0.2  # s without a new step before a part-filled chunk is written anyway
# s the writer sleeps when the ring is empty. Nothing waits on it but an episode's end, and
# the ring holds some 2,000 steps, so it can doze: polling every 1 ms cost 7% of a core
IDLE_WAIT = 0.01
WRITER_START_TIMEOUT = 60.0  # s for the writer process to import and say it is ready


def _writer_main(conn: Connection, ring_name: str,
                 live: tuple[str, int, str] | None = None) -> None:
    """The writer process: jobs from the ring until "stop", or until the simulation is gone
    (its end of the pipe closes) and the ring is empty.

    It writes one file per slot at a time: the episodes a simulator has in flight share
    the writer. Steps are written in chunks of :data:`CHUNK_STEPS` per file, or fewer when
    no step came for
    :data:`IDLE_FLUSH` s, at an episode's end, or when the simulation is gone: the writer
    shares the machine's cores with the simulation, so its work per step counts.

    It ignores SIGINT and SIGTERM: a stop sent to the simulation's process group (Ctrl-C,
    ``run`` stopping its nodes) must not cut a step in half; the simulation then closes the
    episode, or goes, and the writer drains the ring either way."""
    if threading.current_thread() is threading.main_thread():  # a process of its own
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        os.nice(WRITER_NICENESS)
    ring = ByteRing(name=ring_name)
    if live is not None:  # (host, port, name): serve what is written (recording/live.py)
        from .live import LiveView

        try:
            live = LiveView(*live)
        except Exception as e:  # noqa: BLE001 - the SDK's error: the port taken, say
            conn.send_bytes(b"error: " + f"the live view cannot start on {live[0]}:"
                            f"{live[1]}: {e}".encode())
            ring.close()
            return
    files: dict[int, EpisodeFile] = {}  # per slot: the episode it is writing
    shapes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    cpu: dict[int, float] = {}  # per slot: the writer's CPU time at the episode's start
    pending = 0  # steps written into chunks not yet on disk, all files together
    orphan = False
    last = time.monotonic()

    def flush() -> None:  # every file's buffered steps out as chunks
        nonlocal pending
        for f in files.values():
            f.f.end_step()
        pending = 0

    conn.send_bytes(b"ready")
    try:
        while True:
            raw = ring.get()
            if raw is None:
                if pending and (orphan or time.monotonic() - last > IDLE_FLUSH):
                    flush()
                    ring.commit()  # on disk: the simulation need not keep it
                if orphan:
                    return  # the simulation is gone and all it sent is written (finally)
                if conn.poll(IDLE_WAIT):  # the simulation never writes here: it has gone
                    orphan = True
                continue
            last = time.monotonic()
            if raw[:1] == b"S":
                slot = SLOT.unpack_from(raw, 1)[0]
                files[slot].write_step(unpack_step(raw[1 + SLOT.size:], *shapes[slot]))
                pending += 1
                if pending >= CHUNK_STEPS * len(files):  # each file about a chunk's worth
                    flush()
                    ring.commit()
                continue
            if pending:
                flush()
            job = pickle.loads(raw)
            kind, slot = job["kind"], job.get("slot", 0)
            if kind == "start":
                if slot in files:
                    files.pop(slot).f.close()
                cpu[slot] = time.process_time()
                file = files[slot] = EpisodeFile(job["path"], job["ids"], job["origin"], live)
                shapes[slot] = (job["length"], job["beam"])
                for name, media, data in job["attachments"]:
                    file.f.attach(name, media, data)
                file.write_map(job["map"])
                file.f.end_step()
            elif kind == "end" and slot in files:
                file = files.pop(slot)
                file.f.metadata("episode", {k: v if isinstance(v, str) else json.dumps(v)
                                            for k, v in job["summary"].items()})
                file.f.close()
                conn.send_bytes(b"ok %.6f" % (time.process_time() - cpu[slot]))
            elif kind == "stop":
                return
            ring.commit()  # the job's records are on disk (each is flushed as written)
    except Exception as e:  # reported to the simulation on its next start or end
        try:
            conn.send_bytes(b"error: " + f"recording failed: {e}".encode())
        except OSError:
            pass
    finally:
        for file in files.values():
            file.f.close()
        if live is not None:
            live.close()
        ring.close()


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
        self._proc = ctx.Process(target=_writer_main, args=(child, self._ring.name, served),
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
            self._ring.put(b"S" + SLOT.pack(slot) + pack_step(
                step, sim.execution.time, sim, obs, actions, rewards, events),
                self._proc.is_alive)
        except RingClosed:
            raise WriterDied("recording writer died") from None

    def end(self, summary: dict, slot: int = 0, wait: bool = True) -> Path:
        """Write the ``episode`` metadata and finish the file: waits for the writer, or with
        ``wait=False`` leaves it to finish while the simulation sails on (:meth:`finish`
        waits for every such file). If the writer has died, this process finishes the file
        from what it left and the ring."""
        self.path = self._episodes[slot]["path"]
        if not self._proc.is_alive():
            return self._finish_alone(summary, slot)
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

    def _finish_alone(self, summary: dict, slot: int = 0) -> Path:
        """The writer is gone: rewrite the slot's episode file from its complete records,
        then the slot's steps the writer had not made safe (still in the ring), then the
        summary."""
        from mcap.records import Attachment, Message

        from .reader import RecordingError
        from .recover import copy_records, read_cut

        episode = self._episodes[slot]
        path, ids, shape = episode["path"], episode["ids"], episode["shape"]
        tmp = path.with_name(path.name + ".tmp")
        f = EpisodeFile(tmp, ids, episode["origin"])
        try:  # what the writer got onto disk, if anything (it may have died at the magic)
            cut = read_cut(path) if path.is_file() else None
        except RecordingError:
            cut = None
        last, started = -1, False  # the last step time on disk [ns]; its start written
        have, mapped = set(), False  # attachments on disk; the map too
        if cut is not None and cut.records:
            topics = {c.topic: c.id for c in f.f.channels()}
            copy_records(cut, f.f, topics)
            have = {r.name for r in cut.records if isinstance(r, Attachment)}
            # a step is on disk when its last topic is (the map, at time 0, is no step)
            scene = [c.id for c in cut.channels.values() if c.topic == "/scene"]
            maps = [c.id for c in cut.channels.values() if c.topic == "/map"]
            last = max((r.log_time for r in cut.records
                        if isinstance(r, Message) and r.channel_id in scene), default=-1)
            mapped = any(isinstance(r, Message) and r.channel_id in maps for r in cut.records)
        for raw in self._ring.uncommitted():
            if raw[:1] == b"S":
                if SLOT.unpack_from(raw, 1)[0] != slot:
                    continue  # another episode in flight's
                s = unpack_step(raw[1 + SLOT.size:], *shape)
                if int(round(s["time"] * NS_PER_S)) > last:  # not already on disk
                    f.write_step(s)
                    last = int(round(s["time"] * NS_PER_S))
            elif not started and (job := pickle.loads(raw))["kind"] == "start" and \
                    job.get("slot", 0) == slot:  # the writer died before it finished them
                for name, media, data in job["attachments"]:
                    if name not in have:
                        f.f.attach(name, media, data)
                if not mapped:
                    f.write_map(job["map"])
                started = True
            f.f.end_step()
        f.f.metadata("episode", {k: v if isinstance(v, str) else json.dumps(v)
                                 for k, v in {**summary, "recorded_by":
                                              "simulator: the writer died"}.items()})
        f.f.close()
        os.replace(tmp, path)
        return path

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
