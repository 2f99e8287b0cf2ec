"""A lean MCAP writer: buffered steps become one compressed chunk, flushed at ``end_step``.

The ``mcap`` package's ``Writer`` spends 6-9 µs of Python per message here, which for the
twenty-odd messages of a decision step would cost more than the step itself. This writer
packs each step's message records with one ``struct`` call into a buffer; ``end_step``
compresses what is buffered (zstd) as one chunk, writes the chunk and its message indexes
and flushes the file (the recorder calls it every few steps). So a crash mid-episode leaves
every written chunk readable (by a streaming reader),
and ``close()`` adds the summary (schemas, channels, statistics, chunk, attachment and
metadata indexes) that indexed readers use. Every record but Message, Chunk and Message
Index (the per-step ones, packed by hand) is written with the ``mcap`` package's own record
classes; tests read the files back with the ``mcap`` reader.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
_MESSAGE = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log, publish
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, length, start, end, uncompressed size, crc
_LIBRARY = "ilfas-cosim lean writer"
_ONE_INDEX = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"),
                       ("bytes", "<u4"), ("time", "<u8"), ("offset", "<u8")])  # 31 bytes


class McapFile:
    """Write one MCAP file: register schemas and channels, ``add`` messages, ``end_step``
    after each decision (one chunk), ``close`` at the end."""

    def __init__(self, path: str | Path, profile: str = "") -> None:
        self.path = Path(path)
        self._f = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._f.write(MAGIC)
        self._rb = RecordBuilder()
        Header(profile=profile, library=_LIBRARY).write(self._rb)
        self._flush_records()
        self._zstd = zstandard.ZstdCompressor(level=1)
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        self._buf = bytearray()
        self._formats: dict[tuple[int, ...], struct.Struct] = {}
        self._index: dict[int, list[tuple[int, int]]] = {}
        self._t0 = self._t1 = None  # chunk time range
        self._first = self._last = None  # file time range
        self._messages = 0
        self._closed = False

    # -- definitions ---------------------------------------------------------------------------
    def schema(self, name: str, encoding: str, data: bytes) -> int:
        s = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(s)
        s.write(self._rb)
        self._flush_records()
        return s.id

    def channel(self, topic: str, message_encoding: str, schema_id: int,
                metadata: dict[str, str] | None = None) -> int:
        c = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                    schema_id=schema_id, metadata=dict(metadata or {}))
        self._channels.append(c)
        self._counts[c.id] = 0
        c.write(self._rb)
        self._flush_records()
        return c.id

    def channels(self) -> list[Channel]:
        return list(self._channels)

    def schemas(self) -> list[Schema]:
        return list(self._schemas)

    # -- data ----------------------------------------------------------------------------------
    def add(self, channel_id: int, log_time: int, data: bytes) -> None:
        """Buffer one message of the step in progress (``log_time`` in ns)."""
        seq = self._counts[channel_id]
        self._counts[channel_id] = seq + 1
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = []
        index.append((log_time, len(self._buf)))
        self._buf += _MESSAGE.pack(Opcode.MESSAGE, 22 + len(data), channel_id, seq, log_time,
                                   log_time)
        self._buf += data
        if self._t0 is None or log_time < self._t0:
            self._t0 = log_time
        if self._t1 is None or log_time > self._t1:
            self._t1 = log_time
        self._messages += 1

    def add_step(self, log_time: int, channels: list[int], payloads: list[bytes]) -> None:
        """Buffer many messages of one time at once: one ``struct.pack`` for all of them."""
        n = len(channels)
        if not n:
            return
        key = tuple(len(p) for p in payloads)
        fmt = self._formats.get(key)
        if fmt is None:
            fmt = self._formats[key] = struct.Struct(
                "<" + "".join(f"BQHIQQ{m}s" for m in key))
        counts, base = self._counts, len(self._buf)
        args, at = [], base
        for cid, payload in zip(channels, payloads):
            seq = counts[cid]
            counts[cid] = seq + 1
            index = self._index.get(cid)
            if index is None:
                index = self._index[cid] = []
            index.append((log_time, at))
            at += 31 + len(payload)
            args += (Opcode.MESSAGE, 22 + len(payload), cid, seq, log_time, log_time, payload)
        self._buf += fmt.pack(*args)
        if self._t0 is None or log_time < self._t0:
            self._t0 = log_time
        if self._t1 is None or log_time > self._t1:
            self._t1 = log_time
        self._messages += n

    def end_step(self) -> None:
        """Write the buffered messages as one compressed chunk with its indexes; flush."""
        if not self._buf:
            return
        raw = bytes(self._buf)
        packed = self._zstd.compress(raw)
        start = self._f.tell()
        compression = b"zstd"
        head = _CHUNK_HEAD.pack(Opcode.CHUNK, 8 + 8 + 8 + 4 + 4 + len(compression) + 8 +
                                len(packed), self._t0, self._t1, len(raw), zlib.crc32(raw))
        self._f.write(head + struct.pack("<I", len(compression)) + compression +
                      struct.pack("<Q", len(packed)) + packed)
        chunk_length = self._f.tell() - start
        index_start = self._f.tell()
        if all(len(e) == 1 for e in self._index.values()):
            # the usual step, one message per channel: all Message Index records at once
            cids = np.fromiter(self._index, np.uint16, len(self._index))
            records = np.zeros(len(cids), _ONE_INDEX)
            records["opcode"], records["length"], records["bytes"] = Opcode.MESSAGE_INDEX, 22, 16
            records["channel"] = cids
            entry = np.array([e[0] for e in self._index.values()], np.uint64)
            records["time"], records["offset"] = entry[:, 0], entry[:, 1]
            offsets = dict(zip(self._index, (index_start + 31 * np.arange(len(cids))).tolist()))
            blob = records.tobytes()
        else:
            offsets, parts, at = {}, [], index_start
            for cid, entries in self._index.items():
                n = len(entries)
                record = struct.pack(f"<BQHI{2 * n}Q", Opcode.MESSAGE_INDEX, 6 + 16 * n, cid,
                                     16 * n, *[x for e in entries for x in e])
                offsets[cid] = at
                at += len(record)
                parts.append(record)
            blob = b"".join(parts)
        index_length = len(blob)
        self._f.write(blob)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._t0, message_end_time=self._t1, chunk_start_offset=start,
            chunk_length=chunk_length, message_index_offsets=offsets,
            message_index_length=index_length, compression="zstd", compressed_size=len(packed),
            uncompressed_size=len(raw)))
        self._first = self._t0 if self._first is None else min(self._first, self._t0)
        self._last = self._t1 if self._last is None else max(self._last, self._t1)
        self._buf.clear()
        self._index = {}
        self._t0 = self._t1 = None
        self._f.flush()

    def attach(self, name: str, media_type: str, data: bytes, log_time: int = 0) -> None:
        self.end_step()
        offset = self._f.tell()
        Attachment(log_time=log_time, create_time=log_time, name=name, media_type=media_type,
                   data=data).write(self._rb)
        length = self._rb.count
        self._flush_records()
        self._attachment_indexes.append(AttachmentIndex(
            offset=offset, length=length, log_time=log_time, create_time=log_time,
            data_size=len(data), name=name, media_type=media_type))
        self._f.flush()

    def metadata(self, name: str, values: dict[str, str]) -> None:
        self.end_step()
        offset = self._f.tell()
        Metadata(name=name, metadata={k: str(v) for k, v in values.items()}).write(self._rb)
        length = self._rb.count
        self._flush_records()
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))
        self._f.flush()

    # -- end -----------------------------------------------------------------------------------
    def close(self) -> None:
        """Finish the data section and write the summary and footer."""
        if self._closed:
            return
        self.end_step()
        DataEnd(data_section_crc=0).write(self._rb)
        self._flush_records()
        summary_start = self._f.tell()
        sb = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: int, records: Sequence[McapRecord]) -> None:
            begin = sb.count
            for r in records:
                r.write(sb)
            if sb.count > begin:
                offsets.append(SummaryOffset(group_opcode=opcode,
                                             group_start=summary_start + begin,
                                             group_length=sb.count - begin))

        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [Statistics(
            message_count=self._messages, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=len(self._attachment_indexes),
            metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=self._first or 0, message_end_time=self._last or 0,
            channel_message_counts=dict(self._counts))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + sb.count
        for o in offsets:
            o.write(sb)
        summary = sb.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start,
                                     summary_offset_start), crc)
        self._f.write(summary)
        Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
               summary_crc=crc).write(self._rb)
        self._flush_records()
        self._f.write(MAGIC)
        self._f.close()
        self._closed = True

    def _flush_records(self) -> None:
        self._f.write(self._rb.end())

    def __enter__(self) -> McapFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
