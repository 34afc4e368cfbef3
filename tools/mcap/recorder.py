"""The live recorder behind `fallin record`: zenoh samples into an MCAP file through a bounded queue and a
writer thread (the file's layout is in tools/mcap/writer.py)."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable

import zenoh

from fallin.agents import wire
from fallin.agents.wire import Event, Keys, WireError
from fallin.tools.mcap.parts import SplitRecorder
from fallin.tools.mcap.writer import Recorder

_SAMPLE, _ALIVE, _END = 0, 1, 2


class LiveRecorder:
    """The moving parts of `fallin record`: the bounded queue the zenoh callbacks fill (never blocking: what
    does not fit is counted in `missed`) and the writer thread that empties it into a `Recorder`. It sets `stop`
    when the run's "finished" event arrives or a write fails (`error`). `select` says which keys are written
    (the run's events are read for its end all the same)."""

    def __init__(
        self,
        recorder: Recorder | SplitRecorder,
        keys: Keys,
        capacity: int,
        stop: threading.Event,
        select: Callable[[str], bool] | None = None,
    ) -> None:
        self.recorder = recorder
        self.select = select or (lambda key: True)
        self.keys = keys
        self.queue: queue.Queue = queue.Queue(maxsize=capacity)
        self.stop = stop
        self.missed = 0
        self.error: BaseException | None = None
        self.finished: dict | None = None
        self._lock = threading.Lock()
        self.thread = threading.Thread(target=self._drain, name="fallin-record-writer", daemon=True)

    # zenoh's threads
    def _offer(self, item: tuple) -> None:
        try:
            self.queue.put_nowait(item)
        except queue.Full:
            with self._lock:
                self.missed += 1

    def on_sample(self, sample: zenoh.Sample) -> None:
        received = time.time_ns()
        if sample.kind != zenoh.SampleKind.PUT:
            return
        stamp = sample.timestamp
        sent = stamp.get_time_as_ntp64().as_nanos() if stamp is not None else None
        self._offer((_SAMPLE, str(sample.key_expr), sample.payload.to_bytes(), received, sent))

    def on_alive(self, sample: zenoh.Sample) -> None:
        received = time.time_ns()
        if str(sample.key_expr) == self.keys.alive_recorder:  # the recorders' own tokens are not the run's
            return
        kind = "put" if sample.kind == zenoh.SampleKind.PUT else "delete"
        self._offer((_ALIVE, str(sample.key_expr), kind, received, None))

    # the writer thread
    def _drain(self) -> None:
        recorder, events_key, select = self.recorder, self.keys.world_events, self.select
        alive_kept = select(self.keys.alive_channel)
        try:
            while True:
                try:
                    item = self.queue.get(timeout=recorder.flush_interval / 2)
                except queue.Empty:
                    recorder.maybe_flush()
                    continue
                kind, key, payload, received, sent = item
                if kind == _END:
                    return
                if kind == _ALIVE:
                    if alive_kept:
                        recorder.write_alive(key, payload, received)
                    continue
                if select(key):
                    recorder.write(key, payload, received, sent)
                if key == events_key:
                    self._check_finished(payload)
        except BaseException as exc:  # a failed write (disk full, ...): stop the recording, report it
            self.error = exc
            self.stop.set()

    def _check_finished(self, payload: bytes) -> None:
        try:
            event = wire.decode(payload, Event)
        except WireError:
            return
        if event.kind == "finished":
            self.finished = event.detail
            self.stop.set()

    def end(self) -> None:
        self.queue.put((_END, "", b"", 0, None))
        self.thread.join()

    def close(self, metadata: dict[str, str]) -> None:
        """Stop the writer thread, add what the run taught (a second "fallin" metadata record), close the file."""
        self.end()
        if self.error is None:
            self.recorder.add_metadata(
                {
                    **metadata,
                    **_learnt(self.finished, metadata),
                    "ended": "finished" if self.finished is not None else "stopped",
                    "missed": str(self.missed),
                }
            )
        try:
            self.recorder.close()
        except OSError as exc:
            self.error = self.error or exc


def _learnt(summary: dict | None, metadata: dict[str, str]) -> dict[str, str]:
    """What the run's "finished" summary adds to the metadata (scenario, seed, profile): only what the command
    line left empty."""
    summary = summary if isinstance(summary, dict) else {}
    return {
        key: str(summary[key])
        for key in ("scenario", "seed", "profile")
        if isinstance(summary.get(key), str | int) and not metadata.get(key)
    }
