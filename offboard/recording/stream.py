"""The MCAP stream record by record, and its integrity: what reader.py builds on (mcap's own parsing).

A chunk is decompressed and its CRC checked (``decompress_chunk``); its records are read by mcap's
``StreamReader`` (``chunk_records``), a chunk cut short as far as its zstd data goes (``_partial_chunk``);
``stream_records`` walks a file to its end or its break, counting what it read (``StreamState``: finished,
truncated, or damaged with the reason). ``ends_with_magic``, ``summary_crc_problem`` and
``check_data_section_crc`` are the file-level checks mcap writes but its readers do not all make
(reader.py's module docstring says which damage each one finds).
"""

from __future__ import annotations

import io
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import IO

import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.records import (
    Channel,
    Chunk,
    DataEnd,
    Footer,
    McapRecord,
    Message,
    Schema,
)
from mcap.stream_reader import CRCValidationError, StreamReader, get_chunk_data_stream

MCAP_MAGIC = b"\x89MCAP0\r\n"
FINISHED = "finished"
TRUNCATED = "truncated"
DAMAGED = "damaged"
FOOTER_FIELDS_BYTES = 1 + 8 + 8 + 8  # the footer's opcode, length, summary_start, summary_offset_start
FOOTER_BYTES = FOOTER_FIELDS_BYTES + 4  # ... and its summary_crc
MAX_LOG_TIME_NS = (1 << 63) - 1  # log times are uint64 on the wire; beyond int64 (year 2262) is damage
DATA_END_BYTES = 1 + 8 + 4  # opcode, length, data_section_crc
Progress = Callable[[int, int], None]  # (bytes of the file read so far, file size)


@dataclass
class StreamState:
    """Where a streamed read ended: a footer (finished) or an error (truncated or damaged)."""

    footer: bool = False
    error: str | None = None
    partial_chunk_messages: int = 0
    records: int = 0
    damaged: bool = False  # bytes are wrong (CRC, unreadable chunk, a break in a file the writer finished)

    @property
    def status(self) -> str:
        if self.damaged:
            return DAMAGED
        return FINISHED if self.footer and self.error is None else TRUNCATED

    def damage(self, reason: str) -> None:
        self.damaged = True
        self.error = self.error if self.error is not None else reason


class IntegrityError(McapError):
    """The file's bytes are wrong: a CRC mismatch, or an index that disagrees with the data."""


class ChunkCRCError(IntegrityError):
    pass


class _ExactBytes(io.BytesIO):
    """Bytes whose short reads raise mcap's ``EndOfFile``. mcap's ``ReadDataStream`` only fails on an
    empty read, so without this a record cut short at the end of the data would come back with short
    data instead of failing."""

    def read(self, size: int | None = -1, /) -> bytes:
        data = super().read(size)
        if size is not None and size > 0 and len(data) < size:
            raise EndOfFile()
        return data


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


def chunk_records(data: bytes, exact: bool = True) -> Iterator[Schema | Channel | Message]:
    """The schemas, channels and messages in decompressed chunk data, in order, read by mcap's
    ``StreamReader``. Raises ``EndOfFile`` at an incomplete last record (a chunk cut short).
    ``exact=False`` (faster) is for whole, CRC-checked chunks, whose last record cannot be cut short."""
    buf = _ExactBytes(data) if exact else io.BytesIO(data)
    records = StreamReader(buf, skip_magic=True, emit_chunks=True).records
    while buf.tell() < len(data):
        try:
            record = next(records)
        except StopIteration:  # a footer inside chunk data: garbage, nothing more to read
            return
        if isinstance(record, Schema | Channel | Message):
            yield record


def _partial_chunk(chunk: Chunk) -> list[Schema | Channel | Message]:
    """The complete records of a chunk whose compressed data was cut short or damaged (zstd decodes
    whole blocks of up to 128 KiB, so what a cut chunk gives up depends on where the cut is)."""
    if chunk.compression == "zstd":
        try:
            data = zstandard.ZstdDecompressor().decompressobj().decompress(chunk.data)
        except zstandard.ZstdError:
            return []
    elif chunk.compression == "":
        data = bytes(chunk.data)
    else:  # lz4 frames cut short: not worth it, we never write them
        return []
    out: list[Schema | Channel | Message] = []
    try:
        for record in chunk_records(data):
            out.append(record)
    except EndOfFile:  # the incomplete last record: where the data stops
        pass
    except Exception:  # damaged data beyond the last good record
        pass
    return out


class _RecordStream(StreamReader):
    """mcap's StreamReader, remembering the last record it parsed: when the file ends inside a chunk, the
    chunk record is parsed (with short data) before the reader fails on the missing rest, so what the
    chunk holds can still be salvaged."""

    last: McapRecord | None = None

    def _read_record(self, opcode: int, length: int) -> McapRecord | None:
        record = super()._read_record(opcode, length)
        self.last = record
        return record


def _count_messages(records: list[Schema | Channel | Message]) -> int:
    return sum(isinstance(r, Message) for r in records)


def _note_break(state: StreamState, exc: Exception, start: int, size: int, closed: bool) -> None:
    """What an unreadable record at byte ``start`` means: the writer did not finish, or (after a footer or
    in a file the writer closed) damage."""
    state.error = _describe(exc)
    if size == start:
        state.error = "the file ends after a complete record, without a footer (writer did not finish)"
    if state.footer and size - start >= len(MCAP_MAGIC):  # a closing magic, but a wrong one
        state.damaged = True
        state.error = f"after the footer: {state.error}"
    elif closed:
        state.damaged = True
        state.error = f"unreadable record at byte {start} ({state.error})"


def _chunk_contents(record: Chunk, start: int, state: StreamState) -> list[Schema | Channel | Message]:
    """A chunk's records; a damaged chunk inside the file gives what it holds up to the damage."""
    try:
        return list(chunk_records(decompress_chunk(record), exact=not record.uncompressed_crc))
    except Exception as exc:  # a damaged chunk inside the file: keep what it holds, go on
        inner = _partial_chunk(record)
        state.partial_chunk_messages += _count_messages(inner)
        state.damage(f"damaged chunk at byte {start} ({_describe(exc)})")
        return inner


def _check_footer(stream: IO[bytes], record: Footer, start: int, state: StreamState) -> None:
    state.footer = True
    here = stream.tell()
    problem = summary_crc_problem(stream, record, start)
    stream.seek(here)
    if problem:
        state.damage(problem)


def stream_records(
    stream: IO[bytes], state: StreamState, progress: Progress | None = None
) -> Iterator[McapRecord]:
    """Every record mcap's StreamReader can read, chunks broken up into their schemas, channels and
    messages, stopping quietly at a break.

    A chunk cut short at the end of the file is decompressed as far as it goes (see ``_partial_chunk``).
    ``state`` says afterwards whether the footer was reached or what the break was.
    """
    size = stream.seek(0, io.SEEK_END)
    closed = ends_with_magic(stream, size)  # the writer finished: any break before the footer is damage
    stream.seek(0)
    reader = _RecordStream(stream, emit_chunks=True, record_size_limit=1 << 31, validate_crcs=True)
    records = reader.records
    yielded: McapRecord | None = None
    while True:
        start = stream.tell()  # mcap's ReadDataStream reads exactly one record per step: no read-ahead
        try:
            record = next(records)
        except StopIteration:
            break
        except CRCValidationError as exc:  # the DataEnd record's data section CRC
            state.damage(_describe(exc))
            break
        except Exception as exc:  # EndOfFile, struct.error on a short read, bad opcode lengths, ...
            _note_break(state, exc, start, size, closed)
            cut = reader.last
            if isinstance(cut, Chunk) and cut is not yielded:  # the chunk the file ends inside
                inner = _partial_chunk(cut)
                state.partial_chunk_messages += _count_messages(inner)
                yield from inner
            break
        yielded = record
        state.records += 1
        if isinstance(record, Chunk):
            if progress is not None:
                progress(stream.tell(), size)
            yield from _chunk_contents(record, start, state)
            continue
        if isinstance(record, Footer):
            _check_footer(stream, record, start, state)
        yield record
    if progress is not None:
        progress(size, size)
    if state.footer and state.error is None:
        return
    if state.error is None:
        state.error = "the file ends before the footer"


def ends_with_magic(f: IO[bytes], size: int) -> bool:
    if size < 2 * len(MCAP_MAGIC) + FOOTER_BYTES:
        return False
    f.seek(size - len(MCAP_MAGIC))
    return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC


def summary_crc_problem(f: IO[bytes], footer: Footer, footer_start: int) -> str | None:
    """What is wrong with the footer's summary CRC, or None. It covers the summary section and the
    footer's opcode, length and two offsets (the MCAP spec; mcap's writer computes it so, its readers do
    not check it). A CRC of 0 means the writer kept none."""
    if footer.summary_crc == 0:
        return None
    start = footer.summary_start or footer_start
    if not 0 < start <= footer_start:
        return f"footer: summary offset {footer.summary_start} outside the file"
    f.seek(start)
    data = f.read(footer_start + FOOTER_FIELDS_BYTES - start)
    crc = zlib.crc32(data)
    if crc != footer.summary_crc:
        return f"summary CRC mismatch (footer says {footer.summary_crc:#010x}, the bytes give {crc:#010x})"
    return None


def _describe(exc: BaseException) -> str:
    text = str(exc).strip()
    name = type(exc).__name__
    if name == "EndOfFile" or not text:
        return "the file ends in the middle of a record" if name == "EndOfFile" else name
    return f"{name}: {text}"


# --- the high-level read --------------------------------------------------------------------------------


def check_data_section_crc(f: IO[bytes], footer: Footer) -> bool:
    """Check the DataEnd record's data section CRC (a CRC32 of every byte before the DataEnd record,
    magic included); raises ``IntegrityError`` on a mismatch, returns False when the writer stored none.

    The DataEnd record sits just before the summary; parsed there by mcap, the bytes before it are
    CRC'd in blocks with zlib, as mcap's ``StreamReader(validate_crcs=True)`` does record by record
    (which is what checks a DataEnd found anywhere else, at the cost of parsing every record)."""
    end = footer.summary_start - DATA_END_BYTES
    record: McapRecord | None = None
    if end >= len(MCAP_MAGIC):
        f.seek(end)
        record = next(StreamReader(f, skip_magic=True).records)
    if not isinstance(record, DataEnd):
        f.seek(0)
        try:
            for record in StreamReader(f, emit_chunks=True, validate_crcs=True).records:
                if isinstance(record, DataEnd):
                    return record.data_section_crc != 0
                if isinstance(record, Footer):
                    break
        except CRCValidationError as exc:
            raise IntegrityError(_describe(exc)) from None
        return False
    if record.data_section_crc == 0:
        return False
    f.seek(0)
    crc, left = 0, end
    while left > 0:
        block = f.read(min(left, 1 << 20))
        if not block:
            break
        crc, left = zlib.crc32(block, crc), left - len(block)
    if crc != record.data_section_crc:
        raise IntegrityError(
            f"data section CRC mismatch (DataEnd says {record.data_section_crc:#010x}, "
            f"the bytes give {crc:#010x})"
        )
    return True
