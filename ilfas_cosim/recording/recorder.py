"""The recorder: every episode of the simulation into ``<dir>/<run_id>/<case>-ep<NNNN>.mcap``.

It observes the simulation after every decision and packs what it needs (states,
observations, actions, targets, commands, rewards, environment, case events) into one
bytes record, put into a shared-memory ring (``ring.py``) that a writer process drains. The
writer encodes the topics and writes one MCAP chunk per :data:`CHUNK_STEPS` steps (fewer
after :data:`IDLE_FLUSH` s without a step), flushed at once. So the simulation pays about ten
microseconds per step, and the encoding runs on another core. A writer thread would hold
the GIL against the simulation: measured, it tripled the step time; a pipe write per step
cost 30 us. If the simulation dies, the writer sees its pipe close, writes what is left in
the ring and finishes the file.
Attachments (config, case file, map, vessel presets, FMU hashes) go in first, so even a
crashed episode can be re-simulated. The ``episode`` metadata (outcome, steps) goes in at
the end.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
import pickle
import signal
import struct
import threading
import time
from dataclasses import asdict, is_dataclass
from importlib import resources
from multiprocessing.connection import Connection
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import Config
from ..cosim.world import lat_lon
from ..envs.harbour import OUTCOMES, HarbourSim
from ..errors import ConfigError, CosimError, WriterDied
from ..fmi.presets import Vessel
from .mcap_file import McapFile
from .ring import ByteRing, RingClosed

if TYPE_CHECKING:
    from .live import LiveView
from .topics import (
    CASE_EVENTS_SCHEMA,
    ROS2,
    SCHEMA_VERSION,
    encode_observations,
    encode_rows,
    foxglove_schemas,
    location_fixes,
    map_message,
    scene_update,
)

PROFILE = "ilfas"
_NS = 1_000_000_000


def file_hash(path: Path) -> str:
    """SHA-256 of a file, read in blocks (recordings and checkpoints can be large)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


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


class EpisodeFile:
    """The channels of one episode's MCAP file and how a step is written to it."""

    def __init__(self, path: Path, ids: list[str], origin: tuple[float, float],
                 live: LiveView | None = None) -> None:
        self.f = McapFile(path, profile=PROFILE)
        self.ids = ids
        self.origin = origin  # the map's (lat, lon): where the LocationFixes are
        self.live = live
        schema = {name: self.f.schema(f"ilfas_msgs/msg/{name}", "ros2msg", text.encode())
                  for name, (text, _) in ROS2.items()}
        self.per_ship = {}
        for kind, name in (("state", "ShipState"), ("observation", "Observation"),
                           ("sailing_action", "SailingAction"), ("control", "Control"),
                           ("reward", "Reward")):
            self.per_ship[kind] = [self.f.channel(f"/ships/{sid}/{kind}", "cdr", schema[name])
                                   for sid in ids]
        self.environment = self.f.channel("/environment", "cdr", schema["Environment"])
        events = self.f.schema("ilfas.CaseEvents", "jsonschema",
                               json.dumps(CASE_EVENTS_SCHEMA).encode())
        self.events = self.f.channel("/case/events", "json", events)
        fox = {name: self.f.schema(*spec) for name, spec in foxglove_schemas().items()}
        self.location = [self.f.channel(f"/ships/{sid}/location", "protobuf",
                                        fox["foxglove.LocationFix"]) for sid in ids]
        self.scene = self.f.channel("/scene", "protobuf", fox["foxglove.SceneUpdate"])
        self.map = self.f.channel("/map", "protobuf", fox["foxglove.GeoJSON"])
        dt = {name: spec[1] for name, spec in ROS2.items()}
        n = len(ids)
        self._rows = {name: np.zeros(n, dt[name]) for name in
                      ("ShipState", "SailingAction", "Control", "Reward")}
        self._env = np.zeros(1, dt["Environment"])
        # float64 views of the all-float64 records, written as blocks per step
        self._state_cols = self._rows["ShipState"].view(np.float64).reshape(n, -1)
        self._env_cols = self._env.view(np.float64).reshape(1, -1)
        self._channels = [c for kind in ("state", "observation", "sailing_action", "control",
                                         "reward") for c in self.per_ship[kind]]
        self._channels += [self.environment, self.events, self.scene, *self.location]
        if live is not None:  # the same topics and schemas, served as they are written
            schemas = {sc.id: sc for sc in self.f.schemas()}
            by_id = {c.id: c for c in self.f.channels()}

            def served(cid: int) -> object:
                c, sc = by_id[cid], schemas[by_id[cid].schema_id]
                return live.channel(c.topic, (sc.name, sc.encoding, sc.data),
                                    c.message_encoding)

            self._live = [served(c) for c in self._channels]
            self._live_map = served(self.map)

    def write_map(self, data: bytes) -> None:
        self.f.add_step(0, [self.map], [data])
        if self.live is not None:
            self.live.publish([self._live_map], [data], 0)

    def write_step(self, s: dict) -> None:
        t = s["time"]
        rows = self._rows
        st = rows["ShipState"]
        self._state_cols[:, 0] = t  # ShipState is all float64: one block, not nine fields
        self._state_cols[:, 1:] = s["states"]
        sa = rows["SailingAction"]
        sa["time"] = t
        sa["target_speed"], sa["target_heading"] = s["targets"][:, 0], s["targets"][:, 1]
        sa["speed_action"], sa["heading_action"] = s["actions"][:, 0], s["actions"][:, 1]
        co = rows["Control"]
        co["time"] = t
        co["rudder_cmd"], co["propeller_cmd"] = s["commands"][:, 0], s["commands"][:, 1]
        co["mooring"] = s["mooring"]
        rw = rows["Reward"]
        rw["time"], rw["reward"], rw["active"], rw["outcome"] = \
            t, s["rewards"], s["active"], s["outcome"]
        env = self._env
        self._env_cols[0, 0] = t
        self._env_cols[0, 1:] = s["environment"]
        payloads = (encode_rows("ShipState", st) + encode_observations(t, s["obs"])
                    + encode_rows("SailingAction", sa) + encode_rows("Control", co)
                    + encode_rows("Reward", rw) + encode_rows("Environment", env))
        payloads.append(json.dumps({"step": s["step"], "time": t, "goals": s["goals"].tolist(),
                                    "events": s["events"]}).encode())
        payloads.append(scene_update(t, self.ids, s["states"], s["length"], s["beam"],
                                     s["active"]))
        lat, lon = lat_lon(self.origin, s["states"][:, 0], s["states"][:, 1])
        payloads += location_fixes(t, self.ids, lat, lon)
        self.f.add_step(int(round(t * _NS)), self._channels, payloads)
        if self.live is not None:
            self.live.publish(self._live, payloads, int(round(t * _NS)))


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


_STEP_HEAD = struct.Struct("<IIdI")  # step, ships, time, obs size


def pack_step(step: int, time: float, sim: HarbourSim, obs: np.ndarray, actions: np.ndarray,
              rewards: np.ndarray, events: list[dict]) -> bytes:
    """One decision as bytes: a fixed float64 block, the float32 observations, JSON events."""
    ex = sim.execution
    n = len(sim.ids)
    codes = [0 if o is None else 1 + OUTCOMES.index(o) if o in OUTCOMES else len(OUTCOMES) + 1
             for o in sim.outcome]
    block = np.concatenate([ex.states.ravel(), ex.targets.ravel(), ex.commands.ravel(),
                            ex.mooring, np.asarray(rewards, float), ex.environment,
                            sim.goals.ravel(), sim.active, codes,
                            np.asarray(actions, float).ravel()])
    head = _STEP_HEAD.pack(step, n, time, obs.shape[1])
    return head + block.tobytes() + np.ascontiguousarray(obs, np.float32).tobytes() + \
        json.dumps(events).encode()


def unpack_step(data: bytes, length: np.ndarray, beam: np.ndarray) -> dict:
    step, n, t, width = _STEP_HEAD.unpack_from(data)
    floats = 8 * n + 2 * n + 2 * n + n + n + 7 + 2 * n + n + n + 2 * n
    block = np.frombuffer(data, np.float64, floats, _STEP_HEAD.size)
    at = 0

    def take(size: int, shape: tuple[int, ...] | None = None) -> np.ndarray:
        nonlocal at
        part = block[at:at + size]
        at += size
        return part.reshape(shape) if shape else part

    job = {"step": step, "time": t, "states": take(8 * n, (n, 8)),
           "targets": take(2 * n, (n, 2)), "commands": take(2 * n, (n, 2)),
           "mooring": take(n), "rewards": take(n), "environment": take(7),
           "goals": take(2 * n, (n, 2)), "active": take(n).astype(np.uint8),
           "outcome": take(n).astype(np.uint8), "actions": take(2 * n, (n, 2)).astype(np.uint8),
           "length": length, "beam": beam}
    offset = _STEP_HEAD.size + 8 * floats
    job["obs"] = np.frombuffer(data, np.float32, n * width, offset).reshape(n, width)
    job["events"] = json.loads(data[offset + 4 * n * width:])
    return job


RING_BYTES = 4 << 20  # about 2,000 steps of inward_2 in flight
CHUNK_STEPS = 16  # steps per chunk: a chunk per step doubles the writer's work
IDLE_FLUSH = 0.2  # s without a new step before a part-filled chunk is written anyway
# s the writer sleeps when the ring is empty. Nothing waits on it but an episode's end, and
# the ring holds some 2,000 steps, so it can doze: polling every 1 ms cost 7% of a core
IDLE_WAIT = 0.01
WRITER_START_TIMEOUT = 60.0  # s for the writer process to import and say it is ready


def _writer_main(conn: Connection, ring_name: str,
                 live: tuple[str, int, str] | None = None) -> None:
    """The writer process: jobs from the ring until "stop", or until the simulation is gone
    (its end of the pipe closes) and the ring is empty.

    Steps are written in chunks of :data:`CHUNK_STEPS`, or fewer when no step came for
    :data:`IDLE_FLUSH` s, at an episode's end, or when the simulation is gone: the writer
    shares the machine's cores with the simulation, so its work per step counts.

    It ignores SIGINT and SIGTERM: a stop sent to the simulation's process group (Ctrl-C,
    ``run`` stopping its nodes) must not cut a step in half; the simulation then closes the
    episode, or goes, and the writer drains the ring either way."""
    if threading.current_thread() is threading.main_thread():  # a process of its own
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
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
    file: EpisodeFile | None = None
    shape = (None, None)
    batch = 0
    orphan = False
    cpu = time.process_time()  # at the start of the current episode
    last = time.monotonic()
    conn.send_bytes(b"ready")
    try:
        while True:
            raw = ring.get()
            if raw is None:
                if batch and (orphan or time.monotonic() - last > IDLE_FLUSH):
                    file.f.end_step()
                    batch = 0
                    ring.commit()  # on disk: the simulation need not keep it
                if orphan:
                    return  # the simulation is gone and all it sent is written (finally)
                if conn.poll(IDLE_WAIT):  # the simulation never writes here: it has gone
                    orphan = True
                continue
            last = time.monotonic()
            if raw[:1] == b"S":
                file.write_step(unpack_step(raw[1:], *shape))
                batch += 1
                if batch >= CHUNK_STEPS:
                    file.f.end_step()
                    batch = 0
                    ring.commit()
                continue
            if batch:
                file.f.end_step()
                batch = 0
            job = pickle.loads(raw)
            kind = job["kind"]
            if kind == "start":
                if file is not None:
                    file.f.close()
                cpu = time.process_time()
                file = EpisodeFile(job["path"], job["ids"], job["origin"], live)
                shape = (job["length"], job["beam"])
                for name, media, data in job["attachments"]:
                    file.f.attach(name, media, data)
                file.write_map(job["map"])
                file.f.end_step()
            elif kind == "end" and file is not None:
                file.f.metadata("episode", {k: v if isinstance(v, str) else json.dumps(v)
                                            for k, v in job["summary"].items()})
                file.f.close()
                file = None
                conn.send_bytes(b"ok %.6f" % (time.process_time() - cpu))
            elif kind == "stop":
                return
            ring.commit()  # the job's records are on disk (each is flushed as written)
    except Exception as e:  # reported to the simulation on its next start or end
        try:
            conn.send_bytes(b"error: " + f"recording failed: {e}".encode())
        except OSError:
            pass
    finally:
        if file is not None:
            file.f.close()
        if live is not None:
            live.close()
        ring.close()


class Recorder:
    """Records the episodes of one run; ``start``/``step``/``end`` per episode."""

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
        self.path: Path | None = None
        self.writer_cpu = 0.0  # s of the writer's CPU time spent on the last episode

    # -- called by the simulation ----------------------------------------------------------------
    def start(self, sim: HarbourSim, case_name: str, episode: int, seed: int, case_text: str,
              config: Config, extra: dict | None = None) -> Path:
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
        self._episode = {"ids": list(sim.ids), "shape": (sim.length, sim.beam),
                         "origin": origin}
        self._send({"kind": "start", "path": self.path, "ids": list(sim.ids),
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
             rewards: np.ndarray, events: list[dict]) -> None:
        """Hand the state after decision ``step`` to the writer; :class:`WriterDied` if it
        is gone (the simulation must not sail on unrecorded)."""
        if not self._proc.is_alive():
            raise WriterDied("recording writer died")
        try:
            self._ring.put(b"S" + pack_step(step, sim.execution.time, sim, obs, actions,
                                            rewards, events), self._proc.is_alive)
        except RingClosed:
            raise WriterDied("recording writer died") from None

    def end(self, summary: dict) -> Path:
        """Write the ``episode`` metadata and finish the file (waits for the writer; if it
        has died, this process finishes the file from what it left and the ring)."""
        if not self._proc.is_alive():
            return self._finish_alone(summary)
        self._send({"kind": "end", "summary": summary})
        if not self._conn.poll(60):
            raise CosimError(f"the recording writer did not finish {self.path} within 60 s")
        reply = self._conn.recv_bytes()
        if not reply.startswith(b"ok "):
            raise CosimError(reply.decode()[len("error: "):])
        self.writer_cpu = float(reply[3:])
        return self.path

    def _finish_alone(self, summary: dict) -> Path:
        """The writer is gone: rewrite the episode's file from its complete records, then
        the steps the writer had not made safe (still in the ring), then the summary."""
        from mcap.records import Attachment, Message

        from .reader import RecordingError
        from .recover import copy_records, read_cut

        path, ids, shape = self.path, self._episode["ids"], self._episode["shape"]
        tmp = path.with_name(path.name + ".tmp")
        f = EpisodeFile(tmp, ids, self._episode["origin"])
        try:  # what the writer got onto disk, if anything (it may have died at the magic)
            cut = read_cut(path) if path.is_file() else None
        except RecordingError:
            cut = None
        last, started = -1, False  # the last step time on disk [ns]; its start written
        if cut is not None and cut.records:
            topics = {c.topic: c.id for c in f.f.channels()}
            copy_records(cut, f.f, topics)
            started = any(isinstance(r, Attachment) for r in cut.records)
            # a step is on disk when its last topic is (the map, at time 0, is no step)
            scene = [c.id for c in cut.channels.values() if c.topic == "/scene"]
            last = max((r.log_time for r in cut.records
                        if isinstance(r, Message) and r.channel_id in scene), default=-1)
        for raw in self._ring.uncommitted():
            if raw[:1] == b"S":
                s = unpack_step(raw[1:], *shape)
                if int(round(s["time"] * _NS)) > last:  # not already on disk
                    f.write_step(s)
                    last = int(round(s["time"] * _NS))
            elif not started and (job := pickle.loads(raw))["kind"] == "start":
                for name, media, data in job["attachments"]:  # the writer died before them
                    f.f.attach(name, media, data)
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
            if self._conn.poll():  # the writer reported a failure
                raise CosimError(self._conn.recv_bytes().decode()[len("error: "):])
        except EOFError:
            raise CosimError("the recording writer process died") from None
        try:
            self._ring.put(pickle.dumps(job), self._proc.is_alive)
        except RingClosed:
            raise CosimError("the recording writer process died") from None
