"""Recorder throughput benchmark: the highest message rate `fallin record` keeps without losing a message.

    python -m fallin.tools.bench.record [--robots 64] [--seconds 3] [--rates 10,20,40] [--json]

starts a router on a free 127.0.0.1 port and, for each rate (ticks per second), a `fallin record` process and
a publisher process that sends a run's traffic for that many robots: per tick, one observation per robot
(~5 KiB: each other robot as a fiducial, a 180-beam laser scan), one world state (~6 KiB), one command and one
status per robot (~100 B each), then a "finished" event, which makes the recorder finalize and exit. Each put
carries a timestamp and uses CongestionControl.BLOCK, so zenoh itself drops nothing: a loss can only be the
recorder's. The file is then read back and counted against what was sent.

Without --rates it doubles the rate from 10 ticks/s until a trial loses messages (or the publisher cannot send
that fast), then bisects twice between the last good and the first bad rate. It prints one row per trial and
the highest rate sustained without loss.

The publisher also runs on its own (the tests use it):

    python -m fallin.tools.bench.record publish --run R --robots N --tick-rate HZ --ticks T [--finish] [--token]
        [zenoh flags]

It prints `ready` once every key has a matching subscriber, then `sent {json}` (counts per key) when done, and
stays up until SIGINT/SIGTERM (closing right away could drop the tail of its send queue).

Exit status: 0 measured, 1 a process failed, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import random
import sys
import tempfile
import time
from pathlib import Path

import zenoh

from fallin.agents import wire
from fallin.agents.wire import Command, Event, Fiducial, Keys, LaserScan, Observation, RobotTruth, Status, WorldState
from fallin.tools.bench.pingpong import _wait_matching
from fallin.tools.cli.errors import reported
from fallin.tools.cli.terminal import table
from fallin.tools.mcap.reader import Recording
from fallin.tools.mcap.writer import alive_topic, scene_topic
from fallin.tools.processes.supervisor import Child
from fallin.tools.zenoh.config import add_zenoh_arguments
from fallin.tools.zenoh.session import free_port, open_session
from fallin.tools.zenoh.signals import stop_on_signals

READY_TIMEOUT = 30.0
TICK = 0.1
"""Simulated seconds per tick of the generated traffic."""
LASER_BEAMS = 180
BENCH_QUEUE = 2000


# --- the traffic -----------------------------------------------------------------------------------------------


def _stamp(template: bytes, tick: int, t: float | None) -> bytes:
    """`template` (encoded with tick 0 and t 0.0) for tick `tick` at time `t`: still a valid wire message."""
    out = template.replace(b'"tick":0,', b'"tick":%d,' % tick, 1)
    if t is not None:
        out = out.replace(b'"t":0.0,', b'"t":' + repr(float(t)).encode() + b",", 1)
    return out


def templates(run: str, robots: int, seed: int = 1) -> list[tuple[str, bytes, bool]]:
    """One tick's messages of a `robots`-robot run, as (key, payload with tick 0 / t 0.0, carries t): every
    robot's observation, the world state, every robot's command and status. Deterministic in `seed`."""
    keys = Keys(run)
    rng = random.Random(seed)
    out: list[tuple[str, bytes, bool]] = []
    truths = []
    for robot in range(1, robots + 1):
        fiducials = tuple(
            Fiducial(other, round(rng.uniform(0.5, 20.0), 6), rng.uniform(-3.1, 3.1))
            for other in range(1, robots + 1)
            if other != robot
        )
        ranges = tuple(math.inf if rng.random() < 0.3 else round(rng.uniform(0.1, 8.0), 4) for _ in range(LASER_BEAMS))
        laser = LaserScan(-math.pi / 2, math.pi / (LASER_BEAMS - 1), 8.0, ranges)
        y, heading = rng.uniform(-2, 2), rng.uniform(-3, 3)
        obs = Observation(robot, 0, 0.0, y, heading, fiducials, laser)
        out.append((keys.obs(robot), wire.encode(obs), True))
        values = [rng.uniform(0, 64), y, heading, rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)]
        truths.append(RobotTruth(robot, *(round(v, 4) for v in values)))
    out.append((keys.world_state, wire.encode(WorldState(0, 0.0, tuple(truths), 0)), True))
    for robot in range(1, robots + 1):
        command = Command(robot, 0, rng.uniform(-1, 1), 0.0, rng.uniform(-1, 1))
        out.append((keys.cmd(robot), wire.encode(command), False))
    for robot in range(1, robots + 1):
        seen = tuple(r for r in (robot - 1, robot + 1) if 1 <= r <= robots)
        out.append((keys.status(robot), wire.encode(Status(robot, 0, "between", "flow", seen)), False))
    return out


def tick_messages(tmpl: list[tuple[str, bytes, bool]], tick: int) -> list[tuple[str, bytes]]:
    """The messages of tick `tick` (time tick * TICK)."""
    t = round(tick * TICK, 9)
    return [(key, _stamp(payload, tick, t if has_t else None)) for key, payload, has_t in tmpl]


def finished_event(ticks: int) -> bytes:
    detail = {"scenario": "bench", "profile": "bench", "seed": 1}
    return wire.encode(Event("finished", tick=ticks, t=round(ticks * TICK, 9), detail=detail))


# --- the publisher process -------------------------------------------------------------------------------------


def _publish(args: argparse.Namespace) -> int:
    keys = Keys(args.run)
    tmpl = templates(args.run, args.robots, args.seed)
    with stop_on_signals() as stop, open_session(args) as session:
        block = zenoh.CongestionControl.BLOCK
        publishers = {key: session.declare_publisher(key, congestion_control=block) for key, _, _ in tmpl}
        publishers.setdefault(keys.world_events, session.declare_publisher(keys.world_events, congestion_control=block))
        token = session.liveliness().declare_token(keys.alive_world) if args.token else None
        for publisher in publishers.values():
            if not _wait_matching(publisher, stop, READY_TIMEOUT):
                print("error no matching subscriber", flush=True)
                return 1
        print("ready", flush=True)
        counts = dict.fromkeys(publishers, 0)
        sent_bytes = 0
        start = time.monotonic()
        for tick in range(args.ticks):
            if stop.is_set():
                return 1
            if args.tick_rate > 0:
                delay = start + tick / args.tick_rate - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    return 1
            for key, payload in tick_messages(tmpl, tick):
                publishers[key].put(payload, timestamp=session.new_timestamp())
                counts[key] += 1
                sent_bytes += len(payload)
        elapsed = time.monotonic() - start
        if args.tick_rate > 0:  # the last tick's period counts too: n ticks take n / rate seconds
            elapsed = max(elapsed, args.ticks / args.tick_rate)
        if args.finish:
            payload = finished_event(args.ticks)
            publishers[keys.world_events].put(payload, timestamp=session.new_timestamp())
            counts[keys.world_events] += 1
        messages = sum(n for key, n in counts.items() if key != keys.world_events)
        report = {
            "messages": messages,
            "bytes": sent_bytes,
            "elapsed": elapsed,
            "rate": messages / elapsed if elapsed > 0 else math.inf,
            "counts": {key: n for key, n in counts.items() if n},
        }
        print("sent " + json.dumps(report), flush=True)
        stop.wait()
        del token
    return 0


# --- one trial: router already up, recorder + publisher ---------------------------------------------------------


def trial(endpoint: str, workdir: Path, robots: int, tick_rate: float, ticks: int, queue_size: int = 0) -> dict:
    """Record `ticks` ticks of `robots`-robot traffic sent at `tick_rate` ticks/s; count what reached the file.
    `queue_size`: the recorder's --queue (0: its default)."""
    run = f"bench-{robots}-{int(tick_rate * 1000)}"
    path = workdir / f"{run}.mcap"
    extra = ["--queue", str(queue_size)] if queue_size else []
    recorder = Child(
        ["-m", "fallin.tools.cli", "record", str(path), "--run", run, "--force", "--connect", endpoint, *extra],
        stderr="merge",
    )
    publisher = None
    try:
        if not recorder.ready(timeout=READY_TIMEOUT):
            raise RuntimeError(f"the recorder did not start (status {recorder.poll()})")
        publisher = Child(
            ["-m", "fallin.tools.bench.record", "publish", "--run", run, "--robots", str(robots), "--tick-rate",
             str(tick_rate), "--ticks", str(ticks), "--finish", "--connect", endpoint],
            stderr="merge",
        )  # fmt: skip
        sent_line = publisher.wait_for("^sent ", timeout=READY_TIMEOUT + ticks / tick_rate * 4 + 30)
        if sent_line is None:
            raise RuntimeError(f"the publisher did not finish (status {publisher.poll()})")
        sent = json.loads(sent_line.string[len("sent ") :])
        status = recorder.finish(timeout=60)
        tail = recorder.rest(timeout=5)
        if status != 0:
            raise RuntimeError(f"the recorder exited with status {status}: {' / '.join(tail[-3:])}")
    finally:
        if publisher is not None:
            publisher.stop()
        recorder.stop()
    missed = next((int(line.split()[1]) for line in tail if line.startswith("missed ")), -1)
    recording = Recording(path)
    derived = {scene_topic(run), alive_topic(run), Keys(run).world_events}
    got: dict[str, int] = {}
    for channel, _ in recording.messages():
        got[channel.topic] = got.get(channel.topic, 0) + 1
    lost = sum(max(n - got.get(key, 0), 0) for key, n in sent["counts"].items() if key not in derived)
    recorded = sum(n for key, n in got.items() if key not in derived)
    target = tick_rate * len(templates(run, robots)) if tick_rate > 0 else math.inf
    with contextlib.suppress(OSError):
        path.unlink()
    return {
        "tick_rate": tick_rate,
        "target": target,
        "sent": sent["messages"],
        "rate": sent["rate"],
        "mib_s": sent["bytes"] / max(sent["elapsed"], 1e-9) / 2**20,
        "recorded": recorded,
        "lost": lost,
        "missed": missed,
        "finalized": recording.finalized and not recording.incomplete,
        "ok": lost == 0 and missed == 0 and sent["rate"] >= 0.95 * target,
    }


def format_table(rows: list[dict]) -> str:
    headers = ("ticks/s", "target msg/s", "sent msg/s", "MiB/s", "recorded", "lost", "missed", "result")
    body = [
        (
            f"{row['tick_rate']:.1f}",
            f"{row['target']:.0f}",
            f"{row['rate']:.0f}",
            f"{row['mib_s']:.2f}",
            str(row["recorded"]),
            str(row["lost"]),
            str(row["missed"]),
            "ok" if row["ok"] else ("LOSS" if row["lost"] or row["missed"] else "publisher too slow"),
        )
        for row in rows
    ]
    return table(headers, body)


def _sweep(endpoint: str, workdir: Path, args: argparse.Namespace) -> list[dict]:
    rows: list[dict] = []

    def measure(rate: float) -> dict:
        row = trial(endpoint, workdir, args.robots, rate, max(int(rate * args.seconds), 1), args.queue)
        rows.append(row)
        print(format_table([row]).splitlines()[-1], file=sys.stderr, flush=True)
        return row

    if args.rates:
        for rate in args.rates:
            measure(rate)
        return rows
    good, bad, rate = None, None, 10.0
    while rate <= args.max_rate:
        if measure(rate)["ok"]:
            good, rate = rate, rate * 2
        else:
            bad = rate
            break
    if good is not None and bad is not None:
        for _ in range(2):
            middle = (good + bad) / 2
            if measure(middle)["ok"]:
                good = middle
            else:
                bad = middle
    return rows


def _orchestrate(args: argparse.Namespace) -> int:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = Child(["-m", "fallin.tools.cli", "router", "--listen", endpoint], stderr="merge")
    try:
        if not router.ready(timeout=READY_TIMEOUT):
            print("bench record: the router did not start", file=sys.stderr)
            return 1
        with tempfile.TemporaryDirectory(prefix="fallin-bench-record-") as tmp:
            print(f"{args.robots} robots, {len(templates('b', args.robots))} messages per tick, "
                  f"{args.seconds:g} s per trial, recorder queue {args.queue}", file=sys.stderr)  # fmt: skip
            rows = _sweep(endpoint, Path(tmp), args)
    except RuntimeError as exc:
        print(f"bench record: {exc}", file=sys.stderr)
        return 1
    finally:
        router.stop()
    best = max((row for row in rows if row["ok"]), key=lambda row: row["rate"], default=None)
    if args.json:
        print(json.dumps({"robots": args.robots, "rows": rows, "best": best}))
        return 0
    print(format_table(rows))
    if best is None:
        print("no rate was sustained without loss")
    else:
        print(
            f"highest sustained without loss: {best['rate']:.0f} msg/s ({best['mib_s']:.1f} MiB/s), "
            f"{best['tick_rate']:g} ticks/s of {args.robots}-robot traffic"
        )
    return 0


def _rates(text: str) -> list[float]:
    rates = [float(x) for x in text.split(",") if x.strip()]
    if not rates or any(not math.isfinite(r) or r <= 0 for r in rates):
        raise argparse.ArgumentTypeError("rates must be positive numbers, comma-separated")
    return rates


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("role", nargs="?", choices=("bench", "publish"), default="bench", help=argparse.SUPPRESS)
    parser.add_argument("--robots", type=int, default=64, help="robots of the simulated run (default 64)")
    parser.add_argument("--seconds", type=float, default=3.0, help="seconds of traffic per trial (default 3)")
    parser.add_argument("--rates", type=_rates, help="ticks per second to try, comma-separated (default: search)")
    parser.add_argument("--max-rate", type=float, default=2560.0, help="stop the search there (ticks/s)")
    parser.add_argument(
        "--queue",
        type=int,
        default=BENCH_QUEUE,
        help=f"the recorder's --queue (default {BENCH_QUEUE}: small, so a buffer cannot hide a writer that falls "
        "behind within one trial)",
    )
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    publish = parser.add_argument_group("publish role")
    publish.add_argument("--run", default="bench", help="run name (publish)")
    publish.add_argument("--tick-rate", type=float, default=10.0, help="ticks per second, 0: flat out (publish)")
    publish.add_argument("--ticks", type=int, default=30, help="ticks to send (publish)")
    publish.add_argument("--seed", type=int, default=1, help="seed of the generated values (publish)")
    publish.add_argument("--finish", action="store_true", help="end with a 'finished' event (publish)")
    publish.add_argument("--token", action="store_true", help="hold the world's liveliness token (publish)")
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    if args.robots < 1 or args.robots > wire.MAX_ROBOTS or args.seconds <= 0 or args.ticks < 0:
        print("bench record: --robots must be in 1..1024, --seconds > 0, --ticks >= 0", file=sys.stderr)
        return 2
    return reported("bench record", lambda: _publish(args) if args.role == "publish" else _orchestrate(args))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m fallin.tools.bench.record", description=(__doc__ or "").strip(),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
