"""Republish an MCAP recording over zenoh, with its original pacing and its exact bytes.

    fallin replay FILE.mcap [--rate F] [--loop] [--start-offset S] [--keys EXPR] [--run NEW]
                  [--remap OLD:=NEW ...] [--wait-match S] [zenoh flags]

Messages go out in file order (the order they were received), each at its log time relative to the first one,
scaled by 1/--rate, on monotonic deadlines; the payload is the recorded bytes, put with CongestionControl.BLOCK
and a fresh timestamp. Recorded liveliness changes (the `alive` channel) become liveliness tokens again. The
derived Foxglove scene channel is not republished.

Where it goes. By default every key fallin/<recorded run>/... is republished as fallin/<recorded run>-replay/...,
so a replay never feeds a live run by accident; --run NEW picks the namespace (the recorded run's own name
included, deliberately). --remap OLD:=NEW (repeatable) rewrites a key prefix instead: a recorded key equal to OLD
or under OLD/ becomes NEW + the rest; the longest matching OLD wins, and a remapped key skips the run rename.

What goes. --keys EXPR (a zenoh key expression, e.g. 'fallin/sim/robot/3/obs' or 'fallin/sim/robot/*/obs')
keeps the recorded keys that it intersects -- matched against the keys as recorded, before any renaming.
--start-offset S skips the first S seconds of the recording. --wait-match S waits up to S seconds, before the
first message, until every key to be replayed has a matching subscriber.

On a terminal it shows its progress on stderr; at the end it prints the count per published key.
Exit status: 0 replayed (or interrupted with SIGINT/SIGTERM), 1 zenoh could not open, 2 a bad file or argument.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading

import zenoh

from fallin.agents.wire import RUN_PATTERN, WireError, check_run
from fallin.tools.cli.errors import BadInput
from fallin.tools.mcap.parts import open_run
from fallin.tools.mcap.reader import status_line
from fallin.tools.mcap.replayer import Plan, Replayer
from fallin.tools.mcap.writer import alive_topic, scene_topic
from fallin.tools.zenoh.config import add_zenoh_arguments
from fallin.tools.zenoh.session import open_session
from fallin.tools.zenoh.signals import stop_on_signals

REPLAY_SUFFIX = "-replay"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE.mcap", help="the recording")
    parser.add_argument("--rate", type=float, default=1.0, help="speed factor: 2 replays twice as fast (default 1)")
    parser.add_argument("--loop", action="store_true", help="start over at the end, until interrupted")
    parser.add_argument("--start-offset", type=float, default=0.0, metavar="S", help="skip the first S seconds")
    parser.add_argument("--keys", metavar="EXPR", help="replay only the recorded keys this key expression intersects")
    parser.add_argument("--run", metavar="NEW", help=f"run namespace to publish under (default: <run>{REPLAY_SUFFIX})")
    parser.add_argument(
        "--remap", action="append", default=[], metavar="OLD:=NEW", help="rewrite the key prefix OLD as NEW"
    )
    parser.add_argument(
        "--wait-match",
        type=float,
        default=0.0,
        metavar="S",
        help="wait up to S seconds for a subscriber on every replayed key before starting (default 0)",
    )
    add_zenoh_arguments(parser)


class ReplayError(BadInput):
    """A bad argument, with a message for the user."""


def default_run(recorded: str) -> str:
    """The recorded run's name + "-replay", shortened so it stays a valid run name."""
    limit = 64 - len(REPLAY_SUFFIX)
    return check_run(recorded[:limit] + REPLAY_SUFFIX)


def _remaps(items: list[str]) -> tuple[tuple[str, str], ...]:
    out = []
    for item in items:
        old, sep, new = item.partition(":=")
        old, new = old.strip().rstrip("/"), new.strip().rstrip("/")
        if not sep or not old or not new:
            raise ReplayError(f"--remap wants OLD:=NEW, got {item!r}")
        for part in (old, new):
            if any(c in part for c in "*$?#"):
                raise ReplayError(f"--remap prefixes are plain keys, without wildcards: {part!r}")
            try:
                zenoh.KeyExpr(part)
            except zenoh.ZError:
                raise ReplayError(f"--remap: {part!r} is not a valid zenoh key") from None
        out.append((old, new))
    return tuple(sorted(out, key=lambda pair: -len(pair[0])))


def make_plan(args: argparse.Namespace, recorded_run: str | None) -> Plan:
    if not (math.isfinite(args.rate) and args.rate > 0):
        raise ReplayError(f"--rate must be a positive number, got {args.rate}")
    if not (math.isfinite(args.start_offset) and args.start_offset >= 0):
        raise ReplayError(f"--start-offset must be >= 0 seconds, got {args.start_offset}")
    if not (math.isfinite(args.wait_match) and args.wait_match >= 0):
        raise ReplayError(f"--wait-match must be >= 0 seconds, got {args.wait_match}")
    recorded = recorded_run or "unknown"
    try:
        run = check_run(args.run) if args.run else default_run(recorded)
    except WireError:
        raise ReplayError(f"--run must be a run name matching {RUN_PATTERN}, got {args.run!r}") from None
    keys = None
    if args.keys:
        try:
            keys = zenoh.KeyExpr(args.keys)
        except zenoh.ZError:
            raise ReplayError(f"--keys: {args.keys!r} is not a valid zenoh key expression") from None
    return Plan(recorded, run, _remaps(args.remap), keys)


def run(args: argparse.Namespace) -> int:
    recording = open_run(args.file)
    overview = recording.overview()
    plan = make_plan(args, overview.run)
    skip = {scene_topic(plan.recorded_run), alive_topic(plan.recorded_run)} if overview.run else set()
    topics = [c.topic for c in overview.channels if c.count and c.topic not in skip and plan.selected(c.topic)]
    if not topics and not (overview.run and any(c.topic == alive_topic(plan.recorded_run) for c in overview.channels)):
        why = f"no recorded key matches --keys {args.keys}" if args.keys else "no messages to replay"
        if overview.problem is not None:
            why += f" ({status_line(overview)})"
        raise BadInput(f"{args.file}: {why}")
    for topic in topics:
        try:
            zenoh.KeyExpr(plan.target(topic))
        except zenoh.ZError:
            raise BadInput(f"{topic} would become the invalid key {plan.target(topic)!r}") from None
    if plan.run == plan.recorded_run and not plan.remaps:
        print(f"fallin replay: replaying into the recorded run's own namespace {plan.run!r}", file=sys.stderr)
    if overview.problem is not None:
        print(f"fallin replay: {args.file}: {status_line(overview)}: replaying what is readable", file=sys.stderr)
    total_s = max(overview.duration - args.start_offset, 0.0)
    with stop_on_signals() as stop, open_session(args) as session:
        replayer = Replayer(session, recording, plan, stop)
        passes = _replay(args, replayer, plan, topics, total_s, stop)
    total = sum(n for key, n in replayer.counts.items() if not key.endswith("(liveliness)"))
    lines = [f"replayed {total} messages on {len(replayer.publishers)} keys as run {plan.run} ({passes} pass(es))"]
    lines += [f"{count:10d}  {key}" for key, count in sorted(replayer.counts.items())]
    print("\n".join(lines), flush=True)
    return 0


def _replay(
    args: argparse.Namespace, replayer: Replayer, plan: Plan, topics: list[str], total_s: float, stop: threading.Event
) -> int:
    """Wait for the subscribers (--wait-match), then play the file (again and again with --loop); the passes."""
    if args.wait_match > 0:
        missing = replayer.wait_for_subscribers(topics, args.wait_match)
        if missing:
            shown = ", ".join(missing[:3]) + (" ..." if len(missing) > 3 else "")
            print(f"fallin replay: no subscriber after {args.wait_match:g} s on {shown}", file=sys.stderr)
    print(f"fallin replay: replaying {args.file} as run {plan.run} at rate {args.rate:g}", file=sys.stderr)
    passes = 0
    while not stop.is_set():
        finished = replayer.play(args.rate, args.start_offset, total_s)
        passes += 1
        if not finished or not args.loop:
            break
        replayer.clear_tokens()
    replayer.clear_tokens()
    return passes
