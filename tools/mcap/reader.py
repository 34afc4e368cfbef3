"""Reading fallin's MCAP files: `Recording`, used by `fallin info`, `fallin replay` and `fallin analyze` (the
layout is in tools/mcap/writer.py). A file without summary (a recorder killed with SIGKILL) is read linearly up
to its last readable record and reported as incomplete."""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from mcap.exceptions import EndOfFile
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, DataEnd, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk

from fallin.agents import wire
from fallin.tools.mcap import scan
from fallin.tools.mcap.overview import ChannelInfo, Overview, RecordingError, status_line
from fallin.tools.mcap.writer import MAGIC, METADATA_NAME, WALL_CLOCK

__all__ = ["ChannelInfo", "Overview", "Recording", "RecordingError", "open_recording", "status_line"]


@dataclass
class _ScanState:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    messages: int = 0
    data_end: int | None = None
    """Where the data section ends (after its DataEnd record), once read."""
    problem: str | None = None
    damaged: bool = False
    """The problem is damage (a chunk or the data section fails its CRC or does not decompress, a record does not
    parse), not the end of a file whose recorder was killed."""
    stopped: bool = False
    """The pass ended at the problem (a damaged chunk, a record past the end); else it read on past it."""
    chunks: int = 0
    first_time: int | None = None
    done: bool = False


def _seconds(log_time: int, state: _ScanState) -> str:
    first = state.first_time if state.first_time is not None else log_time
    return f"{(log_time - first) / 1e9:.3f} s"


def _damaged_chunk(chunk: Chunk, offset: int, state: _ScanState, exc: BaseException) -> str:
    """Where a chunk that fails its CRC or its decompression lies: its number, byte offset and log times."""
    start, end = _seconds(chunk.message_start_time, state), _seconds(chunk.message_end_time, state)
    return f"chunk {state.chunks} at byte {offset} (messages logged {start} to {end} in): {_describe(exc)}"


def _describe(exc: BaseException) -> str:
    if isinstance(exc, EndOfFile):
        return "the file ends inside a record, truncated"
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class Recording:
    """An MCAP file opened for reading. Raises RecordingError when it is no MCAP file at all (missing, a
    directory, unreadable, empty, wrong magic). `finalized` tells whether it ends with a summary and footer.
    `messages()` reads linearly, in file order (which is receipt order), up to the first unreadable record; then
    `incomplete` and `problem` say what stopped it."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise RecordingError(f"{self.path}: no such file")
        if self.path.is_dir():
            raise RecordingError(f"{self.path}: is a directory, not an MCAP file")
        try:
            with open(self.path, "rb") as stream:
                head = stream.read(len(MAGIC))
                self.size = os.fstat(stream.fileno()).st_size
                self.finalized, self._summary = self._read_summary(stream)
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot read: {exc.strerror or exc}") from None
        if not head:
            raise RecordingError(f"{self.path}: empty file, not an MCAP recording")
        if head != MAGIC:
            what = "too short to be" if len(head) < len(MAGIC) else "not"
            raise RecordingError(f"{self.path}: {what} an MCAP file (no MCAP magic at the start)")
        self._state = _ScanState()

    def _read_summary(self, stream: BinaryIO):
        """(finalized, summary or None): finalized when the file ends with a valid footer and magic. A summary
        that fails the footer's CRC is not trusted (None, and `summary_problem` says why)."""
        self.summary_problem: str | None = None
        try:
            stream.seek(-len(MAGIC), os.SEEK_END)
            if stream.read(len(MAGIC)) != MAGIC:
                return False, None
            self.summary_problem = scan.summary_problem(stream, self.size)
            if self.summary_problem is not None:
                return True, None
            stream.seek(0)
            reader = SeekingReader(stream, record_size_limit=self.size + 1)
            return True, reader.get_summary()
        except Exception:  # any damage at the end: not finalized
            return False, None

    @property
    def incomplete(self) -> bool:
        """After a full `messages()` pass: the file was not finalized or could not be read to its end."""
        return not self.finalized or self.problem is not None

    @property
    def problem(self) -> str | None:
        """What is wrong (after a `messages()` pass): the summary's CRC first, then the data section's first
        damage or truncation."""
        found = [p for p in (self.summary_problem, self._state.problem) if p]
        return "; then ".join(found) or None

    def messages(self, topics: set[str] | None = None) -> Iterator[tuple[Channel, Message]]:
        """(channel, message) in file order, every chunk's CRC checked; stops quietly at the first damaged or
        truncated record (then `problem` says what and where)."""
        state = self._state = _ScanState()
        try:
            stream = open(self.path, "rb")  # noqa: SIM115 - closed below
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot read: {exc.strerror or exc}") from None
        with stream:
            for record in self._records(stream, state):
                if isinstance(record, Message):
                    channel = state.channels.get(record.channel_id)
                    if channel is None:
                        state.problem = state.problem or f"message on unknown channel {record.channel_id}"
                        state.damaged = state.stopped = True
                        break
                    state.messages += 1
                    if topics is None or channel.topic in topics:
                        yield channel, record
                elif isinstance(record, Channel):
                    state.channels[record.id] = record
                elif isinstance(record, Schema):
                    state.schemas[record.id] = record
                elif isinstance(record, Metadata):
                    state.metadata.append(record)
            if self.finalized and state.data_end is None and state.problem is None:
                state.problem, state.damaged = "the data section ends without a DataEnd record", True
            ended = state.data_end is not None and state.problem is None
            if ended and not self.finalized and scan.whole_tail(stream, state.data_end, self.size):
                state.problem, state.damaged = "the footer or the magic at the end is damaged", True
        state.done = True

    def _records(self, stream: BinaryIO, state: _ScanState) -> Iterator[McapRecord]:
        """Every record of the data section in file order, each chunk's own records in its place, the chunks' and
        the data section's CRCs checked. A record outside the chunks that does not parse is noted in `state` and
        skipped; a chunk that fails, or a record that runs past the end, stops the pass."""
        frames = scan.data_section(stream, self.size)
        while True:
            try:
                frame = next(frames)
            except StopIteration:
                return
            except scan.Truncated as exc:  # a file cut short ends inside its last record; a complete one is damaged
                state.damaged, state.stopped = self.finalized or state.damaged, True
                state.problem = state.problem or str(exc)
                return
            except scan.DataCrcMismatch as exc:
                state.damaged, state.problem = True, state.problem or str(exc)
                return
            if frame.error is not None:
                state.damaged, state.problem = True, state.problem or f"{frame.where}: {_describe(frame.error)}"
                continue
            if isinstance(frame.record, DataEnd):
                state.data_end = frame.end
            if not isinstance(frame.record, Chunk):
                if frame.record is not None:
                    yield frame.record
                continue
            state.chunks += 1
            if state.first_time is None:
                state.first_time = frame.record.message_start_time
            try:
                inner = breakup_chunk(frame.record, validate_crc=True)
            except Exception as exc:
                state.problem = state.problem or _damaged_chunk(frame.record, frame.offset, state, exc)
                state.damaged, state.stopped = True, True
                return
            yield from inner

    @property
    def stopped(self) -> bool:
        """After a `messages()` pass: it ended at its problem rather than reading on past a damaged record."""
        return self._state.stopped

    @property
    def damaged(self) -> bool:
        """After a full `messages()` pass: the file is damaged (`problem` says where), not merely cut short."""
        return self._state.damaged or self.summary_problem is not None

    def overview(self, verify: bool = True) -> Overview:
        """Channels, counts, times, schemas and metadata. Every file is scanned to its last readable record,
        checking each chunk's CRC and decompression (unless `verify` is False and the file is finalized: a caller
        that reads every message next learns of damage from that pass); a finalized file that proves intact
        answers from its summary. Raises RecordingError if it is no fallin recording."""
        summary = self._summary
        scanned = None
        if verify or not self.finalized or summary is None or summary.statistics is None:
            scanned = self._from_scan()
        if self.finalized and summary is not None and summary.statistics is not None and not self._state.problem:
            scanned = self._from_summary(summary) or scanned or self._from_scan()
        channels, schemas, meta_records, messages, problem, start, end = scanned
        metadata: dict[str, str] = {}
        for record in meta_records:
            if record.name == METADATA_NAME:
                metadata.update(record.metadata)
        fallin_topics = [c.topic for c in channels if c.topic.startswith(wire.ROOT + "/")]
        if not metadata and not fallin_topics and not self.damaged:  # damage is reported, whatever it hides
            raise self._no_fallin_data(channels, problem)
        run = metadata.get("run") or (fallin_topics[0].split("/")[1] if fallin_topics else None)
        return Overview(
            path=self.path,
            size=self.size,
            finalized=self.finalized,
            problem=problem,
            damaged=self.damaged,
            summary_problem=self.summary_problem,
            stopped=self._state.stopped,
            messages=messages,
            start=start,
            end=end,
            channels=sorted(channels, key=lambda c: c.topic),
            schemas=[schemas[k] for k in sorted(schemas)],
            metadata=metadata,
            clock=metadata.get("clock", WALL_CLOCK),
            run=run,
        )

    def _from_summary(self, summary):
        """What a finalized file's summary says: channels, schemas, metadata records, counts and times."""
        stats = summary.statistics
        with open(self.path, "rb") as stream:
            try:
                meta_records = list(SeekingReader(stream).iter_metadata())
            except Exception:  # a damaged metadata record: the linear scan says which and where
                return None
        schemas = dict(summary.schemas)
        channels = [
            _channel_info(channel, schemas, stats.channel_message_counts.get(channel.id, 0))
            for channel in summary.channels.values()
        ]
        start = stats.message_start_time if stats.message_count else None
        end = stats.message_end_time if stats.message_count else None
        return channels, schemas, meta_records, stats.message_count, None, start, end

    def _from_scan(self):
        """The same, read linearly up to the last readable record."""
        counts: dict[int, ChannelInfo] = {}
        start = end = None
        for channel, message in self.messages():
            info = counts.get(channel.id)
            if info is None:
                info = counts[channel.id] = _channel_info(channel, self._state.schemas)
            info.count += 1
            start = message.log_time if start is None else min(start, message.log_time)
            end = message.log_time if end is None else max(end, message.log_time)
        for channel in self._state.channels.values():  # channels declared but without messages
            if channel.id not in counts:
                counts[channel.id] = _channel_info(channel, self._state.schemas)
        channels = sorted(counts.values(), key=lambda c: c.id)
        state = self._state
        return channels, dict(state.schemas), state.metadata, state.messages, self.problem, start, end

    def _no_fallin_data(self, channels: list[ChannelInfo], problem: str | None) -> RecordingError:
        if not channels and problem is not None:
            return RecordingError(f"{self.path}: truncated before any fallin data: {problem}")
        if channels:
            shown = ", ".join(sorted(c.topic for c in channels)[:3])
            return RecordingError(f"{self.path}: not a fallin recording: no fallin channels (it has {shown})")
        return RecordingError(f"{self.path}: not a fallin recording: no fallin channels and no fallin metadata")


def _channel_info(channel: Channel, schemas: dict[int, Schema], count: int = 0) -> ChannelInfo:
    schema = schemas.get(channel.schema_id)
    return ChannelInfo(
        channel.id,
        channel.topic,
        channel.message_encoding,
        schema.name if schema else "",
        schema.encoding if schema else "",
        count=count,
    )


def open_recording(path: str | os.PathLike[str]) -> tuple[Recording, Overview]:
    """Open `path` and read its overview; RecordingError for anything that is not a fallin recording."""
    recording = Recording(path)
    return recording, recording.overview()
