"""Summarize an MCAP recording: whether it was finalized, its duration, its channels with message counts and
rates, its schemas and the run's metadata.

    fallin info FILE.mcap [--json]

A finalized file (one with a summary and footer) answers from its summary. A file whose recorder died (no
footer) is read linearly up to its last readable chunk and reported as
"incomplete (not finalized): N messages readable".

Exit status: 0, or 2 for a file that is no fallin recording (missing, a directory, unreadable, empty, not MCAP,
or without fallin channels), with a one-line message.
"""

from __future__ import annotations

import argparse
import json

from tools.mcap.overview import as_dict, format_text
from tools.mcap.reader import open_recording


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE.mcap", help="the recording")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace) -> int:
    _, overview = open_recording(args.file)
    info = as_dict(overview)
    print(json.dumps(info) if args.json else format_text(info))
    return 0
