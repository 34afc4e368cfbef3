"""Record a run into an MCAP file: everything published under fallin/RUN/** and the run's liveliness tokens.

    fallin record OUT.mcap --run RUN [--metadata KEY=VALUE ...] [zenoh flags]

Each sample is written exactly as received (its bytes, on a channel named by its key; log time = receipt,
publish time = the sender's timestamp), with the world states also drawn as a Foxglove scene; see
tools/recording.py for the file's layout. Once subscribed it prints `fallin record: ready ...` on stderr.

It stops, writes the summary and footer and exits 0 on SIGINT or SIGTERM, or when the world announces the end of
the run (a "finished" event). Chunks reach the disk at least every half second, so after a crash (SIGKILL) the
file is readable up to its last chunk (`fallin info` says it is incomplete). The zenoh callback hands samples to
the writer thread through a bounded queue (--queue); should it ever overflow, the samples that did not fit are
counted and reported as "missed". On exit it prints the per-channel counts.

Exit status: 0 recorded, 1 a write failed or zenoh could not open, 2 bad arguments (or OUT exists: --force).
"""

from __future__ import annotations

import argparse
import queue
import sys
import threading
import time
from pathlib import Path

import zenoh

from agents import wire
from agents.wire import Event, Keys, WireError
from tools.recording import WALL_CLOCK, Recorder, run_metadata
from tools.zenoh_args import ZenohConfigError, ZenohOpenError, add_zenoh_arguments, open_session, stop_on_signals
from world.monitor import RunSummary

DEFAULT_QUEUE = 20000
"""Samples the queue holds: ~10 s of a 64-robot run at 10 ticks/s."""
_SAMPLE, _ALIVE, _END = 0, 1, 2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("output", metavar="OUT.mcap", help="the MCAP file to write")
    parser.add_argument("--run", required=True, help="the run to record (its keys are fallin/RUN/**)")
    parser.add_argument(
        "--metadata",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra entry of the file's 'fallin' metadata record, repeatable (e.g. scenario=paper-a)",
    )
    parser.add_argument("--force", action="store_true", help="overwrite OUT.mcap if it exists")
    parser.add_argument(
        "--queue", type=int, default=DEFAULT_QUEUE, help=f"samples buffered for the writer (default {DEFAULT_QUEUE})"
    )
    add_zenoh_arguments(parser)


def _parse_metadata(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--metadata wants KEY=VALUE, got {item!r}")
        out[key.strip()] = value
    return out


class _Session:
    """The recorder's moving parts: the queue the zenoh callbacks fill and the writer thread that empties it."""

    def __init__(self, recorder: Recorder, keys: Keys, capacity: int, stop: threading.Event) -> None:
        self.recorder = recorder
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
        kind = "put" if sample.kind == zenoh.SampleKind.PUT else "delete"
        self._offer((_ALIVE, str(sample.key_expr), kind, received, None))

    # the writer thread
    def _drain(self) -> None:
        recorder, events_key = self.recorder, self.keys.world_events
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
                    recorder.write_alive(key, payload, received)
                    continue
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


def _learnt(summary: dict | None, metadata: dict[str, str]) -> dict[str, str]:
    """What the run's "finished" summary adds to the metadata (scenario, seed, profile): only what the command
    line left empty."""
    try:
        known = RunSummary.from_dict(summary) if summary else None
    except ValueError:  # not a whole summary: nothing learnt
        return {}
    if known is None:
        return {}
    values = {"scenario": known.scenario, "seed": known.seed, "profile": known.profile}
    return {key: str(value) for key, value in values.items() if not metadata.get(key)}


def run(args: argparse.Namespace) -> int:
    try:
        keys = Keys(args.run)
        extra = _parse_metadata(args.metadata)
    except (WireError, ValueError) as exc:
        print(f"fallin record: {exc}", file=sys.stderr)
        return 2
    if args.queue < 1:
        print("fallin record: --queue must be at least 1", file=sys.stderr)
        return 2
    output = Path(args.output)
    if output.is_dir():
        print(f"fallin record: {output} is a directory", file=sys.stderr)
        return 2
    if output.exists() and not args.force:
        print(f"fallin record: {output} exists (pass --force to overwrite it)", file=sys.stderr)
        return 2

    with stop_on_signals() as stop:
        try:
            with open_session(args) as session:
                metadata = run_metadata(
                    keys.run,
                    WALL_CLOCK,
                    scenario=extra.pop("scenario", ""),
                    seed=extra.pop("seed", None),
                    profile=extra.pop("profile", ""),
                    extra=extra,
                )
                try:
                    recorder = Recorder(output, keys.run, metadata, overwrite=args.force)
                except OSError as exc:
                    print(f"fallin record: cannot write {output}: {exc.strerror or exc}", file=sys.stderr)
                    return 2
                state = _Session(recorder, keys, args.queue, stop)
                state.thread.start()
                try:
                    data = session.declare_subscriber(keys.all, state.on_sample)
                    alive = session.liveliness().declare_subscriber(keys.alive_all, state.on_alive, history=True)
                    print(f"fallin record: ready: recording {keys.all} into {output}", file=sys.stderr, flush=True)
                    stop.wait()
                    data.undeclare()
                    alive.undeclare()
                finally:
                    state.end()
                    if state.error is None:
                        recorder.add_metadata(
                            {
                                **metadata,
                                **_learnt(state.finished, metadata),
                                "ended": "finished" if state.finished is not None else "stopped",
                                "missed": str(state.missed),
                            }
                        )
                    try:
                        recorder.close()
                    except OSError as exc:
                        state.error = state.error or exc
        except ZenohConfigError as exc:
            print(f"fallin record: {exc}", file=sys.stderr)
            return 2
        except ZenohOpenError as exc:
            print(f"fallin record: {exc}", file=sys.stderr)
            return 1

    _print_counts(recorder, output, state)
    if state.error is not None:
        print(f"fallin record: writing {output} failed: {state.error}", file=sys.stderr)
        return 1
    return 0


def _print_counts(recorder: Recorder, output: Path, state: _Session) -> None:
    why = "the run finished" if state.finished is not None else "stopped"
    lines = [f"recorded {recorder.total} messages on {len(recorder.counts)} channels into {output} ({why})"]
    lines += [f"{count:10d}  {topic}" for topic, count in sorted(recorder.counts.items())]
    lines.append(f"missed {state.missed}")
    print("\n".join(lines), flush=True)
