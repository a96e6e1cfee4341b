"""``offboard recover LOG``: re-write what a damaged or truncated log still holds into a new, finished
file ``<name>.recovered.mcap`` beside it. The original is only ever opened for reading.

Every readable schema, channel, message (same log/publish times, sequence and bytes), metadata record
and attachment is copied with mcap's writer; a "recovery" metadata record says what was done.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from offboard.errors import LogError
from offboard.recording.reader import check_log_path
from offboard.recording.recorder import CHUNK_SIZE_BYTES
from offboard.recording.stream import Progress, StreamState, stream_records


@dataclass(frozen=True)
class SalvageResult:
    source: Path
    output: Path
    was_finished: bool
    error: str | None  # what ended the readable part of the source, or what is wrong with it
    messages: int
    partial_chunk_messages: int
    metadata: int
    attachments: int
    channels: int
    status: str = "finished"  # of the source: "finished", "truncated" or "damaged" (see reader)


def recovered_path(path: Path) -> Path:
    name = path.name[: -len(".mcap")] if path.name.endswith(".mcap") else path.name
    return path.with_name(f"{name}.recovered.mcap")


class _Copier:
    """Copies readable records into a new MCAP writer: schemas and channels renumbered, a channel written
    on its first message (or at the end when it has none), messages whose channel record was lost dropped."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.schema_ids: dict[int, int] = {}
        self.channel_ids: dict[int, int] = {}
        self.pending_channels: dict[int, Channel] = {}
        self.n_msg = self.n_meta = self.n_att = 0

    def copy(self, record: object) -> None:
        writer = self.writer
        if isinstance(record, Message):
            self._message(record)
        elif isinstance(record, Schema):
            if record.id not in self.schema_ids and record.id != 0:
                self.schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
        elif isinstance(record, Channel):
            if record.id not in self.channel_ids:
                # registered on first message, so channels repeated in the summary are not doubled
                # and empty channels are still kept (finish)
                self.pending_channels.setdefault(record.id, record)
        elif isinstance(record, Metadata):
            writer.add_metadata(record.name, dict(record.metadata))
            self.n_meta += 1
        elif isinstance(record, Attachment):
            writer.add_attachment(
                record.create_time, record.log_time, record.name, record.media_type, record.data
            )
            self.n_att += 1

    def _message(self, record: Message) -> None:
        cid = self.channel_ids.get(record.channel_id)
        if cid is None and record.channel_id in self.pending_channels:
            cid = _register_channel(
                self.writer, self.pending_channels.pop(record.channel_id), self.schema_ids
            )
            self.channel_ids[record.channel_id] = cid
        if cid is None:
            return  # a message whose channel record was lost: nothing can decode it
        self.writer.add_message(cid, record.log_time, record.data, record.publish_time, record.sequence)
        self.n_msg += 1

    def finish(self, src: Path, state: StreamState) -> None:
        """The channels that had no message, the recovery metadata, the summary."""
        for old_id, channel in list(self.pending_channels.items()):
            self.channel_ids[old_id] = _register_channel(self.writer, channel, self.schema_ids)
        if state.records == 0:
            raise LogError(f"{src}: no data (no readable MCAP record: {state.error})")
        self.writer.add_metadata(
            "recovery",
            {
                "source": str(src),
                "recovered_utc": datetime.now(UTC).isoformat(timespec="seconds"),
                "source_finished": "true" if state.status == "finished" else "false",
                "source_status": state.status,
                "break": state.error or "",
                "messages": str(self.n_msg),
                "partial_chunk_messages": str(state.partial_chunk_messages),
            },
        )
        self.writer.finish()


def salvage(
    path: str | Path, output: str | Path | None = None, progress: Progress | None = None
) -> SalvageResult:
    src = check_log_path(path)
    out = Path(output) if output is not None else recovered_path(src)
    if out.resolve() == src.resolve():
        raise LogError(f"{out}: refusing to overwrite the log being recovered")
    state = StreamState()
    try:
        with open(src, "rb") as f_in, open(out, "wb") as f_out:
            writer = Writer(
                f_out, chunk_size=CHUNK_SIZE_BYTES, compression=CompressionType.ZSTD, enable_data_crcs=True
            )
            writer.start(profile="", library="offboard-recover")
            copier = _Copier(writer)
            for record in stream_records(f_in, state, progress):
                copier.copy(record)
            copier.finish(src, state)
    except OSError as exc:
        raise LogError(f"{out}: cannot write the recovered log: {exc.strerror or exc}") from None
    except LogError:
        out.unlink(missing_ok=True)  # nothing was recovered: leave no empty copy behind
        raise
    return SalvageResult(
        source=src,
        output=out,
        was_finished=state.status == "finished",
        error=state.error,
        status=state.status,
        messages=copier.n_msg,
        partial_chunk_messages=state.partial_chunk_messages,
        metadata=copier.n_meta,
        attachments=copier.n_att,
        channels=len(copier.channel_ids),
    )


def _register_channel(writer: Writer, channel: Channel, schema_ids: dict[int, int]) -> int:
    return writer.register_channel(
        channel.topic, channel.message_encoding, schema_ids.get(channel.schema_id, 0), dict(channel.metadata)
    )
