"""The world server's publish path: what putting n observations a tick costs, three ways, through a real router.

    python -m fallin.tools.bench.publish [--robots 1000] [--ticks 20] [--json]

One process puts, a second subscribes and counts, through a `fallin router` on a free port of 127.0.0.1. The
payload is one real lifelike observation of an n-robot world (encoded once). Each tick:

- `publisher per robot`: n declared publishers (one key each), one put each, as `world/server.py` does;
- `session.put`: the same n keys through `Session.put`, with no declared publisher;
- `one batch`: one publisher, one put of the n payloads joined: the floor that a batched wire message would
  give (it would be a wire change: not what the world sends).

Each way reports the median over ticks of the put loop's wall and CPU time, per tick and per message, and whether
the subscriber received every message (it must: congestion control is BLOCK, as in the world).

Exit status: 0 measured, 1 the subscriber missed messages or a process failed, 2 bad arguments.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import zenoh

from fallin.agents import wire
from fallin.tools import bench
from fallin.tools.processes.supervisor import Child
from fallin.tools.zenoh.session import free_port
from fallin.world import scenario as scenarios
from fallin.world.world import World

COUNTER = """
import signal, sys, zenoh
signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
config = zenoh.Config()
config.insert_json5("mode", '"client"')
config.insert_json5("connect/endpoints", '["%s"]')
config.insert_json5("scouting/multicast/enabled", "false")
session = zenoh.open(config)
got = [0]
def on(sample):
    if str(sample.key_expr).endswith("/mark"):
        print("count", got[0], flush=True)
    else:
        got[0] += 1
session.declare_subscriber("bench/publish/**", on)
print("ready", flush=True)
signal.sigwait({signal.SIGINT, signal.SIGTERM})
session.close()
"""


def _payload(n: int) -> bytes:
    scenario = scenarios.load("random", profile="lifelike", robots=n, seed=1)
    observations = World(scenario).observe()
    return wire.encode(observations[min(observations)])


def _session(endpoint: str) -> zenoh.Session:
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(config)


def _ways(session: zenoh.Session, n: int, payload: bytes) -> dict[str, Callable[[], int]]:
    block = zenoh.CongestionControl.BLOCK
    publishers = [session.declare_publisher(f"bench/publish/obs/{k}", congestion_control=block) for k in range(n)]
    keys = [f"bench/publish/obs/{k}" for k in range(n)]
    batch_publisher = session.declare_publisher("bench/publish/batch", congestion_control=block)
    batch = payload * n

    def per_robot() -> int:
        for publisher in publishers:
            publisher.put(payload)
        return n

    def session_put() -> int:
        for key in keys:
            session.put(key, payload, congestion_control=block)
        return n

    def one_batch() -> int:
        batch_publisher.put(batch)
        return 1

    return {"publisher per robot": per_robot, "session.put": session_put, "one batch": one_batch}


def _count(session: zenoh.Session, counter: Child) -> int:
    session.put("bench/publish/mark", b"")
    line = counter.wait_for(r"^count ", timeout=60)
    if line is None:
        raise RuntimeError("the subscriber did not report")
    return int(line.string.split()[1])


def measure(endpoint: str, counter: Child, n: int, ticks: int) -> list[dict[str, Any]]:
    payload = _payload(n)
    session = _session(endpoint)
    try:
        rows, seen = [], _count(session, counter)
        for name, put_all in _ways(session, n, payload).items():
            walls, cpus, sent = [], [], 0
            for _ in range(ticks):
                wall, cpu = time.perf_counter(), time.process_time()
                sent += put_all()
                walls.append(time.perf_counter() - wall)
                cpus.append(time.process_time() - cpu)
            total = _count(session, counter)
            messages = sent // ticks
            wall, cpu = statistics.median(walls), statistics.median(cpus)
            rows.append(
                {
                    "way": name,
                    "n": n,
                    "payload_bytes": len(payload),
                    "messages_per_tick": messages,
                    "tick_ms": wall * 1e3,
                    "cpu_ms": cpu * 1e3,
                    "per_observation_us": wall / n * 1e6,
                    "received_all": total - seen == sent,
                }
            )
            seen = total
        return rows
    finally:
        session.close()


def main(argv: list[str] | None = None) -> int:
    parser = bench.parser("publish", __doc__)
    parser.add_argument("--robots", type=int, default=1000)
    parser.add_argument("--ticks", type=int, default=20)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if not 1 <= args.robots <= wire.MAX_ROBOTS or args.ticks < 1:
        print(f"bench: --robots must be in 1..{wire.MAX_ROBOTS}, --ticks >= 1", file=sys.stderr)
        return 2
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = Child(["-m", "fallin.tools.cli", "router", "--listen", endpoint], stderr="pipe")
    counter = None
    try:
        if router.wait_for(r"^ready\b", timeout=60) is None:
            print("bench: the router did not start", file=sys.stderr)
            return 1
        counter = Child(["-c", COUNTER % endpoint], stderr="pipe")
        if counter.wait_for(r"^ready", timeout=60) is None:
            print("bench: the subscriber did not start", file=sys.stderr)
            return 1
        rows = measure(endpoint, counter, args.robots, args.ticks)
    finally:
        for child in (counter, router):
            if child is not None:
                child.stop()
    if args.json:
        print(json.dumps({"rows": rows}, indent=2))
    else:
        print(f"putting {args.robots} observations a tick, median of {args.ticks} ticks (tools/bench/publish.py)")
        print(f"{'way':<20} {'msgs':>5} {'tick ms':>8} {'cpu ms':>7} {'µs/obs':>7} {'all in':>6}")
        for r in rows:
            print(
                f"{r['way']:<20} {r['messages_per_tick']:>5} {r['tick_ms']:>8.2f} {r['cpu_ms']:>7.2f} "
                f"{r['per_observation_us']:>7.2f} {r['received_all']!s:>6}"
            )
    return 0 if all(r["received_all"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
