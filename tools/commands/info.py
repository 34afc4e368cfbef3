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

from tools.mcap.reader import Overview, open_recording, status_line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE.mcap", help="the recording")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def as_dict(overview: Overview) -> dict:
    duration = overview.duration
    return {
        "file": str(overview.path),
        "bytes": overview.size,
        "finalized": overview.finalized,
        "complete": overview.finalized and overview.problem is None,
        "status": status_line(overview),
        "problem": overview.problem,
        "run": overview.run,
        "clock": overview.clock,
        "messages": overview.messages,
        "start_time": overview.start,
        "end_time": overview.end,
        "duration": duration,
        "metadata": overview.metadata,
        "channels": [
            {
                "id": c.id,
                "topic": c.topic,
                "schema": c.schema_name,
                "schema_encoding": c.schema_encoding,
                "message_encoding": c.message_encoding,
                "count": c.count,
                "rate": c.count / duration if duration > 0 else None,
            }
            for c in overview.channels
        ],
        "schemas": [
            {"id": s.id, "name": s.name, "encoding": s.encoding, "bytes": len(s.data)} for s in overview.schemas
        ],
    }


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"  # pragma: no cover


def format_text(info: dict) -> str:
    clock = "simulated time" if info["clock"] == "sim" else "wall clock"
    lines = [
        f"file      {info['file']} ({_size(info['bytes'])})",
        f"status    {info['status']}" + (f" -- stopped at: {info['problem']}" if info["problem"] else ""),
        f"run       {info['run'] or '?'}  ({clock})",
        f"duration  {info['duration']:.3f} s   messages {info['messages']}",
    ]
    meta = info["metadata"]
    if meta:
        lines.append("metadata")
        lines += [f"  {key:14s} {value}" for key, value in meta.items()]
    lines.append(f"channels  {len(info['channels'])}")
    lines.append(f"  {'count':>8} {'rate/s':>9}  {'schema':22s} topic")
    for c in info["channels"]:
        rate = f"{c['rate']:9.2f}" if c["rate"] is not None else f"{'-':>9}"
        lines.append(f"  {c['count']:8d} {rate}  {c['schema'] or '(none)':22s} {c['topic']}")
    lines.append(f"schemas   {len(info['schemas'])}")
    lines += [f"  {s['id']:3d}  {s['name']:22s} {s['encoding']:10s} {s['bytes']:6d} B" for s in info["schemas"]]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    _, overview = open_recording(args.file)
    info = as_dict(overview)
    print(json.dumps(info) if args.json else format_text(info))
    return 0
