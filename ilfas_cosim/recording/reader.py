"""Reading episode recordings back: metadata, attachments and per-topic arrays.

Complete files are read through their summary (indexed); a file whose writer died has no
summary, so it is read as a stream and every complete step is still there (``complete`` is
then False). A file that is not MCAP or not ours is one clear :class:`RecordingError`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Message, Metadata
from mcap.stream_reader import StreamReader

from ..errors import CosimError
from .topics import ROS2, decode

PER_SHIP = {"state": "ShipState", "sailing_action": "SailingAction", "control": "Control",
            "reward": "Reward"}


class RecordingError(CosimError):
    """Not a readable ilfas-cosim episode recording."""


@dataclass
class Episode:
    """One recorded episode, decoded into arrays (rows = steps, in order)."""

    path: Path
    info: dict
    summary: dict
    complete: bool
    attachments: dict[str, bytes]
    ships: list[str]
    per_ship: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # kind -> ship
    observations: dict[str, np.ndarray] = field(default_factory=dict)
    environment: np.ndarray | None = None
    events: list[dict] = field(default_factory=list)
    topics: dict[str, int] = field(default_factory=dict)  # topic -> message count

    @property
    def steps(self) -> int:
        return max(len(self.per_ship["state"][self.ships[0]]) - 1, 0) if self.ships else 0

    def actions(self) -> np.ndarray:
        """(steps + 1, N, 2) Sailing actions; row k is the decision that led to step k."""
        sa = self.per_ship["sailing_action"]
        return np.stack([np.stack([sa[s]["speed_action"], sa[s]["heading_action"]], -1)
                         for s in self.ships], 1).astype(int)

    def orders(self) -> np.ndarray:
        """(N, 2) control actions per ship, speed and steering, counted as a run counts them:
        a changed order (the recorded target speed moved; a helm order not "keep") at a
        decision the ship sailed. "Speed up" at full speed changes nothing and is not one."""
        sa, rw = self.per_ship["sailing_action"], self.per_ship["reward"]
        out = np.zeros((len(self.ships), 2), int)
        for k, s in enumerate(self.ships):
            sailed = rw[s]["active"][:-1].astype(bool)  # before the decision of each row 1..
            speed = sa[s]["target_speed"]
            out[k, 0] = int((sailed & (speed[1:] != speed[:-1])).sum())
            out[k, 1] = int((sailed & (sa[s]["heading_action"][1:] != 1)).sum())
        return out

    def states(self) -> np.ndarray:
        """(steps + 1, N, 8) hull states in HULL_STATE order."""
        st = self.per_ship["state"]
        names = ("north", "east", "heading", "u", "v", "r", "rudder", "propeller")
        return np.stack([np.stack([st[s][n] for n in names], -1) for s in self.ships], 1)


def _open(path: Path) -> BinaryIO:
    try:
        fh = open(path, "rb")  # noqa: SIM115 - closed by the caller
    except FileNotFoundError:
        raise RecordingError(f"recording {path} does not exist") from None
    except IsADirectoryError:
        raise RecordingError(f"{path} is a folder; give an .mcap file") from None
    head = fh.read(8)
    if head != b"\x89MCAP0\r\n":
        fh.close()
        raise RecordingError(f"{path} is not an MCAP file (it does not start with the MCAP "
                             "magic bytes)")
    fh.seek(0)
    return fh


def read_episode(path: str | Path, decode_topics: bool = True) -> Episode:
    path = Path(path)
    fh = _open(path)
    try:
        complete = True
        try:
            reader = SeekingReader(fh, validate_crcs=True)
            summary = reader.get_summary()
            if summary is None:
                raise McapError("no summary")
            attachments = {a.name: a.data for a in reader.iter_attachments()}
            metadata = {m.name: m.metadata for m in reader.iter_metadata()}
            messages = reader.iter_messages(log_time_order=False)
        except Exception:  # noqa: BLE001 - no summary: the writer died; read as a stream
            complete = False
            attachments, metadata, messages = _stream(fh)
        if "episode.json" not in attachments:
            raise RecordingError(f"{path} is an MCAP file but not an ilfas-cosim episode "
                                 "recording (no episode.json attachment)")
        info = _episode_info(path, attachments["episode.json"])
        meta = metadata.get("episode", {})
        summary_ = {k: _maybe_json(v) for k, v in meta.items()}
        ships = [str(s) for s in info["ships"]]
        raw: dict[str, list[bytes]] = {}
        try:
            for _schema, channel, message in messages:
                raw.setdefault(channel.topic, []).append(message.data)
        except Exception:  # noqa: BLE001 - a corrupt chunk inside a whole file (CRC): keep
            complete = False  # every record before it, as for a cut file
            attachments, metadata, messages = _stream(fh)
            raw = {}
            for _schema, channel, message in messages:
                raw.setdefault(channel.topic, []).append(message.data)
        ep = Episode(path, info, summary_, complete and bool(meta), attachments, ships)
        ep.topics = {t: len(v) for t, v in raw.items()}
        if decode_topics:
            try:
                _decode(ep, raw)
            except (ValueError, TypeError, KeyError, IndexError) as e:
                raise RecordingError(f"{path}: a message does not decode as its topic's "
                                     f"schema ({e}); the recording is damaged: try "
                                     "'ilfas-cosim replay FILE --recover OUT'") from None
        return ep
    finally:
        fh.close()


def _episode_info(path: Path, data: bytes) -> dict:
    """The ``episode.json`` attachment, checked: a JSON object naming its ships."""
    try:
        info = json.loads(data)
    except (ValueError, UnicodeDecodeError):
        info = None
    if not isinstance(info, dict) or not isinstance(info.get("ships"), list) \
            or not info["ships"]:
        raise RecordingError(f"{path}: its episode.json attachment is not a JSON object with "
                             "a list of ships; the recording is damaged or not ours")
    return info


def _stream(fh: BinaryIO):
    """Every complete record of a file without a summary, up to where it breaks off."""
    fh.seek(0)
    channels, messages, attachments, metadata = {}, [], {}, {}
    try:
        for record in StreamReader(fh, skip_magic=False, validate_crcs=True).records:
            if isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message) and record.channel_id in channels:
                messages.append((None, channels[record.channel_id], record))
            elif isinstance(record, Attachment):
                attachments[record.name] = record.data
            elif isinstance(record, Metadata):
                metadata[record.name] = record.metadata
    except Exception:  # noqa: BLE001 - a truncated or corrupt tail: keep what came before
        pass
    return attachments, metadata, messages


def _maybe_json(v: str):
    try:
        return json.loads(v)
    except (json.JSONDecodeError, TypeError):
        return v


def _decode(ep: Episode, raw: dict[str, list[bytes]]) -> None:
    n_steps = None
    for kind, name in PER_SHIP.items():
        ep.per_ship[kind] = {}
        dt = ROS2[name][1]
        for sid in ep.ships:
            rows = raw.get(f"/ships/{sid}/{kind}", [])
            if rows:
                ep.per_ship[kind][sid] = np.frombuffer(b"".join(r[4:] for r in rows), dt)
            else:
                ep.per_ship[kind][sid] = np.zeros(0, dt)
            n = len(ep.per_ship[kind][sid])
            n_steps = n if n_steps is None else min(n_steps, n)
    for sid in ep.ships:
        rows = raw.get(f"/ships/{sid}/observation", [])
        ep.observations[sid] = (np.stack([decode("Observation", r) for r in rows])
                                if rows else np.zeros((0, 0), np.float32))
    env = raw.get("/environment", [])
    ep.environment = np.frombuffer(b"".join(r[4:] for r in env), ROS2["Environment"][1])
    ep.events = [json.loads(r) for r in raw.get("/case/events", [])]
    # a crash can cut a step between topics: keep the steps every topic has
    if n_steps is not None:
        for kind in ep.per_ship:
            for sid in ep.ships:
                ep.per_ship[kind][sid] = ep.per_ship[kind][sid][:n_steps]


def mcap_info(path: str | Path) -> str:
    """The summary ``mcap info`` (the MCAP CLI) prints, read from the file's summary section
    with the official reader: library, profile, messages, duration, chunk compression,
    channels with their counts and schemas, attachments, metadata. A file without a summary
    (cut) says so."""
    from mcap.reader import make_reader

    path = Path(path)
    with _open(path) as fh:
        reader = make_reader(fh)
        header = reader.get_header()
        summary = reader.get_summary()
    if summary is None or summary.statistics is None:
        return f"{path}: no summary (the file was cut); 'replay FILE --recover OUT' rewrites it"
    st = summary.statistics
    span = (st.message_end_time - st.message_start_time) / 1e9
    lines = [f"library: {header.library}", f"profile: {header.profile}",
             f"messages: {st.message_count}", f"duration: {span:.3f}s",
             f"start: {st.message_start_time / 1e9:.3f}",
             f"end: {st.message_end_time / 1e9:.3f}"]
    by = {}
    for c in summary.chunk_indexes:
        n, comp, raw = by.get(c.compression or "none", (0, 0, 0))
        by[c.compression or "none"] = (n + 1, comp + c.compressed_size,
                                       raw + c.uncompressed_size)
    lines.append("compression:")
    total = len(summary.chunk_indexes)
    for name, (n, comp, raw) in by.items():
        ratio = 100.0 * (1.0 - comp / raw) if raw else 0.0
        lines.append(f"\t{name}: [{n}/{total} chunks] [{raw / 1024:.2f} KiB/"
                     f"{comp / 1024:.2f} KiB ({ratio:.2f}%)]")
    lines.append("channels:")
    width = max((len(c.topic) for c in summary.channels.values()), default=0)
    for cid, c in sorted(summary.channels.items()):
        n = st.channel_message_counts.get(cid, 0)
        rate = n / span if span > 0 else 0.0
        schema = summary.schemas.get(c.schema_id)
        name = f"{schema.name} [{schema.encoding}]" if schema else "(no schema)"
        lines.append(f"\t({cid}) {c.topic:<{width}s}  {n:6d} msgs ({rate:.2f} Hz)   : "
                     f"{name} [{c.message_encoding}]")
    lines += [f"attachments: {st.attachment_count}", f"metadata: {st.metadata_count}"]
    return "\n".join(lines)
