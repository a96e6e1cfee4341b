"""Read flight logs, finished or truncated.

A finished file (footer and summary present) is opened with mcap's ``SeekingReader``: header, summary
(schemas, channels, statistics, chunk indexes), metadata and attachments come from it, and each chunk
record is read with mcap's ``Chunk.read``. A file cut short (crash, SIGKILL, power loss, copy interrupted)
has no summary: it is streamed with mcap's ``StreamReader`` up to the break. A chunk cut in the middle is
decompressed as far as its zstd data goes and its complete records are kept.

Speed: mcap's Python reader spends ~10-35 us on every message (a dozen small reads), which makes a
10-minute 250 Hz log with raw MAVLink (2 million messages) take minutes. So inside a decompressed chunk
this module walks the records itself (opcode u8, length u64, and for messages the fixed 22-byte head:
channel u16, sequence u32, log time u64, publish time u64); schema and channel records found there are
still parsed by mcap. ``tests/integration/test_recording.py`` checks this walk against mcap's reader
message for message. Only the topics asked for are JSON-decoded (in one batch per topic); every topic
still gets its count and log times.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, NamedTuple

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, Footer, Metadata, Schema
from mcap.stream_reader import StreamReader, get_chunk_data_stream

from offboard.errors import LogError

MCAP_MAGIC = b"\x89MCAP0\r\n"
FINISHED = "finished"
TRUNCATED = "truncated"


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
    status: str  # "finished" or "truncated"
    error: str | None  # what broke the stream, for a truncated file
    metadata: dict[str, dict[str, str]]
    attachments: list[LogAttachment]
    topics: dict[str, TopicData]
    schemas: dict[str, tuple[str, str, bytes]]  # topic -> (schema name, encoding, data)
    library: str = ""

    @property
    def finished(self) -> bool:
        return self.status == FINISHED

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
        raise LogError(f"{p}: not a file")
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


@dataclass
class StreamState:
    """Where a streamed read ended: a footer (finished) or an error (truncated)."""

    footer: bool = False
    error: str | None = None
    partial_chunk_messages: int = 0
    records: int = 0


class RawMessage(NamedTuple):
    channel_id: int
    sequence: int
    log_time: int
    publish_time: int
    data: bytes


_RECORD_HEAD = struct.Struct("<BQ")  # opcode, record length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time (22 bytes)


class ChunkCRCError(McapError):
    pass


def decompress_chunk(chunk: Chunk, validate_crc: bool = True) -> bytes:
    """The chunk's records as bytes (zstd/lz4/none), CRC-checked when the writer stored one."""
    if chunk.compression == "zstd":
        data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "":
        data = bytes(chunk.data)
    else:  # lz4 and anything else mcap knows: let mcap decompress it
        stream, length = get_chunk_data_stream(chunk, validate_crc=False)
        data = stream.read(length)
    if validate_crc and chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ChunkCRCError(f"chunk CRC mismatch (stored {chunk.uncompressed_crc})")
    return data


def chunk_items(data: bytes) -> Iterator[Schema | Channel | RawMessage]:
    """Messages (as RawMessage), schemas and channels of decompressed chunk data, in order; stops quietly
    at an incomplete last record (a partial chunk)."""
    pos, n = 0, len(data)
    record_head, message_head = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
    while pos + 9 <= n:
        op, length = record_head(data, pos)
        body = pos + 9
        end = body + length
        if end > n:
            return
        if op == Opcode.MESSAGE:
            cid, seq, log_time, pub_time = message_head(data, body)
            yield RawMessage(cid, seq, log_time, pub_time, data[body + 22 : end])
        elif op == Opcode.SCHEMA:
            yield Schema.read(ReadDataStream(io.BytesIO(data[body:end])))
        elif op == Opcode.CHANNEL:
            yield Channel.read(ReadDataStream(io.BytesIO(data[body:end])))
        pos = end


def _partial_chunk(chunk: Chunk) -> list[Any]:
    """The complete records of a chunk whose compressed data was cut short (zstd decodes whole blocks
    of up to 128 KiB, so what a cut chunk gives up depends on where the cut is)."""
    if chunk.compression == "zstd":
        try:
            data = zstandard.ZstdDecompressor().decompressobj().decompress(chunk.data)
        except zstandard.ZstdError:
            return []
    elif chunk.compression == "":
        data = chunk.data
    else:  # lz4 frames cut short: not worth it, we never write them
        return []
    return list(chunk_items(data))


def stream_records(stream: IO[bytes], state: StreamState) -> Iterator[Any]:
    """Every record mcap's StreamReader can read, chunks broken up (messages as RawMessage), stopping
    quietly at a break.

    A chunk cut short at the end of the file is decompressed as far as it goes (see ``_partial_chunk``).
    ``state`` says afterwards whether the footer was reached or what the break was.
    """
    reader = StreamReader(stream, emit_chunks=True, record_size_limit=1 << 31)
    records = reader.records
    while True:
        start = stream.tell()  # mcap's ReadDataStream reads exactly one record per step: no read-ahead
        try:
            record = next(records)
        except StopIteration:
            break
        except Exception as exc:  # EndOfFile, struct.error on a short read, bad opcode lengths, ...
            state.error = _describe(exc)
            if stream.seek(0, io.SEEK_END) == start:
                state.error = (
                    "the file ends after a complete record, without a footer (writer did not finish)"
                )
            inner = _cut_chunk_at(stream, start)
            state.partial_chunk_messages += sum(isinstance(r, RawMessage) for r in inner)
            yield from inner
            break
        state.records += 1
        if isinstance(record, Chunk):
            try:
                inner = list(chunk_items(decompress_chunk(record)))
            except Exception as exc:  # a damaged chunk inside the file: keep what it holds, go on
                inner = _partial_chunk(record)
                state.partial_chunk_messages += sum(isinstance(r, RawMessage) for r in inner)
                state.error = state.error or f"damaged chunk ({_describe(exc)})"
            yield from inner
            continue
        if isinstance(record, Footer):
            state.footer = True
        yield record
    if state.footer and state.error is None:
        return
    if state.error is None:
        state.error = "the file ends before the footer"


def _cut_chunk_at(stream: IO[bytes], start: int) -> list[Any]:
    """If the record at ``start`` (the one the file ends inside) is a chunk, what of it survives."""
    try:
        stream.seek(start)
        head = stream.read(9)
        if len(head) < 9 or head[0] != Opcode.CHUNK:
            return []
        chunk = Chunk.read(ReadDataStream(io.BytesIO(stream.read())))  # data comes back short: fine
    except Exception:
        return []
    return _partial_chunk(chunk)


def _describe(exc: BaseException) -> str:
    text = str(exc).strip()
    name = type(exc).__name__
    if name == "EndOfFile" or not text:
        return "the file ends in the middle of a record" if name == "EndOfFile" else name
    return f"{name}: {text}"


# --- the high-level read --------------------------------------------------------------------------------


class _Collector:
    def __init__(self, decode: Callable[[str], bool]) -> None:
        self.decode = decode
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.times: dict[int, list[int]] = {}
        self.raw: dict[int, list[bytes]] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: list[LogAttachment] = []

    def channel(self, channel: Channel) -> None:
        self.channels[channel.id] = channel

    def message(self, message: RawMessage) -> None:
        cid = message.channel_id
        times = self.times.get(cid)
        if times is None:
            channel = self.channels.get(cid)
            if channel is None:
                return  # no channel record survived for it: nothing can decode it
            times = self.times[cid] = []
            if self.decode(channel.topic):
                self.raw[cid] = []
        times.append(message.log_time)
        raw = self.raw.get(cid)
        if raw is not None:
            raw.append(message.data)

    def chunk(self, data: bytes) -> None:
        """Every message of one decompressed chunk (the hot loop, inlined)."""
        times_of, raw_of, channels, decode = self.times, self.raw, self.channels, self.decode
        pos, n = 0, len(data)
        record_head, message_head = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
        while pos + 9 <= n:
            op, length = record_head(data, pos)
            body = pos + 9
            end = body + length
            if end > n:
                raise McapError("record runs past the end of its chunk")
            if op == Opcode.MESSAGE:
                cid, _seq, log_time, _pub = message_head(data, body)
                times = times_of.get(cid)
                if times is None:
                    channel = channels.get(cid)
                    if channel is None:
                        raise McapError(f"message on unknown channel {cid}")
                    times = times_of[cid] = []
                    if decode(channel.topic):
                        raw_of[cid] = []
                times.append(log_time)
                raw = raw_of.get(cid)
                if raw is not None:
                    raw.append(data[body + 22 : end])
            pos = end

    @staticmethod
    def _decode_all(raw: list[bytes]) -> list[dict[str, Any]]:
        try:
            out = json.loads(b"[" + b",".join(raw) + b"]")
            if len(out) == len(raw):
                return list(out)
        except ValueError:
            pass
        values = []
        for item in raw:
            try:
                values.append(json.loads(item))
            except ValueError:
                values.append({"_undecodable": True})
        return values

    def build(self, path: Path, status: str, error: str | None, library: str) -> FlightLog:
        topics: dict[str, TopicData] = {}
        schemas: dict[str, tuple[str, str, bytes]] = {}
        for channel in self.channels.values():
            schema = self.schemas.get(channel.schema_id)
            if schema is not None:
                schemas[channel.topic] = (schema.name, schema.encoding, schema.data)
        for cid, times in self.times.items():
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


def read_log(path: str | Path, topics: Iterable[str] | None = None, *, attachments: bool = True) -> FlightLog:
    """Read a log. ``topics``: which topics to JSON-decode (None = all); all topics get counts/times."""
    p = check_log_path(path)
    decide = _decider(topics)
    try:
        with open(p, "rb") as f:
            try:
                return _read_indexed(p, f, decide, attachments)
            except Exception:
                f.seek(0)
                return _read_streaming(p, f, decide, attachments)
    except OSError as exc:
        raise LogError(f"{p}: cannot read: {exc.strerror or exc}") from None


def _read_indexed(p: Path, f: IO[bytes], decide: Callable[[str], bool], attachments: bool) -> FlightLog:
    reader = SeekingReader(f, validate_crcs=True)
    summary = reader.get_summary()
    if summary is None or not summary.chunk_indexes:
        raise McapError("no summary")
    library = reader.get_header().library
    col = _Collector(decide)
    col.schemas.update(summary.schemas)
    for channel in summary.channels.values():
        col.channel(channel)
    for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        f.seek(index.chunk_start_offset + 9)  # past the record's opcode and length
        col.chunk(decompress_chunk(Chunk.read(ReadDataStream(f))))
    for record in reader.iter_metadata():
        col.metadata[record.name] = dict(record.metadata)
    if attachments:
        for att in reader.iter_attachments():
            col.attachments.append(
                LogAttachment(att.name, att.media_type, bytes(att.data), att.log_time, att.create_time)
            )
    expected = summary.statistics.message_count if summary.statistics else None
    got = sum(len(v) for v in col.times.values())
    if expected is not None and got != expected:
        raise McapError(f"summary says {expected} messages, chunks hold {got}")
    return col.build(p, FINISHED, None, library)


def _read_streaming(p: Path, f: IO[bytes], decide: Callable[[str], bool], attachments: bool) -> FlightLog:
    col = _Collector(decide)
    state = StreamState()
    library = ""
    for record in stream_records(io.BufferedReader(f) if isinstance(f, io.RawIOBase) else f, state):
        if isinstance(record, RawMessage):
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
        elif type(record).__name__ == "Header":
            library = getattr(record, "library", "")
    if state.footer and state.error is None:
        return col.build(p, FINISHED, None, library)
    return col.build(p, TRUNCATED, state.error, library)


__all__ = [
    "FINISHED",
    "TRUNCATED",
    "FlightLog",
    "LogAttachment",
    "RawMessage",
    "StreamState",
    "TopicData",
    "check_log_path",
    "chunk_items",
    "decompress_chunk",
    "read_log",
    "stream_records",
]
