"""Lockstep benchmark: how fast a distributed run ticks, next to the same run in one process, and how long a
robot takes to answer, next to a raw zenoh ping-pong over the same path.

    python -m fallin.tools.bench.lockstep [--robots 4,16,64] [--ticks 200]

For each n it runs `fallin run --clock lockstep` (router, world and n robot processes on 127.0.0.1; lifelike
profile, random scenario) for --ticks ticks and reads the world's summary and its --stats file: ticks per wall
second of the world's loop, and the observation-to-command round trip the world measures (from the put of a
robot's observation to the arrival of that robot's command, for every robot and tick). Beside it: the same
scenario simulated in this process (`fallin.tools.cli.commands.sim.simulate`, the loop of `fallin sim`), and a raw zenoh
ping-pong (`fallin.tools.bench.pingpong`: ping -> router -> pong -> router -> ping, the path of an observation and its
command) with a payload the size of one observation. Both runs of a row do exactly the same ticks (lockstep is
deterministic), unless the robots converge first.

Exit status: 0 measured, 1 a run failed, 2 bad arguments. Ctrl-C stops the current run cleanly.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from collections.abc import Sequence

from fallin.agents.wire import encode
from fallin.tools import bench
from fallin.tools.cli.terminal import table
from fallin.tools.experiments.inprocess import simulate
from fallin.tools.processes.supervisor import Child
from fallin.tools.zenoh.signals import stop_on_signals
from fallin.world import scenario as scenarios
from fallin.world.monitor import Percentiles, RunSummary
from fallin.world.world import World

DEFAULT_ROBOTS = (4, 16, 64)
RUN_TIMEOUT = 900.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robots", default=",".join(map(str, DEFAULT_ROBOTS)), help="comma-separated n (4,16,64)")
    parser.add_argument("--ticks", type=int, default=200, help="ticks per run (default 200)")
    parser.add_argument("--seed", type=int, default=2, help="seed of the random scenario (default 2)")
    parser.add_argument("--profile", choices=sorted(scenarios.PROFILES), default="lifelike")
    parser.add_argument("--pings", type=int, default=2000, help="timed ping-pong round trips (default 2000)")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")


def _child(argv: list[str], stop: threading.Event) -> tuple[int, str, str]:
    """Run `python -m <argv>` to the end (SIGINT it when `stop` is set); its exit status, stdout and stderr."""
    proc = Child(["-m", *argv], stderr="pipe")  # a group of its own: our Ctrl-C is forwarded in order
    status = proc.finish(RUN_TIMEOUT, stop, grace=30)
    return status, "\n".join(proc.out), "\n".join(proc.err)


def _failed(what: str, status: int, err: str) -> None:
    tail = "\n".join(err.splitlines()[-15:])
    print(f"bench: {what} failed (status {status}):\n{tail}", file=sys.stderr)


def _pingpong(sizes: Sequence[int], count: int, stop: threading.Event) -> dict[int, dict[str, float]]:
    """size -> {median_us, p99_us} of a raw zenoh ping-pong (express off, as the world and robots publish)."""
    argv = ["fallin.tools.bench.pingpong", "--count", str(count), "--warmup", "200", "--express", "off", "--json"]
    status, out, err = _child([*argv, "--sizes", ",".join(map(str, sizes))], stop)
    rows = {}
    if status != 0 and not stop.is_set():
        _failed("the ping-pong", status, err)
    if status == 0:
        document = next(line for line in reversed(out.splitlines()) if line.startswith("{"))
        for row in json.loads(document)["rows"]:
            rows[row["size"]] = {"median_us": row["median_us"], "p99_us": row["p99_us"]}
    return rows


def measure(n: int, args: argparse.Namespace, stop: threading.Event) -> dict | None:
    tick = scenarios.load("random", profile=args.profile, robots=n, seed=args.seed).profile.world.tick
    max_time = args.ticks * tick
    scenario = scenarios.load("random", profile=args.profile, robots=n, seed=args.seed, max_time=max_time)
    obs_bytes = max(len(encode(obs)) for obs in World(scenario).observe().values())

    started = time.perf_counter()
    local = simulate(scenario)
    sim_rate = local.ticks / (time.perf_counter() - started)

    with tempfile.TemporaryDirectory(prefix="fallin-bench-") as tmp:
        stats_path = os.path.join(tmp, "stats.json")
        argv = ["fallin.tools.cli", "run", "--scenario", "random", "--robots", str(n), "--seed", str(args.seed)]
        argv += ["--profile", args.profile, "--max-time", repr(max_time), "--clock", "lockstep", "--json"]
        argv += ["--start-timeout", "300", "--stats", stats_path]
        status, out, err = _child(argv, stop)
        if stop.is_set():
            return None
        try:
            line = next(line for line in reversed(out.splitlines()) if line.startswith("{"))
            report = RunSummary.from_dict(json.loads(line))
            served = report.served
            if served is None:
                raise ValueError("the summary of a run has its server's part")
            with open(stats_path, encoding="utf-8") as stream:
                samples = json.load(stream)["obs_to_cmd_us"]
        except (StopIteration, OSError, ValueError, KeyError):
            _failed(f"the run of {n} robots", status, err)
            return None
    rtt = Percentiles.of(samples)
    return {
        "n": n,
        "ticks": report.ticks,
        "same_ticks": report.ticks == local.ticks,
        "distributed_rate": served.timing.ticks_per_second,
        "sim_rate": sim_rate,
        "rtt_median_us": rtt.median_us,
        "rtt_p99_us": rtt.p99_us,
        "obs_bytes": obs_bytes,
        "late": sum(served.late_commands.values()) + sum(served.missed_ticks.values()),
    }


def format_table(rows: Sequence[dict], pings: dict[int, dict[str, float]]) -> str:
    headers = (
        "n",
        "ticks",
        "run ticks/s",
        "sim ticks/s",
        "sim/run",
        "obs->cmd med us",
        "p99 us",
        "obs B",
        "ping-pong med us",
        "p99 us",
    )
    body = []
    for row in rows:
        ping = pings.get(row["obs_bytes"], {})
        body.append(
            (
                str(row["n"]),
                f"{row['ticks']}{'' if row['same_ticks'] else '*'}",
                f"{row['distributed_rate']:.0f}",
                f"{row['sim_rate']:.0f}",
                f"{row['sim_rate'] / row['distributed_rate']:.1f}x",
                f"{row['rtt_median_us']:.0f}",
                f"{row['rtt_p99_us']:.0f}",
                str(row["obs_bytes"]),
                f"{ping['median_us']:.0f}" if ping else "-",
                f"{ping['p99_us']:.0f}" if ping else "-",
            )
        )
    return table(headers, body)


def run(args: argparse.Namespace) -> int:
    try:
        counts = [int(item) for item in args.robots.split(",") if item.strip()]
    except ValueError:
        counts = []
    if not counts or min(counts) < 1 or args.ticks < 1 or args.pings < 1:
        print("bench: --robots needs integers >= 1, --ticks and --pings >= 1", file=sys.stderr)
        return 2
    rows = []
    with stop_on_signals() as stop:
        for n in counts:
            print(f"bench: {n} robots, {args.ticks} ticks ...", file=sys.stderr, flush=True)
            row = measure(n, args, stop)
            if stop.is_set():
                print("bench: interrupted", file=sys.stderr)
                return 1
            if row is None:
                return 1
            rows.append(row)
        print("bench: raw zenoh ping-pong ...", file=sys.stderr, flush=True)
        pings = _pingpong(sorted({row["obs_bytes"] for row in rows}), args.pings, stop)
        if stop.is_set():
            return 1
    if args.json:
        print(json.dumps({"profile": args.profile, "seed": args.seed, "rows": rows, "pingpong": pings}))
        return 0
    print(
        f"lockstep over zenoh on 127.0.0.1 ({os.cpu_count()} CPUs), {args.profile} profile, random scenario, "
        f"seed {args.seed}: world + router + n robot processes vs. `fallin sim` in one process"
    )
    print(format_table(rows, pings))
    print("obs->cmd: measured in the world, put of a robot's observation to arrival of its command (all robots, ticks)")
    print(
        "ping-pong: fallin.tools.bench.pingpong, express off, payload = one observation; ping -> router -> pong -> back"
    )
    if not all(row["same_ticks"] for row in rows):
        print("* the in-process run converged at another tick (it should not: lockstep is deterministic)")
    if any(row["late"] for row in rows):
        print("note: some commands missed their tick: " + ", ".join(f"n={r['n']}: {r['late']}" for r in rows))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = bench.parser("lockstep", __doc__)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
