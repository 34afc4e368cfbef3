"""Write the chosen keys and time window of a recording into a new MCAP file.

    fallin filter IN.mcap OUT.mcap [--keys EXPR ...] [--exclude EXPR ...] [--start SECONDS] [--end SECONDS]

OUT is a finalized MCAP file (zstd chunks, summary, footer) that `fallin info`, `analyze`, `replay` and any MCAP
reader open: the messages kept, unchanged (bytes, log and publish times, sequence numbers), the schemas and
channels they use, the run's "fallin" metadata, and a "fallin.filter" metadata record with the source, the keys,
the window and the counts read and kept. Keys are zenoh key expressions relative to the run unless they start
with `fallin/`; times are seconds from the first message. IN may be a split recording's name: its parts become
one file (with no option, `filter` joins them).

    fallin filter run.mcap cmds.mcap --keys 'robot/*/cmd' world/events --start 5 --end 15

Exit status: 0, 1 for a damaged IN (OUT holds what read before the damage), 2 for bad input (IN no fallin
recording, a bad key expression or window, OUT exists without --force or is IN).
"""

from __future__ import annotations

import argparse
import sys

from fallin.tools.cli.errors import Failed
from fallin.tools.cli.outputs import add_force_argument, check_outputs, removed_on_failure
from fallin.tools.cli.slicing import add_slice_arguments, slice_from_args
from fallin.tools.mcap.parts import open_run
from fallin.tools.mcap.slicing import write_filtered


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="IN.mcap", help="the recording (or a split recording's name)")
    parser.add_argument("output", metavar="OUT.mcap", help="the MCAP file to write")
    add_slice_arguments(parser)
    add_force_argument(parser, "OUT.mcap")


def run(args: argparse.Namespace) -> int:
    recording = open_run(args.input)
    overview = recording.overview(verify=False)
    chosen = slice_from_args(args, overview.run)
    inputs = [args.input, *(part.path for part in getattr(recording, "parts", ()))]
    [output] = check_outputs(args.output, force=args.force, inputs=inputs)
    choices = {"keys": args.keys, "exclude": args.exclude, "start": args.start, "end": args.end}
    try:
        with removed_on_failure(output):
            write_filtered(recording, overview, output, chosen, choices)
    except OSError as exc:
        raise Failed(f"writing {output} failed: {exc.strerror or exc}") from None
    print(f"kept {chosen.kept} of {chosen.read} messages into {output}")
    if recording.problem is not None:
        kind = "damaged" if recording.damaged else "incomplete"
        print(f"fallin filter: {args.input}: {kind}: {recording.problem}", file=sys.stderr)
    return 1 if recording.damaged else 0
