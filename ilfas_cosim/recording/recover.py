"""Making a cut recording whole again: every complete record, rewritten as a valid MCAP.

A file whose writer died (power loss, kill -9) has no summary or footer and may end inside
a record or chunk; MCAP readers that need the summary (the ``mcap`` package's
``make_reader``) see nothing in it. :func:`recover` reads it as a stream up to where it
breaks off and writes the same schemas, channels, attachments, messages and metadata, in
their order, to a new file with a summary, chunk indexes and CRCs.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from .mcap_file import McapFile
from .reader import RecordingError, _open


@dataclass
class CutFile:
    """The complete records of a recording, in file order."""

    profile: str = ""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    records: list = field(default_factory=list)  # Channel | Attachment | Message | Metadata
    complete: bool = False  # it read to the end without a break
    messages: int = 0


def read_cut(path: Path) -> CutFile:
    """Every record of ``path`` up to the first that is cut or corrupt (CRCs checked)."""
    cut = CutFile()
    with _open(path) as fh:
        try:
            for record in StreamReader(fh, skip_magic=False, validate_crcs=True).records:
                if isinstance(record, Header):
                    cut.profile = record.profile
                elif isinstance(record, Schema):
                    cut.schemas[record.id] = record
                elif isinstance(record, Channel):
                    cut.channels[record.id] = record
                    cut.records.append(record)
                elif isinstance(record, Message) and record.channel_id in cut.channels:
                    cut.records.append(record)
                    cut.messages += 1
                elif isinstance(record, (Attachment, Metadata)):
                    cut.records.append(record)
            cut.complete = True
        except Exception:  # noqa: BLE001 - a truncated or corrupt tail: keep what came before
            pass
    return cut


def copy_records(cut: CutFile, out: McapFile, channel_ids: dict[str, int] | None = None,
                 ) -> int:
    """Write ``cut``'s attachments, messages and metadata to ``out``, messages of one log
    time as one chunk. ``channel_ids`` maps topics to channels ``out`` already has;
    without it the schemas and channels are copied too. Returns the last log time [ns]
    (-1: no message)."""
    schema_ids: dict[int, int] = {}
    ids = dict(channel_ids or {})
    by_channel: dict[int, int] = {}
    last, pending = -1, False
    for r in cut.records:
        if isinstance(r, Channel):
            if r.topic not in ids:
                if channel_ids is not None:
                    continue  # a topic the episode file does not have: not ours
                s = cut.schemas.get(r.schema_id)
                if s is not None and s.id not in schema_ids:
                    schema_ids[s.id] = out.schema(s.name, s.encoding, s.data)
                ids[r.topic] = out.channel(r.topic, r.message_encoding,
                                           schema_ids.get(r.schema_id, 0), r.metadata)
            by_channel[r.id] = ids[r.topic]
        elif isinstance(r, Message):
            if r.channel_id not in by_channel:
                continue
            if pending and r.log_time != last:
                out.end_step()
            out.add(by_channel[r.channel_id], r.log_time, r.data)
            last, pending = max(last, r.log_time), True
        elif isinstance(r, Attachment):
            out.attach(r.name, r.media_type, r.data, r.log_time)
        elif isinstance(r, Metadata):
            out.metadata(r.name, r.metadata)
    out.end_step()
    return last


def recover(src: Path, dst: Path) -> CutFile:
    """Rewrite ``src`` (cut or whole) into a valid MCAP at ``dst``; the original is left as
    it is. Returns what was read."""
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise RecordingError(f"recover writes a new file: give an output other than {src}")
    cut = read_cut(src)
    if not cut.records:
        raise RecordingError(f"{src} holds no complete record to recover")
    tmp = dst.with_name(dst.name + ".tmp")
    try:
        out = McapFile(tmp, profile=cut.profile)
        copy_records(cut, out)
        out.close()
        os.replace(tmp, dst)
    except OSError as e:
        raise RecordingError(f"cannot write {dst} ({e.strerror}); give a writable --recover "
                             "path") from None
    finally:
        if tmp.exists():
            tmp.unlink()
    return cut
