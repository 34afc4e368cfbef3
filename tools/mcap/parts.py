"""Recordings split into numbered files: `fallin record OUT.mcap --split-size/--split-duration` writes
OUT-000.mcap, OUT-001.mcap, ... (`SplitRecorder`), and every reader takes OUT.mcap, when no such file exists, as
the run its parts make together (`open_run`, `SplitRecording`).

Each part is a whole MCAP file of its own, finalized with its summary and footer when the next one starts: its
schemas and channels (those its messages use), the run's "fallin" metadata record with `part` (0, 1, ...), and
the messages in receipt order. A part ends at the first chunk boundary past --split-size bytes (its chunks hold
at most a quarter of that, uncompressed) or at the first message logged --split-duration seconds after its own
first message. Read as one run, the parts' channels are merged by topic, their counts added and their metadata
merged in part order.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator, Mapping
from dataclasses import replace
from pathlib import Path

from mcap.records import Channel, Message

from fallin.tools.mcap.overview import ChannelInfo, Overview, RecordingError
from fallin.tools.mcap.reader import Recording
from fallin.tools.mcap.writer import CHUNK_SIZE, METADATA_NAME, Recorder

PART_DIGITS = 3


def part_path(path: str | os.PathLike[str], index: int) -> Path:
    """OUT.mcap's part `index`: OUT-000.mcap, OUT-001.mcap, ..."""
    path = Path(path)
    return path.with_name(f"{path.stem}-{index:0{PART_DIGITS}d}{path.suffix or '.mcap'}")


def existing_parts(path: str | os.PathLike[str]) -> list[Path]:
    """The numbered parts of OUT.mcap on disk, in order (the first gap ends them)."""
    path = Path(path)
    pattern = re.compile(rf"{re.escape(path.stem)}-(\d{{{PART_DIGITS}}}){re.escape(path.suffix or '.mcap')}")
    found = {
        int(match.group(1)): entry
        for entry in (path.parent.iterdir() if path.parent.is_dir() else ())
        if (match := pattern.fullmatch(entry.name))
    }
    parts = []
    while len(parts) in found:
        parts.append(found[len(parts)])
    return parts


class SplitRecorder:
    """A `Recorder` that starts a new numbered file past `max_bytes` or `max_seconds`; the same interface as
    `Recorder` for the live recorder (write, write_alive, add_metadata, maybe_flush, flush, close)."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        run: str,
        metadata: Mapping[str, str],
        *,
        max_bytes: int | None = None,
        max_seconds: float | None = None,
        overwrite: bool = False,
    ) -> None:
        self.path, self.run, self.metadata = Path(path), run, dict(metadata)
        self.max_bytes = max_bytes
        self.max_ns = None if max_seconds is None else round(max_seconds * 1e9)
        self.overwrite = overwrite
        self.chunk_size = CHUNK_SIZE if max_bytes is None else max(1024, min(CHUNK_SIZE, max_bytes // 4))
        self.paths: list[Path] = []
        self._closed_counts: dict[str, int] = {}
        self._first_log: int | None = None
        self._part = self._open()
        self.flush_interval = self._part.flush_interval

    def _open(self) -> Recorder:
        path = part_path(self.path, len(self.paths))
        metadata = {**self.metadata, "part": str(len(self.paths))}
        part = Recorder(path, self.run, metadata, overwrite=self.overwrite, chunk_size=self.chunk_size)
        self.paths.append(path)
        self._first_log = None
        return part

    @property
    def counts(self) -> dict[str, int]:
        """Messages per topic over every part so far."""
        out = dict(self._closed_counts)
        for topic, count in self._part.counts.items():
            out[topic] = out.get(topic, 0) + count
        return out

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def _rotate_before(self, log_time: int) -> None:
        if self._first_log is None:
            self._first_log = log_time
            return
        full = self.max_bytes is not None and self.paths[-1].stat().st_size >= self.max_bytes
        late = self.max_ns is not None and log_time - self._first_log >= self.max_ns
        if full or late:
            self._part.close()
            self._closed_counts = self.counts
            self._part = self._open()
            self._first_log = log_time

    def write(self, key: str, payload: bytes, log_time: int, publish_time: int | None = None) -> None:
        self._rotate_before(log_time)
        self._part.write(key, payload, log_time, publish_time)

    def write_alive(self, key: str, kind: str, log_time: int) -> None:
        self._rotate_before(log_time)
        self._part.write_alive(key, kind, log_time)

    def add_metadata(self, data: Mapping[str, str], name: str = METADATA_NAME) -> None:
        self._part.add_metadata({**data, "part": str(len(self.paths) - 1)}, name)

    def maybe_flush(self) -> None:
        self._part.maybe_flush()

    def flush(self) -> None:
        self._part.flush()

    def close(self) -> None:
        self._part.close()


class SplitRecording:
    """The parts of a split recording read as one run: the reading interface of `Recording` (messages,
    overview, incomplete, problem, damaged). Messages come part after part; a damaged or cut-short part ends
    the run there."""

    def __init__(self, path: str | os.PathLike[str], parts: list[Path]) -> None:
        self.path = Path(path)
        self.parts = [Recording(part) for part in parts]
        self.size = sum(part.size for part in self.parts)
        self.finalized = all(part.finalized for part in self.parts)
        self._stopped: Recording | None = None

    def _named(self, problem: str | None, part: Recording) -> str | None:
        return None if problem is None else f"part {part.path.name}: {problem}"

    @property
    def problem(self) -> str | None:
        stopped = self._stopped
        return None if stopped is None else self._named(stopped.problem, stopped)

    @property
    def damaged(self) -> bool:
        return self._stopped is not None and self._stopped.damaged

    @property
    def incomplete(self) -> bool:
        return not self.finalized or self._stopped is not None

    def by_part(self) -> Iterator[Recording]:
        """The parts in order, for a caller that reads each one's messages before asking for the next; after
        a part with a problem it stops, and `problem` says where."""
        self._stopped = None
        for part in self.parts:
            yield part
            if part.problem is not None:
                self._stopped = part
                return

    def messages(self, topics: set[str] | None = None) -> Iterator[tuple[Channel, Message]]:
        for part in self.by_part():
            yield from part.messages(topics)

    def overview(self, verify: bool = True) -> Overview:
        views = [part.overview(verify) for part in self.parts]
        channels: dict[str, ChannelInfo] = {}
        for view in views:
            for info in view.channels:
                merged = channels.setdefault(info.topic, replace(info, count=0))
                merged.count += info.count
        schemas = {schema.name: schema for view in reversed(views) for schema in view.schemas}
        metadata: dict[str, str] = {}
        for view in views:
            metadata.update(view.metadata)
        metadata["parts"] = str(len(views))
        broken = next((view for view in views if view.problem is not None), None)
        starts = [view.start for view in views if view.start is not None]
        ends = [view.end for view in views if view.end is not None]
        return replace(
            views[0],
            path=self.path,
            size=self.size,
            finalized=self.finalized,
            problem=None if broken is None else f"part {broken.path.name}: {broken.problem}",
            damaged=any(view.damaged for view in views),
            messages=sum(view.messages for view in views),
            start=min(starts) if starts else None,
            end=max(ends) if ends else None,
            channels=sorted(channels.values(), key=lambda c: c.topic),
            schemas=sorted(schemas.values(), key=lambda s: s.id),
            metadata=metadata,
        )


def open_run(path: str | os.PathLike[str]) -> Recording | SplitRecording:
    """A recording: the file `path`, or, when there is none, the numbered parts of a split recording of that
    name. RecordingError (no such file) when neither exists."""
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        parts = existing_parts(path)
        if parts:
            return SplitRecording(path, parts)
    return Recording(path)


def open_run_overview(path: str | os.PathLike[str]) -> tuple[Recording | SplitRecording, Overview]:
    """`open_run` and its overview (every chunk checked)."""
    recording = open_run(path)
    return recording, recording.overview()


__all__ = ["RecordingError", "SplitRecorder", "SplitRecording", "existing_parts", "open_run", "part_path"]
