"""Read flight logs, finished or truncated, with mcap's own record parsing throughout.

A finished file (footer and summary present) is opened with mcap's ``SeekingReader``: header, summary
(schemas, channels, statistics, chunk indexes), metadata and attachments come from it. Each topic's log
times come from the chunks' MessageIndex records (read by mcap's ``StreamReader`` at the offsets the chunk
index gives), so topics nobody asked to decode (raw MAVLink, ``/pose``, ``/tf``: the bulk of a log) are
never parsed message by message; the messages of the topics asked for are read by mcap's ``StreamReader``
at their indexed offsets inside the decompressed chunk and JSON-decoded in one batch per topic. Per-topic
counts are checked against the summary's Statistics; any disagreement falls back to streaming.

A file cut short (crash, SIGKILL, power loss, copy interrupted) has no summary: it is streamed with mcap's
``StreamReader`` up to the break. A chunk cut in the middle is decompressed as far as its zstd data goes
(zstandard's ``decompressobj``) and those bytes are read with mcap's ``StreamReader`` too, stopping at the
incomplete last record (its end-of-data error).

Integrity: a file whose bytes are wrong is "damaged" (not "finished"), with the reason: a chunk whose
CRC (of its records) fails or whose data does not decompress, a data section or summary CRC that does not
match (the data section CRC is in the DataEnd record and is checked by mcap's ``StreamReader``; the summary
CRC in the footer covers the summary section and the footer's fields), a message index or statistics
record that disagrees with the chunks, or a stream that breaks before the footer of a file that does end
with the closing magic (the writer finished; what follows the break is unreadable). A damaged file is read
as far as it can be: every chunk that can still be parsed is kept. A file with no record at all (only the
magic, or a broken header) is an error: there is nothing to review.

Speed: mcap's Python parsing costs several microseconds per record, so reading a long log takes seconds
to tens of seconds (``benchmarks/review_speed.py``); ``progress`` lets a caller show how far it got.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    ChunkIndex,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    Schema,
)
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.summary import Summary

from offboard.errors import LogError
from offboard.recording.stream import (
    DAMAGED,
    FINISHED,
    FOOTER_BYTES,
    MAX_LOG_TIME_NS,
    MCAP_MAGIC,
    TRUNCATED,
    IntegrityError,
    Progress,
    StreamState,
    _describe,
    check_data_section_crc,
    chunk_records,
    decompress_chunk,
    ends_with_magic,
    stream_records,
    summary_crc_problem,
)


@dataclass
class LogAttachment:
    name: str
    media_type: str
    data: bytes
    log_time_ns: int
    create_time_ns: int


@dataclass
class TopicData:
    topic: str
    schema_name: str
    log_time_ns: np.ndarray  # int64, sorted ascending
    messages: list[dict[str, Any]] | None  # decoded, in log-time order (None if not decoded)

    @property
    def count(self) -> int:
        return len(self.log_time_ns)


@dataclass
class FlightLog:
    path: Path
    status: str  # "finished", "truncated" (cut short) or "damaged" (bytes wrong)
    error: str | None  # what broke the stream (truncated) or what is wrong (damaged); None when finished
    metadata: dict[str, dict[str, str]]
    attachments: list[LogAttachment]
    topics: dict[str, TopicData]
    schemas: dict[str, tuple[str, str, bytes]]  # topic -> (schema name, encoding, data)
    library: str = ""
    indexed: bool = False  # read through the summary and message indexes (else streamed record by record)

    @property
    def finished(self) -> bool:
        return self.status == FINISHED

    @property
    def integrity(self) -> str:
        """``finished``, ``truncated: <what broke>`` or ``damaged: <what is wrong>``."""
        return self.status if self.status == FINISHED else f"{self.status}: {self.error}"

    def messages(self, topic: str) -> list[dict[str, Any]]:
        data = self.topics.get(topic)
        if data is None or data.messages is None:
            return []
        return data.messages

    def count(self, topic: str) -> int:
        data = self.topics.get(topic)
        return 0 if data is None else data.count

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    @property
    def time_range_ns(self) -> tuple[int, int] | None:
        firsts = [int(t.log_time_ns[0]) for t in self.topics.values() if t.count]
        lasts = [int(t.log_time_ns[-1]) for t in self.topics.values() if t.count]
        return (min(firsts), max(lasts)) if firsts else None


def check_log_path(path: str | Path) -> Path:
    """A readable, non-empty file that starts with the MCAP magic, or a one-line LogError."""
    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: no such file")
    if not p.is_file():
        raise LogError(f"{p}: not a regular file")
    try:
        with open(p, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise LogError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if not head:
        raise LogError(f"{p}: empty file, not an MCAP log")
    if head != MCAP_MAGIC[: len(head)] or len(head) < len(MCAP_MAGIC):
        raise LogError(f"{p}: not an MCAP file (bad magic)")
    return p


# --- streaming (truncation-tolerant) -------------------------------------------------------------------


def _index_inside(record: MessageIndex, index: ChunkIndex) -> bool:
    """A message index's times and offsets lie inside its chunk, which ends before MAX_LOG_TIME_NS."""
    t = [r[0] for r in record.records]
    off = [r[1] for r in record.records]
    return not (
        min(t) < index.message_start_time
        or max(t) > index.message_end_time
        or min(off) < 0
        or max(off) >= index.uncompressed_size
        or index.message_end_time > MAX_LOG_TIME_NS
    )


class _Collector:
    def __init__(self, decode: Callable[[str], bool]) -> None:
        self.decode = decode
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.times: dict[int, list[int]] = {}
        self.raw: dict[int, list[bytes]] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: list[LogAttachment] = []
        self.invalid = 0  # messages dropped for an impossible log time

    def channel(self, channel: Channel) -> None:
        self.channels[channel.id] = channel

    def _times_of(self, cid: int) -> list[int] | None:
        times = self.times.get(cid)
        if times is None:
            channel = self.channels.get(cid)
            if channel is None:
                return None  # no channel record survived for it: nothing can decode it
            times = self.times[cid] = []
            if self.decode(channel.topic):
                self.raw[cid] = []
        return times

    def message(self, message: Message) -> None:
        if not 0 <= message.log_time <= MAX_LOG_TIME_NS:
            self.invalid += 1
            return
        times = self._times_of(message.channel_id)
        if times is None:
            return
        times.append(message.log_time)
        raw = self.raw.get(message.channel_id)
        if raw is not None:
            raw.append(message.data)

    def indexed_chunk(self, f: IO[bytes], index: ChunkIndex, verify_crc: bool = False) -> None:
        """One chunk of a finished file: log times from its MessageIndex records; messages (read by
        mcap at their indexed offsets) only for the channels to decode. ``verify_crc`` (a file without a
        data section CRC, which would cover the message indexes and compressed chunks): check that the
        message indexes stay inside the chunk, and decompress and CRC-check the chunk even when nothing
        in it is decoded."""
        indexes = self._message_indexes(f, index, verify_crc)
        if not indexes:  # a writer that wrote no message index: read the whole chunk
            self._whole_chunk(f, index)
            return
        for mi in indexes:
            times = self._times_of(mi.channel_id)
            if times is None:
                raise McapError(f"message index for unknown channel {mi.channel_id}")
            times.extend([t for t, _offset in mi.records])
        decoded = [mi for mi in indexes if mi.channel_id in self.raw]
        if not decoded:
            if verify_crc:
                decompress_chunk(self._chunk(f, index))
            return  # nothing to decode: the chunk itself is not even read
        self._decode_indexed(f, index, decoded)

    @staticmethod
    def _message_indexes(f: IO[bytes], index: ChunkIndex, verify_crc: bool) -> list[MessageIndex]:
        """The chunk's MessageIndex records in file order, each checked to be the channel's (and, with
        ``verify_crc``, to point inside the chunk)."""
        indexes: list[MessageIndex] = []
        for cid, offset in sorted(index.message_index_offsets.items(), key=lambda item: item[1]):
            f.seek(offset)
            record = next(StreamReader(f, skip_magic=True).records)
            if not isinstance(record, MessageIndex) or record.channel_id != cid:
                raise IntegrityError(f"no message index for channel {cid} at byte {offset}")
            if verify_crc and record.records and not _index_inside(record, index):
                raise IntegrityError(
                    f"message index of channel {cid} at byte {offset} points outside its chunk"
                )
            indexes.append(record)
        return indexes

    def _whole_chunk(self, f: IO[bytes], index: ChunkIndex) -> None:
        chunk = self._chunk(f, index)
        for record in chunk_records(decompress_chunk(chunk), exact=not chunk.uncompressed_crc):
            if isinstance(record, Message):
                if record.channel_id not in self.channels:
                    raise McapError(f"message on unknown channel {record.channel_id}")
                self.message(record)

    def _decode_indexed(self, f: IO[bytes], index: ChunkIndex, decoded: list[MessageIndex]) -> None:
        """The messages of the decoded channels, read at their indexed offsets in the decompressed chunk."""
        buf = io.BytesIO(decompress_chunk(self._chunk(f, index)))  # CRC-checked; offsets checked below
        records = StreamReader(buf, skip_magic=True, emit_chunks=True).records
        for mi in decoded:
            raw = self.raw[mi.channel_id]
            for log_time, offset in mi.records:
                buf.seek(offset)  # mcap's reader reads exactly one record per step, from where we seek
                message = next(records)
                if (
                    not isinstance(message, Message)
                    or message.channel_id != mi.channel_id
                    or message.log_time != log_time
                ):
                    raise IntegrityError(f"message index of channel {mi.channel_id} disagrees with its chunk")
                raw.append(message.data)

    @staticmethod
    def _chunk(f: IO[bytes], index: ChunkIndex) -> Chunk:
        f.seek(index.chunk_start_offset)
        chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True).records)
        if not isinstance(chunk, Chunk):
            raise McapError(f"no chunk at offset {index.chunk_start_offset}")
        return chunk

    @staticmethod
    def _decode_all(raw: list[bytes]) -> list[dict[str, Any]]:
        try:
            out = json.loads(b"[" + b",".join(raw) + b"]")
            if len(out) == len(raw) and all(isinstance(v, dict) for v in out):
                return list(out)
        except (ValueError, RecursionError):
            pass
        values = []
        for item in raw:
            try:
                values.append(json.loads(item))
            except (ValueError, RecursionError):
                values.append({"_undecodable": True})
        return [v if isinstance(v, dict) else {"_undecodable": True} for v in values]

    def build(self, path: Path, status: str, error: str | None, library: str) -> FlightLog:
        topics: dict[str, TopicData] = {}
        schemas: dict[str, tuple[str, str, bytes]] = {}
        for channel in self.channels.values():
            schema = self.schemas.get(channel.schema_id)
            if schema is not None:
                schemas[channel.topic] = (schema.name, schema.encoding, schema.data)
        for cid, times in self.times.items():
            if not times:
                continue  # listed below with the channels that have no messages
            channel = self.channels[cid]
            t = np.asarray(times, dtype=np.int64)
            order = np.argsort(t, kind="stable")
            raw = self.raw.get(cid)
            msgs = self._decode_all(raw) if raw is not None else None
            if msgs is not None and not np.all(order[:-1] < order[1:]):
                msgs = [msgs[i] for i in order]
            t = t[order]
            schema = self.schemas.get(channel.schema_id)
            if channel.topic in topics:  # the same topic on two channels: merge
                old = topics[channel.topic]
                t_all = np.concatenate([old.log_time_ns, t])
                order = np.argsort(t_all, kind="stable")
                merged = None
                if old.messages is not None and msgs is not None:
                    both = old.messages + msgs
                    merged = [both[i] for i in order]
                topics[channel.topic] = TopicData(channel.topic, old.schema_name, t_all[order], merged)
            else:
                topics[channel.topic] = TopicData(
                    channel.topic, schema.name if schema else "", t, msgs if msgs is not None else None
                )
        for channel in self.channels.values():  # channels with no messages still show up, empty
            if channel.topic not in topics:
                schema = self.schemas.get(channel.schema_id)
                decoded: list[dict[str, Any]] | None = [] if self.decode(channel.topic) else None
                topics[channel.topic] = TopicData(
                    channel.topic, schema.name if schema else "", np.zeros(0, dtype=np.int64), decoded
                )
        return FlightLog(path, status, error, self.metadata, self.attachments, topics, schemas, library)


def _decider(topics: Iterable[str] | None) -> Callable[[str], bool]:
    if topics is None:
        return lambda topic: True
    wanted = set(topics)
    return lambda topic: topic in wanted


def read_log(
    path: str | Path,
    topics: Iterable[str] | None = None,
    *,
    attachments: bool = True,
    progress: Progress | None = None,
) -> FlightLog:
    """Read a log. ``topics``: which topics to JSON-decode (None = all); all topics get counts/times.
    ``progress(done_bytes, total_bytes)`` is called as the read goes (once per chunk)."""
    p = check_log_path(path)
    decide = _decider(topics)
    try:
        with open(p, "rb") as f:
            try:
                return _read_indexed(p, f, decide, attachments, progress)
            except (OSError, LogError):
                raise
            except Exception as exc:
                # no summary, or a damaged one: read what the data section holds, record by record
                problem = _describe(exc) if isinstance(exc, IntegrityError | CRCValidationError) else None
                f.seek(0)
                log = _read_streaming(p, f, decide, attachments, progress)
                if problem is not None and log.status == FINISHED:  # the data is whole, its index is not
                    log.status, log.error = DAMAGED, problem
                return log
    except OSError as exc:
        raise LogError(f"{p}: cannot read: {exc.strerror or exc}") from None


def _summary(f: IO[bytes]) -> tuple[SeekingReader, Summary, Footer, int]:
    """The footer, closing magic and summary of a finished file, each checked: (reader, summary, footer,
    file size)."""
    size = f.seek(0, io.SEEK_END)
    if size < 2 * len(MCAP_MAGIC) + FOOTER_BYTES:
        raise McapError("too short for a footer")
    footer_start = size - len(MCAP_MAGIC) - FOOTER_BYTES
    f.seek(footer_start)
    footer = next(StreamReader(f, skip_magic=True).records)
    if not isinstance(footer, Footer):
        raise McapError("no footer")
    if not ends_with_magic(f, size):
        raise IntegrityError("the closing MCAP magic after the footer is wrong")
    problem = summary_crc_problem(f, footer, footer_start)
    if problem:
        raise IntegrityError(problem)
    f.seek(0)
    reader = SeekingReader(f, validate_crcs=True)
    summary = reader.get_summary()
    if summary is None or not summary.chunk_indexes or summary.statistics is None:
        raise McapError("no summary")
    return reader, summary, footer, size


def _check_counts(summary: Summary, col: _Collector) -> None:
    """The indexes hold as many messages as the statistics say, per channel (when kept) and in all."""
    stats = summary.statistics
    if stats is None:  # _summary refused it already
        raise McapError("no summary")
    counts = stats.channel_message_counts  # per-topic counts, when the writer kept them
    for cid in (set(counts) | set(col.times)) if counts else ():
        if counts.get(cid, 0) != len(col.times.get(cid, ())):
            raise IntegrityError(
                f"statistics say {counts.get(cid, 0)} messages on channel {cid}, the index has "
                f"{len(col.times.get(cid, ()))}"
            )
    got = sum(len(v) for v in col.times.values())
    if got != stats.message_count:
        raise IntegrityError(f"summary says {stats.message_count} messages, chunks hold {got}")


def _read_indexed(
    p: Path, f: IO[bytes], decide: Callable[[str], bool], attachments: bool, progress: Progress | None
) -> FlightLog:
    reader, summary, footer, size = _summary(f)
    library = reader.get_header().library
    data_crc = check_data_section_crc(f, footer)
    col = _Collector(decide)
    col.schemas.update(summary.schemas)
    for channel in summary.channels.values():
        col.channel(channel)
    for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        col.indexed_chunk(f, index, verify_crc=not data_crc)
        if progress is not None:
            progress(index.chunk_start_offset + index.chunk_length + index.message_index_length, size)
    _check_counts(summary, col)
    for record in reader.iter_metadata():
        col.metadata[record.name] = dict(record.metadata)
    if attachments:
        for att in reader.iter_attachments():
            col.attachments.append(
                LogAttachment(att.name, att.media_type, bytes(att.data), att.log_time, att.create_time)
            )
    if progress is not None:
        progress(size, size)
    log = col.build(p, FINISHED, None, library)
    log.indexed = True
    return log


def _read_streaming(
    p: Path, f: IO[bytes], decide: Callable[[str], bool], attachments: bool, progress: Progress | None
) -> FlightLog:
    col = _Collector(decide)
    state = StreamState()
    library = ""
    for record in stream_records(f, state, progress):
        if isinstance(record, Message):
            col.message(record)
        elif isinstance(record, Channel):
            col.channel(record)
        elif isinstance(record, Schema):
            col.schemas[record.id] = record
        elif isinstance(record, Metadata):
            col.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            if attachments:
                col.attachments.append(
                    LogAttachment(
                        record.name,
                        record.media_type,
                        bytes(record.data),
                        record.log_time,
                        record.create_time,
                    )
                )
        elif isinstance(record, Header):
            library = record.library
    if state.records == 0:
        size = f.seek(0, io.SEEK_END)
        raise LogError(
            f"{p}: no data (the file holds only the MCAP magic)"
            if size == len(MCAP_MAGIC)
            else f"{p}: no data (no readable MCAP record: {state.error})"
        )
    if col.invalid:
        state.damage(f"{col.invalid} messages with an impossible log time")
    status = state.status
    return col.build(p, status, None if status == FINISHED else state.error, library)


__all__ = [
    "DAMAGED",
    "FINISHED",
    "TRUNCATED",
    "FlightLog",
    "IntegrityError",
    "LogAttachment",
    "Progress",
    "StreamState",
    "TopicData",
    "check_log_path",
    "chunk_records",
    "decompress_chunk",
    "read_log",
    "stream_records",
]
