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
import json
import math
import sys
import threading
import time
from dataclasses import dataclass

import zenoh

from agents.wire import RUN_PATTERN, Keys, WireError, check_run
from tools.recording import Recording, RecordingError, alive_topic, scene_topic
from tools.zenoh_args import ZenohConfigError, ZenohOpenError, add_zenoh_arguments, open_session, stop_on_signals

REPLAY_SUFFIX = "-replay"
PROGRESS_INTERVAL = 0.25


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


class ReplayError(ValueError):
    """A bad argument, with a message for the user."""


@dataclass(frozen=True)
class Plan:
    """Which recorded keys are replayed, and under which keys."""

    recorded_run: str
    run: str
    remaps: tuple[tuple[str, str], ...]
    keys: zenoh.KeyExpr | None

    def selected(self, key: str) -> bool:
        if self.keys is None:
            return True
        try:
            return self.keys.intersects(zenoh.KeyExpr(key))
        except zenoh.ZError:
            return False

    def target(self, key: str) -> str:
        for old, new in self.remaps:
            if key == old or key.startswith(old + "/"):
                return new + key[len(old) :]
        relative = Keys(self.recorded_run).relative(key)
        return key if relative is None else Keys(self.run).absolute(relative)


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


class _Progress:
    def __init__(self, total_s: float, stream=sys.stderr) -> None:
        self.total_s = total_s
        self.stream = stream
        self.enabled = stream.isatty()
        self._last = 0.0

    def update(self, at_s: float, sent: int, force: bool = False) -> None:
        now = time.monotonic()
        if not self.enabled or (not force and now - self._last < PROGRESS_INTERVAL):
            return
        self._last = now
        self.stream.write(f"\rreplay {at_s:8.2f} / {self.total_s:.2f} s  {sent} messages\x1b[K")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\r\x1b[K")
            self.stream.flush()


class Replayer:
    """Publishes the selected messages of one recording on `session`, paced, and counts them."""

    def __init__(self, session: zenoh.Session, recording: Recording, plan: Plan, stop: threading.Event) -> None:
        self.session = session
        self.recording = recording
        self.plan = plan
        self.stop = stop
        self.skip = {scene_topic(plan.recorded_run)} if plan.recorded_run != "unknown" else set()
        self.alive = alive_topic(plan.recorded_run) if plan.recorded_run != "unknown" else None
        self.publishers: dict[str, zenoh.Publisher] = {}
        self.tokens: dict[str, zenoh.LivelinessToken] = {}
        self.counts: dict[str, int] = {}

    def publisher(self, key: str) -> zenoh.Publisher:
        publisher = self.publishers.get(key)
        if publisher is None:
            publisher = self.publishers[key] = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK
            )
        return publisher

    def wait_for_subscribers(self, topics: list[str], timeout: float) -> list[str]:
        """Declare the publishers of `topics` and wait until each has a matching subscriber; the keys without
        one after `timeout` seconds."""
        deadline = time.monotonic() + timeout
        missing = []
        for topic in topics:
            publisher = self.publisher(self.plan.target(topic))
            matched = threading.Event()
            listener = publisher.declare_matching_listener(lambda status, m=matched: status.matching and m.set())
            try:
                while not publisher.matching_status.matching and not self.stop.is_set():
                    remaining = deadline - time.monotonic()
                    if remaining <= 0 or matched.wait(min(remaining, 0.1)):
                        break
                if not publisher.matching_status.matching:
                    missing.append(publisher.key_expr)
            finally:
                listener.undeclare()
        return [str(k) for k in missing]

    def _liveliness(self, payload: bytes) -> None:
        try:
            change = json.loads(payload)
            key, kind = str(change["key"]), change["kind"]
        except (ValueError, KeyError, TypeError):
            return
        if not self.plan.selected(key):
            return
        target = self.plan.target(key)
        if kind == "put" and target not in self.tokens:
            self.tokens[target] = self.session.liveliness().declare_token(target)
        elif kind == "delete" and target in self.tokens:
            self.tokens.pop(target).undeclare()
        else:
            return
        self.counts[f"{target} (liveliness)"] = self.counts.get(f"{target} (liveliness)", 0) + 1

    def play(self, rate: float, start_offset: float, total_s: float) -> bool:
        """One pass over the file; False if interrupted."""
        progress = _Progress(total_s / rate)
        origin: int | None = None
        start = time.monotonic()
        sent = 0
        try:
            for channel, message in self.recording.messages():
                if origin is None:
                    origin = message.log_time + round(start_offset * 1e9)
                if message.log_time < origin or channel.topic in self.skip:
                    continue
                is_alive = channel.topic == self.alive
                if not is_alive and not self.plan.selected(channel.topic):
                    continue
                delay = start + (message.log_time - origin) / 1e9 / rate - time.monotonic()
                if delay > 0 and self.stop.wait(delay):
                    return False
                if self.stop.is_set():
                    return False
                if is_alive:
                    self._liveliness(message.data)
                    continue
                target = self.plan.target(channel.topic)
                self.publisher(target).put(message.data, timestamp=self.session.new_timestamp())
                self.counts[target] = self.counts.get(target, 0) + 1
                sent += 1
                progress.update((message.log_time - origin) / 1e9 / rate, sent)
            return True
        finally:
            progress.close()

    def clear_tokens(self) -> None:
        for token in self.tokens.values():
            token.undeclare()
        self.tokens.clear()


def run(args: argparse.Namespace) -> int:
    try:
        recording = Recording(args.file)
        overview = recording.overview()
        plan = make_plan(args, overview.run)
    except (RecordingError, ReplayError) as exc:
        print(f"fallin replay: {exc}", file=sys.stderr)
        return 2
    skip = {scene_topic(plan.recorded_run), alive_topic(plan.recorded_run)} if overview.run else set()
    topics = [c.topic for c in overview.channels if c.count and c.topic not in skip and plan.selected(c.topic)]
    if not topics and not (overview.run and any(c.topic == alive_topic(plan.recorded_run) for c in overview.channels)):
        why = f"no recorded key matches --keys {args.keys}" if args.keys else "no messages to replay"
        print(f"fallin replay: {args.file}: {why}", file=sys.stderr)
        return 2
    for topic in topics:
        try:
            zenoh.KeyExpr(plan.target(topic))
        except zenoh.ZError:
            print(f"fallin replay: {topic} would become the invalid key {plan.target(topic)!r}", file=sys.stderr)
            return 2
    if plan.run == plan.recorded_run and not plan.remaps:
        print(f"fallin replay: replaying into the recorded run's own namespace {plan.run!r}", file=sys.stderr)
    if not recording.finalized:
        print(f"fallin replay: {args.file} is incomplete (not finalized): replaying what is readable", file=sys.stderr)
    total_s = max(overview.duration - args.start_offset, 0.0)
    passes = 0
    with stop_on_signals() as stop:
        try:
            with open_session(args) as session:
                replayer = Replayer(session, recording, plan, stop)
                if args.wait_match > 0:
                    missing = replayer.wait_for_subscribers(topics, args.wait_match)
                    if missing:
                        shown = ", ".join(missing[:3]) + (" ..." if len(missing) > 3 else "")
                        print(f"fallin replay: no subscriber after {args.wait_match:g} s on {shown}", file=sys.stderr)
                print(f"fallin replay: replaying {args.file} as run {plan.run} at rate {args.rate:g}", file=sys.stderr)
                while not stop.is_set():
                    finished = replayer.play(args.rate, args.start_offset, total_s)
                    passes += 1
                    if not finished or not args.loop:
                        break
                    replayer.clear_tokens()
                replayer.clear_tokens()
        except ZenohConfigError as exc:
            print(f"fallin replay: {exc}", file=sys.stderr)
            return 2
        except ZenohOpenError as exc:
            print(f"fallin replay: {exc}", file=sys.stderr)
            return 1
    total = sum(n for key, n in replayer.counts.items() if not key.endswith("(liveliness)"))
    lines = [f"replayed {total} messages on {len(replayer.publishers)} keys as run {plan.run} ({passes} pass(es))"]
    lines += [f"{count:10d}  {key}" for key, count in sorted(replayer.counts.items())]
    print("\n".join(lines), flush=True)
    return 0
