"""The options that cut a recording, shared by `fallin cat` and `fallin filter`: keys and a time window
(tools/mcap/select.py)."""

from __future__ import annotations

import argparse

from fallin.tools.cli.errors import BadInput
from fallin.tools.mcap.select import KeySelection, SelectionError, TimeWindow
from fallin.tools.mcap.slicing import Slice


def add_slice_arguments(parser: argparse.ArgumentParser) -> None:
    """The options that cut a recording (cat, filter): keys and a time window (tools/mcap/select.py)."""
    parser.add_argument("--keys", nargs="+", default=[], metavar="EXPR", help="only these keys (relative to the run)")
    parser.add_argument("--exclude", nargs="+", default=[], metavar="EXPR", help="leave these keys out")
    parser.add_argument("--start", type=float, metavar="SECONDS", help="from this time after the first message")
    parser.add_argument("--end", type=float, metavar="SECONDS", help="up to this time after the first message")


def slice_from_args(args: argparse.Namespace, run: str | None) -> Slice:
    """The keys and window of the command line, for `run`; BadInput for a bad expression or window."""
    try:
        select = KeySelection.parse(run or "*", args.keys, args.exclude)
        return Slice(select, TimeWindow(args.start, args.end))
    except SelectionError as exc:
        raise BadInput(str(exc)) from None
