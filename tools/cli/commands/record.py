"""Record a run into an MCAP file: everything published under fallin/RUN/** and the run's liveliness tokens.

    fallin record OUT.mcap --run RUN [--keys EXPR ...] [--exclude EXPR ...]
                  [--split-size SIZE] [--split-duration SECONDS] [--metadata KEY=VALUE ...] [zenoh flags]

--keys and --exclude choose the keys written (zenoh key expressions, relative to the run unless they start with
`fallin/`: `--keys 'robot/*/cmd' world/state`, `--exclude 'robot/*/obs'`); the liveliness channel is
`fallin/RUN/alive` and the Foxglove scene comes with the world state. The recorder still watches the run's events
for its end.

--split-size (bytes, or with K, M, G: 64M) and --split-duration (seconds) write numbered files OUT-000.mcap,
OUT-001.mcap, ..., each a finalized MCAP file; `fallin info`, `analyze`, `replay`, `cat` and `filter` take OUT.mcap
as the run they make together (tools/mcap/parts.py).

Each sample is written exactly as received (its bytes, on a channel named by its key; log time = receipt,
publish time = the sender's timestamp), with the world states also drawn as a Foxglove scene; see
tools/mcap/writer.py for the file's layout. Once subscribed it prints `fallin record: ready ...` on stderr.

It stops, writes the summary and footer and exits 0 on SIGINT or SIGTERM, or when the world announces the end of
the run (a "finished" event). Chunks reach the disk at least every half second, so after a crash (SIGKILL) the
file is readable up to its last chunk (`fallin info` says it is incomplete). The zenoh callback hands samples to
the writer thread through a bounded queue (--queue); should it ever overflow, the samples that did not fit are
counted and reported as "missed". On exit it prints the per-channel counts.

Exit status: 0 recorded, 1 a write failed or zenoh could not open, 2 bad arguments (or OUT exists: --force).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from fallin.agents.wire import Keys
from fallin.tools.cli.errors import BadInput, Failed
from fallin.tools.cli.outputs import add_force_argument, check_outputs
from fallin.tools.mcap.parts import SplitRecorder, existing_parts, part_path
from fallin.tools.mcap.recorder import LiveRecorder
from fallin.tools.mcap.select import KeySelection, SelectionError
from fallin.tools.mcap.writer import WALL_CLOCK, Recorder, run_metadata
from fallin.tools.zenoh.config import add_zenoh_arguments
from fallin.tools.zenoh.session import open_session
from fallin.tools.zenoh.signals import stop_on_signals

DEFAULT_QUEUE = 20000
"""Samples the queue holds: ~10 s of a 64-robot run at 10 ticks/s."""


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
    parser.add_argument("--keys", nargs="+", default=[], metavar="EXPR", help="record only these keys")
    parser.add_argument("--exclude", nargs="+", default=[], metavar="EXPR", help="do not record these keys")
    parser.add_argument("--split-size", metavar="SIZE", help="start a new numbered file past SIZE bytes (K, M, G)")
    parser.add_argument(
        "--split-duration", type=float, metavar="SECONDS", help="start a new numbered file every SECONDS"
    )
    add_force_argument(parser, "OUT.mcap")
    parser.add_argument(
        "--queue", type=int, default=DEFAULT_QUEUE, help=f"samples buffered for the writer (default {DEFAULT_QUEUE})"
    )
    add_zenoh_arguments(parser)


def _parse_metadata(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise BadInput(f"--metadata wants KEY=VALUE, got {item!r}")
        out[key.strip()] = value
    return out


_UNITS = {"": 1, "K": 1024, "M": 1024**2, "G": 1024**3}


def _size(text: str) -> int:
    """A size in bytes: 1000000, 512K, 64M, 1G (powers of 1024)."""
    digits, unit = text.strip()[:-1], text.strip()[-1:].upper()
    if unit.isdigit():
        digits, unit = text.strip(), ""
    try:
        value = float(digits) * _UNITS[unit]
    except (KeyError, ValueError):
        raise BadInput(f"--split-size wants bytes, or a number with K, M or G, got {text!r}") from None
    if not value >= 4096:
        raise BadInput(f"--split-size: a part must hold at least 4096 bytes, got {text!r}")
    return int(value)


def _outputs(args: argparse.Namespace) -> Path:
    """OUT, checked; for a split recording its first part too, and an earlier split's parts removed (--force)."""
    if args.split_duration is not None and not args.split_duration > 0:
        raise BadInput(f"--split-duration must be a number of seconds > 0, got {args.split_duration}")
    if args.split_size is not None:
        args.split_size = _size(args.split_size)
    [output] = check_outputs(args.output, force=args.force)
    if args.split_size is None and args.split_duration is None:
        return output
    if output.exists():
        raise BadInput(f"{output} exists: a split recording's parts are read under its name (remove it first)")
    check_outputs(part_path(output, 0), force=args.force)
    for stale in existing_parts(output):
        stale.unlink()
    return output


def _recorder(args: argparse.Namespace, output: Path, run: str, metadata: dict[str, str]) -> Recorder | SplitRecorder:
    if args.split_size is None and args.split_duration is None:
        return Recorder(output, run, metadata, overwrite=args.force)
    return SplitRecorder(
        output, run, metadata, max_bytes=args.split_size, max_seconds=args.split_duration, overwrite=args.force
    )


def run(args: argparse.Namespace) -> int:
    keys = Keys(args.run)
    extra = _parse_metadata(args.metadata)
    if args.queue < 1:
        raise BadInput("--queue must be at least 1")
    try:
        select = KeySelection.parse(keys.run, args.keys, args.exclude)
    except SelectionError as exc:
        raise BadInput(str(exc)) from None
    output = _outputs(args)
    with contextlib.ExitStack() as stack:  # unwinds in reverse: subscribers, writer and file, session, signals
        stop = stack.enter_context(stop_on_signals())
        session = stack.enter_context(open_session(args))
        metadata = run_metadata(
            keys.run,
            WALL_CLOCK,
            scenario=extra.pop("scenario", ""),
            seed=extra.pop("seed", None),
            profile=extra.pop("profile", ""),
            extra=extra,
        )
        try:
            recorder = _recorder(args, output, keys.run, metadata)
        except OSError as exc:
            raise BadInput(f"cannot write {output}: {exc.strerror or exc}") from None
        live = LiveRecorder(recorder, keys, args.queue, stop, select)
        live.thread.start()
        stack.callback(live.close, metadata)
        stack.callback(session.declare_subscriber(keys.all, live.on_sample).undeclare)
        alive = session.liveliness().declare_subscriber(keys.alive_all, live.on_alive, history=True)
        stack.callback(alive.undeclare)
        stack.callback(session.liveliness().declare_token(keys.alive_recorder).undeclare)  # subscribed: say so
        print(f"fallin record: ready: recording {keys.all} into {output}", file=sys.stderr, flush=True)
        stop.wait()
    _print_counts(recorder, output, live)
    if live.error is not None:
        raise Failed(f"writing {output} failed: {live.error}")
    return 0


def _print_counts(recorder: Recorder | SplitRecorder, output: Path, state: LiveRecorder) -> None:
    why = "the run finished" if state.finished is not None else "stopped"
    into = str(output)
    if isinstance(recorder, SplitRecorder):
        into = f"{len(recorder.paths)} parts {recorder.paths[0].name} .. {recorder.paths[-1].name}"
    lines = [f"recorded {recorder.total} messages on {len(recorder.counts)} channels into {into} ({why})"]
    lines += [f"{count:10d}  {topic}" for topic, count in sorted(recorder.counts.items())]
    lines.append(f"missed {state.missed}")
    print("\n".join(lines), flush=True)
