"""Summarize an MCAP recording: whether it was finalized, its duration, its channels with message counts and
rates, its schemas and the run's metadata.

    fallin info FILE.mcap [--json]

FILE may be the name of a split recording (`fallin record --split-size/--split-duration`): its numbered parts
FILE-000.mcap, ... are summarized as one run (channels merged, counts added, metadata `parts`).

A finalized file (one with a summary and footer) that proves intact answers from its summary. A file whose
recorder died (no footer) is read linearly up to its last readable chunk and reported as
"incomplete (not finalized): N messages readable".

Every byte is checked: every chunk's CRC and decompression (as `mcap doctor` does), the data section's CRC
(every record outside the chunks), the summary's CRC in the footer, and the parse of every record. A file with a
chunk that fails is reported as "damaged: chunk K at byte B (messages logged T0 to T1 in): WHY; N messages
readable before it", a record outside the chunks by its kind and byte offset, and a summary that fails its CRC
as "damaged (summary): ..." (it is then not trusted: the file is read from its chunks).

Exit status: 0 (a file cut short by a killed recorder included), 1 for a damaged file (its report printed all
the same), or 2 for a file that is no fallin recording (missing, a directory, unreadable, empty, not MCAP, or
without fallin channels), with a one-line message.
"""

from __future__ import annotations

import argparse
import json

from fallin.tools.mcap.overview import as_dict, format_text
from fallin.tools.mcap.parts import open_run_overview


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE.mcap", help="the recording")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace) -> int:
    _, overview = open_run_overview(args.file)
    info = as_dict(overview)
    print(json.dumps(info) if args.json else format_text(info))
    return 1 if overview.damaged else 0
