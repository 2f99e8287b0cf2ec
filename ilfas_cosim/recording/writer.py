"""The writer process: drains the recorder's shared-memory ring into MCAP files.

Its jobs come through the ring (``recording/ring.py``), packed by the recorder: an episode's
start (path, attachments, map), its steps (``steps.py``) and its end (the summary). The
episodes a simulator has in flight share one writer, each in a slot of its own. Steps are
written in chunks of :data:`CHUNK_STEPS` per file, or fewer after :data:`IDLE_FLUSH` s
without a step, at an episode's end, or once the simulation is gone: the writer shares the
machine's cores with the simulation, so its work per step counts. :func:`finish_from_ring`
is the other way a file gets finished: in the simulation's process, when the writer died.
"""

from __future__ import annotations

import json
import os
import pickle
import signal
import threading
import time
from multiprocessing.connection import Connection
from pathlib import Path
from typing import TYPE_CHECKING

from .episode_file import NS_PER_S, EpisodeFile
from .ring import ByteRing
from .steps import is_step, step_slot, unpack_step

if TYPE_CHECKING:
    from .live import LiveView

CHUNK_STEPS = 16  # steps per chunk: a chunk per step doubles the writer's work
WRITER_NICENESS = 10  # the simulation goes first; the ring holds what the writer has not
# encoded yet, and an episode's end waits for it (many episodes in flight: many writers)
IDLE_FLUSH = 0.2  # s without a new step before a part-filled chunk is written anyway
# s the writer sleeps when the ring is empty. Nothing waits on it but an episode's end, and
# the ring holds some 2,000 steps, so it can doze: polling every 1 ms cost 7% of a core
IDLE_WAIT = 0.01


def _metadata(summary: dict) -> dict[str, str]:
    """An episode summary as MCAP metadata (string values; the rest as JSON)."""
    return {k: v if isinstance(v, str) else json.dumps(v) for k, v in summary.items()}


class _Writer:
    """The writer's state: the file each slot is writing, and steps not yet on disk."""

    def __init__(self, conn: Connection, ring: ByteRing, live: LiveView | None) -> None:
        self.conn, self.ring, self.live = conn, ring, live
        self.files: dict[int, EpisodeFile] = {}  # per slot: the episode it is writing
        self.cpu: dict[int, float] = {}  # per slot: the writer's CPU time at its start
        self.pending = 0  # steps written into chunks not yet on disk, all files together

    def flush(self) -> None:
        """Every file's buffered steps out as chunks."""
        for f in self.files.values():
            f.f.end_step()
        self.pending = 0

    def step(self, raw: bytes) -> None:
        self.files[step_slot(raw)].write_step(unpack_step(raw))
        self.pending += 1
        if self.pending >= CHUNK_STEPS * len(self.files):  # each file about a chunk's worth
            self.flush()
            self.ring.commit()

    def job(self, job: dict) -> bool:
        """An episode's start or end; False for "stop"."""
        kind, slot = job["kind"], job.get("slot", 0)
        if kind == "start":
            if slot in self.files:
                self.files.pop(slot).f.close()
            self.cpu[slot] = time.process_time()
            file = self.files[slot] = EpisodeFile(job["path"], job["ids"], job["origin"],
                                                  job["length"], job["beam"], self.live)
            for name, media, data in job["attachments"]:
                file.f.attach(name, media, data)
            file.write_map(job["map"])
            file.f.end_step()
        elif kind == "end" and slot in self.files:
            file = self.files.pop(slot)
            file.f.metadata("episode", _metadata(job["summary"]))
            file.f.close()
            self.conn.send_bytes(b"ok %.6f" % (time.process_time() - self.cpu[slot]))
        elif kind == "stop":
            return False
        return True

    def run(self) -> None:
        """Jobs from the ring until "stop", or until the simulation is gone (its end of the
        pipe closes) and the ring is empty."""
        orphan, last = False, time.monotonic()
        while True:
            raw = self.ring.get()
            if raw is None:
                if self.pending and (orphan or time.monotonic() - last > IDLE_FLUSH):
                    self.flush()
                    self.ring.commit()  # on disk: the simulation need not keep it
                if orphan:
                    return  # the simulation is gone and all it sent is written
                if self.conn.poll(IDLE_WAIT):  # the simulation never writes here: gone
                    orphan = True
                continue
            last = time.monotonic()
            if is_step(raw):
                self.step(raw)
                continue
            if self.pending:
                self.flush()
            if not self.job(pickle.loads(raw)):
                return
            self.ring.commit()  # the job's records are on disk (each is flushed as written)

    def close(self) -> None:
        for file in self.files.values():
            file.f.close()
        if self.live is not None:
            self.live.close()
        self.ring.close()


def writer_main(conn: Connection, ring_name: str,
                live: tuple[str, int, str] | None = None) -> None:
    """The writer process's body (or a thread's, in tests): says "ready" on ``conn``, then
    writes until told to stop or the simulation is gone; a failure is reported on ``conn``
    for the simulation's next start or end.

    It ignores SIGINT and SIGTERM: a stop sent to the simulation's process group (Ctrl-C,
    ``run`` stopping its nodes) must not cut a step in half; the simulation then closes the
    episode, or goes, and the writer drains the ring either way."""
    if threading.current_thread() is threading.main_thread():  # a process of its own
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        os.nice(WRITER_NICENESS)
    ring = ByteRing(name=ring_name)
    view = None
    if live is not None:  # (host, port, name): serve what is written (recording/live.py)
        from .live import LiveView

        try:
            view = LiveView(*live)
        except Exception as e:  # noqa: BLE001 - the SDK's error: the port taken, say
            conn.send_bytes(b"error: " + f"the live view cannot start on {live[0]}:"
                            f"{live[1]}: {e}".encode())
            ring.close()
            return
    writer = _Writer(conn, ring, view)
    conn.send_bytes(b"ready")
    try:
        writer.run()
    except Exception as e:  # reported to the simulation on its next start or end
        try:
            conn.send_bytes(b"error: " + f"recording failed: {e}".encode())
        except OSError:
            pass
    finally:
        writer.close()


def finish_from_ring(ring: ByteRing, episode: dict, summary: dict, slot: int) -> Path:
    """The writer is gone: rewrite the slot's episode file (``episode``: its path, ids,
    hull shape and origin) from its complete records, then the slot's steps the writer had
    not made safe (still in the ring), then the summary."""
    from mcap.records import Attachment, Message

    from .reader import RecordingError
    from .recover import copy_records, read_cut

    path = episode["path"]
    tmp = path.with_name(path.name + ".tmp")
    f = EpisodeFile(tmp, episode["ids"], episode["origin"], *episode["shape"])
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
    for raw in ring.uncommitted():
        if is_step(raw):
            if step_slot(raw) != slot:
                continue  # another episode in flight's
            s = unpack_step(raw)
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
    f.f.metadata("episode", _metadata({**summary, "recorded_by":
                                       "simulator: the writer died"}))
    f.f.close()
    os.replace(tmp, path)
    return path
