"""Print a recording's messages as JSON lines, one message each, for jq and pandas.

    fallin cat FILE.mcap [--keys EXPR ...] [--exclude EXPR ...] [--start SECONDS] [--end SECONDS]

Each line is an object: `t` (seconds from the recording's first message), `log_time` and `publish_time` (ns),
`topic`, `sequence`, `schema`, and `message`, the message decoded from its JSON, or, for a channel that is not
JSON (the Foxglove scene is protobuf), `data_base64`. Keys are zenoh key expressions relative to the run
(`robot/*/cmd`, `**/status`) unless they start with `fallin/`; times are seconds from the first message. FILE may
be a split recording's name (its parts FILE-000.mcap, ... are read as one run).

    fallin cat run.mcap --keys 'robot/3/cmd' | jq -c '[.t, .message.v]'
    pandas.read_json("lines.jsonl", lines=True)

Exit status: 0, 1 for a damaged file (what reads before the damage is printed, the problem on stderr), 2 for a
file that is no fallin recording or a bad key expression or window.
"""

from __future__ import annotations

import argparse
import sys

from fallin.tools.cli.slicing import add_slice_arguments, slice_from_args
from fallin.tools.mcap.parts import open_run
from fallin.tools.mcap.slicing import json_line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE.mcap", help="the recording (or a split recording's name)")
    add_slice_arguments(parser)


def run(args: argparse.Namespace) -> int:
    recording = open_run(args.file)
    overview = recording.overview(verify=False)
    chosen = slice_from_args(args, overview.run)
    write = sys.stdout.write
    for schema, channel, message in chosen.messages(recording, overview.start):
        write(json_line(schema, channel, message, overview.start) + "\n")
    sys.stdout.flush()
    if recording.problem is not None:
        kind = "damaged" if recording.damaged else "incomplete"
        print(f"fallin cat: {args.file}: {kind}: {recording.problem}", file=sys.stderr)
    return 1 if recording.damaged else 0
