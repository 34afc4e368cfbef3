"""Zenoh round-trip benchmark between two processes through a fallin router.

    python -m fallin.tools.bench.pingpong --count 2000

starts a router on a free 127.0.0.1 port, a `pong` process that echoes every sample it gets on
fallin/bench/ping to fallin/bench/pong, and a `ping` process that sends one sample at a time and times the
round trip (put -> echo -> receive, so two hops through the router each way). Each of the three is its own OS
process with its own zenoh session, as the swarm runs. It prints median / p99 / max round-trip times in
microseconds for a small (~200 B) and a ~4 KiB payload, with and without zenoh's `express` (no batching) flag.

The roles also run on their own against any router, e.g. on two machines:

    python -m fallin.tools.bench.pingpong --role pong --connect tcp/ROUTER:7447
    python -m fallin.tools.bench.pingpong --role ping --connect tcp/ROUTER:7447 --count 5000

Exit status: 0 measured, 1 a process failed or a reply timed out, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import queue
import signal
import statistics
import sys
import threading
import time
from collections.abc import Callable, Sequence

import zenoh

from fallin.agents.wire import Keys, Relative
from fallin.tools import bench
from fallin.tools.cli.errors import reported
from fallin.tools.cli.terminal import table
from fallin.tools.processes.supervisor import Child
from fallin.tools.zenoh.config import add_zenoh_arguments
from fallin.tools.zenoh.session import free_port, open_session
from fallin.tools.zenoh.signals import stop_on_signals
from fallin.world.monitor import nearest_rank

PING_KEY = Keys("bench").absolute(Relative.PING)
PONG_KEY = Keys("bench").absolute(Relative.PONG)
DEFAULT_SIZES = (200, 4096)
REPLY_TIMEOUT = 5.0  # seconds without an echo before the ping side gives up
READY_TIMEOUT = 20.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--role", choices=("all", "ping", "pong"), default="all", help="default: all (orchestrate)")
    parser.add_argument("--count", type=int, default=2000, help="timed round trips per row (default 2000)")
    parser.add_argument("--warmup", type=int, default=200, help="untimed round trips before each row (default 200)")
    parser.add_argument(
        "--sizes",
        default=",".join(map(str, DEFAULT_SIZES)),
        help="comma-separated payload sizes in bytes, each >= 8 (default 200,4096)",
    )
    parser.add_argument(
        "--express", choices=("both", "off", "on"), default="both", help="zenoh express flag per row (default both)"
    )
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    parser.add_argument("--json-lines", action="store_true", help=argparse.SUPPRESS)  # ping -> orchestrator
    add_zenoh_arguments(parser)


# --- statistics and the table --------------------------------------------------------------------------------


def summarize(rtts_ns: Sequence[int]) -> dict[str, float]:
    """min / median / p99 (nearest rank) / max / mean of round-trip times, in microseconds."""
    ordered = sorted(rtts_ns)
    n = len(ordered)
    if n == 0:
        raise ValueError("no round trips to summarize")
    return {
        "min_us": ordered[0] / 1e3,
        "median_us": statistics.median(ordered) / 1e3,
        "p99_us": nearest_rank(ordered, 0.99) / 1e3,
        "max_us": ordered[-1] / 1e3,
        "mean_us": sum(ordered) / n / 1e3,
    }


def format_table(rows: Sequence[dict]) -> str:
    headers = ("payload B", "express", "round trips", "min us", "median us", "p99 us", "max us")
    body = [
        (
            str(row["size"]),
            "yes" if row["express"] else "no",
            str(row["count"]),
            *(f"{row[key]:.0f}" for key in ("min_us", "median_us", "p99_us", "max_us")),
        )
        for row in rows
    ]
    return table(headers, body)


# --- the roles -----------------------------------------------------------------------------------------------


def _pong(args: argparse.Namespace) -> int:
    with stop_on_signals() as stop, open_session(args) as session:
        publishers = {
            express: session.declare_publisher(
                PONG_KEY, congestion_control=zenoh.CongestionControl.BLOCK, express=express
            )
            for express in (False, True)
        }

        def echo(sample: zenoh.Sample) -> None:
            # The ping side says which QoS it is measuring in the attachment; echo with the same.
            express = sample.attachment is not None and sample.attachment.to_bytes() == b"express"
            publishers[express].put(sample.payload, attachment=sample.attachment)

        # indirect=False: run the callback on zenoh's receiving thread instead of handing it to a Python thread.
        session.declare_subscriber(PING_KEY, zenoh.handlers.Callback(echo, indirect=False))
        print("ready", flush=True)
        stop.wait()
    return 0


def _wait_matching(publisher: zenoh.Publisher, stop: threading.Event, timeout: float) -> bool:
    matched = threading.Event()
    listener = publisher.declare_matching_listener(lambda status: status.matching and matched.set())
    try:
        if publisher.matching_status:
            return True
        deadline = time.monotonic() + timeout
        while not stop.is_set() and time.monotonic() < deadline:
            if matched.wait(0.1):
                return True
        return False
    finally:
        listener.undeclare()


def _ping(args: argparse.Namespace, sizes: Sequence[int], expresses: Sequence[bool]) -> int:
    replies: queue.SimpleQueue[tuple[int, int]] = queue.SimpleQueue()  # (seq, perf_counter_ns at arrival)

    def on_reply(sample: zenoh.Sample) -> None:
        replies.put((int.from_bytes(sample.payload.to_bytes()[:8], "big"), time.perf_counter_ns()))

    rows = []
    with stop_on_signals() as stop, open_session(args) as session:
        session.declare_subscriber(PONG_KEY, zenoh.handlers.Callback(on_reply, indirect=False))
        publishers = {
            express: session.declare_publisher(
                PING_KEY, congestion_control=zenoh.CongestionControl.BLOCK, express=express
            )
            for express in expresses
        }
        if not _wait_matching(next(iter(publishers.values())), stop, READY_TIMEOUT):
            print("bench ping: no pong subscriber showed up", file=sys.stderr)
            return 1
        seq = 0
        for size in sizes:
            for express in expresses:
                publisher = publishers[express]
                attachment = b"express" if express else b"batched"
                padding = b"\x5a" * (size - 8)
                rtts: list[int] = []
                for i in range(args.warmup + args.count):
                    if stop.is_set():
                        return 1
                    seq += 1
                    sent = time.perf_counter_ns()
                    publisher.put(seq.to_bytes(8, "big") + padding, attachment=attachment)
                    while True:  # skip any stale echo (there should be none)
                        try:
                            got, arrived = replies.get(timeout=REPLY_TIMEOUT)
                        except queue.Empty:
                            print(f"bench ping: no echo of #{seq} within {REPLY_TIMEOUT} s", file=sys.stderr)
                            return 1
                        if got == seq:
                            break
                    if i >= args.warmup:
                        rtts.append(arrived - sent)
                row = {"size": size, "express": express, "count": len(rtts), **summarize(rtts)}
                rows.append(row)
                if args.json_lines:
                    print("result " + json.dumps(row), flush=True)
    if not args.json_lines:
        print(format_table(rows))
    return 0


# --- the orchestrator: router + pong + ping, each a subprocess -----------------------------------------------


def _zenoh_version() -> str:
    try:
        return importlib.metadata.version("eclipse-zenoh")
    except importlib.metadata.PackageNotFoundError:
        return "?"


def _orchestrate(args: argparse.Namespace) -> int:
    """Router, pong, ping: each a subprocess in its own process group. SIGINT/SIGTERM here is forwarded to them
    (and ends the run), so an interrupted benchmark leaves nothing behind either."""
    with stop_on_signals() as stop:
        started: list[tuple[str, Child]] = []
        lock = threading.Lock()

        def forward() -> None:  # on a signal (or at the end), SIGINT every child still running
            stop.wait()
            with lock:
                for _, proc in started:
                    proc.send(signal.SIGINT)

        def start(name: str, argv: list[str]) -> Child:
            with lock:
                if stop.is_set():
                    raise InterruptedError
                proc = Child(argv)
                started.append((name, proc))
                return proc

        forwarder = threading.Thread(target=forward, name="bench-forward-signals", daemon=True)
        forwarder.start()
        try:
            status = _measure(args, start)
        except InterruptedError:
            status = 1
        finally:
            interrupted = stop.is_set()
            with lock:
                started_now = list(started)
                started.clear()  # the forwarder, woken below, has nothing left to signal: _stop does it once
            stop.set()
            forwarder.join()
            started.extend(started_now)
            for name, proc in reversed(started):  # ping, pong, then the router
                code, _ = proc.stop()
                if code != 0 and not interrupted:
                    print(f"bench: {name} exited with status {code}", file=sys.stderr)
                    status = 1
        if interrupted:
            print("bench: interrupted", file=sys.stderr)
            return 1
        return status


def _measure(args: argparse.Namespace, start: Callable[[str, list[str]], Child]) -> int:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start("router", ["-m", "fallin.tools.cli.commands.router", "--listen", endpoint])
    if not router.ready(timeout=READY_TIMEOUT):
        print("bench: the router did not start", file=sys.stderr)
        return 1
    pong = start("pong", ["-m", "fallin.tools.bench.pingpong", "--role", "pong", "--connect", endpoint])
    if not pong.ready(timeout=READY_TIMEOUT):
        print("bench: the pong process did not start", file=sys.stderr)
        return 1
    passed = ["--count", str(args.count), "--warmup", str(args.warmup), "--sizes", args.sizes]
    passed += ["--express", args.express, "--json-lines"]
    ping = start("ping", ["-m", "fallin.tools.bench.pingpong", "--role", "ping", "--connect", endpoint, *passed])
    print(f"measuring: router pid {router.pid}, pong pid {pong.pid}, ping pid {ping.pid}", flush=True)
    first = ping.wait_for("^result ", timeout=READY_TIMEOUT + REPLY_TIMEOUT)
    # ping's own timeouts bound the wait for the rest
    results = [line for line in ping.rest(timeout=None) if line.startswith("result ")] if first else []
    ping_status = ping.wait()
    if ping_status != 0 or not results:
        print(f"bench: the ping process failed (status {ping_status})", file=sys.stderr)
        return 1
    rows = [json.loads(line.removeprefix("result ")) for line in results]
    if args.json:
        print(json.dumps({"zenoh": _zenoh_version(), "count": args.count, "warmup": args.warmup, "rows": rows}))
        return 0
    print(
        f"zenoh {_zenoh_version()}: round trip ping -> router -> pong -> router -> ping over 127.0.0.1, "
        f"{args.count} timed after {args.warmup} warm-up per row"
    )
    print(format_table(rows), flush=True)
    return 0


def run(args: argparse.Namespace) -> int:
    try:
        sizes = tuple(int(size) for size in args.sizes.split(",") if size.strip())
    except ValueError:
        sizes = ()
    if not sizes or min(sizes) < 8 or args.count < 1 or args.warmup < 0:
        print("bench: --sizes needs integers >= 8, --count >= 1, --warmup >= 0", file=sys.stderr)
        return 2
    expresses = {"both": (False, True), "off": (False,), "on": (True,)}[args.express]
    if args.role == "pong":
        return reported("bench", lambda: _pong(args))
    if args.role == "ping":
        return reported("bench", lambda: _ping(args, sizes, expresses))
    return _orchestrate(args)


def main(argv: list[str] | None = None) -> int:
    parser = bench.parser("pingpong", __doc__)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
