"""The helper processes of `fallin bench` (tools/bench/suite.py), each a role of

    python -m fallin.tools.bench.probes ROLE [options]

* `loop --robots N --ticks T`: the in-process loop (world + every controller, lifelike, `random`) for T ticks;
  prints one JSON line: sim seconds per wall second, the tick's split (world step, controllers) and peak RSS.
  A process of its own per n, so that its peak RSS is that n's alone.
* `subscriber --run R`: a bare zenoh subscriber on everything of run R that only counts; prints `ready`, then
  `received {json}` once the run's "finished" event came. The baseline of the recorder.
* `loadgen --run R --robots N`: ONE zenoh session that holds the liveliness token of every robot id 1..N and
  answers each observation with a stop command of the same tick, so that a lockstep world of N robots ticks
  without N robot processes. Benchmark only: it is no robot.

Exit status: 0 done, 1 a failure, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import threading
import time

import msgspec
import zenoh

from fallin.agents import wire
from fallin.agents.controllers import paper as controller
from fallin.agents.wire import Command, Keys
from fallin.tools import bench
from fallin.tools.cli.errors import reported
from fallin.tools.processes.supervisor import fewer_gc_pauses
from fallin.tools.zenoh.config import add_zenoh_arguments
from fallin.tools.zenoh.session import open_session
from fallin.tools.zenoh.signals import stop_on_signals
from fallin.world import scenario as scenarios
from fallin.world.world import World


def loop(robots: int, ticks: int, seed: int) -> dict[str, float]:
    """Time `ticks` ticks of the in-process loop (as fallin.tools.experiments.inprocess.simulate runs it, without the
    monitor)."""
    scenario = scenarios.load("random", profile="lifelike", robots=robots, seed=seed)
    world = World(scenario)
    params = scenario.profile.controller
    memories = {spec.id: controller.initial_memory(spec.id, scenario.seed) for spec in scenario.robots}
    world_s = controllers_s = 0.0
    with fewer_gc_pauses():  # as simulate runs
        for _ in range(ticks):
            started = time.perf_counter()
            commands = {}
            for robot_id, obs in world.observe().items():
                commands[robot_id], memories[robot_id] = controller.step(obs, memories[robot_id], params)
            stepped = time.perf_counter()
            world.step(commands)
            world_s += time.perf_counter() - stepped
            controllers_s += stepped - started
    wall = world_s + controllers_s
    return {
        "n": robots,
        "ticks": ticks,
        "sim_s": ticks * scenario.profile.world.tick,
        "wall_s": wall,
        "rtf": ticks * scenario.profile.world.tick / wall,
        "ticks_per_s": ticks / wall,
        "world_ms": world_s / ticks * 1e3,
        "controllers_ms": controllers_s / ticks * 1e3,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,  # Linux: KiB
    }


def subscriber(args: argparse.Namespace) -> int:
    keys = Keys(args.run)
    counts = {"messages": 0, "bytes": 0, "first_ns": 0, "last_ns": 0}
    finished = threading.Event()
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        if str(sample.key_expr) == keys.world_events:
            finished.set()  # the publisher's last message, not part of its counted stream
            return
        now = time.monotonic_ns()
        with lock:
            counts["first_ns"] = counts["first_ns"] or now
            counts["last_ns"] = now
            counts["messages"] += 1
            counts["bytes"] += len(sample.payload)

    with stop_on_signals() as stop, open_session(args) as session:
        session.declare_subscriber(keys.all, on_sample)
        print("ready", flush=True)
        while not finished.wait(0.1):
            if stop.is_set():
                return 1
        with lock:
            print("received " + json.dumps(counts), flush=True)
        stop.wait()
    return 0


class _Header(msgspec.Struct):
    """The two fields of an observation the load generator needs (msgspec skips the rest unread)."""

    robot: int
    tick: int


def loadgen(args: argparse.Namespace) -> int:
    keys = Keys(args.run)
    ids = range(1, args.robots + 1)
    decoder = msgspec.json.Decoder(_Header)
    answered = [0]
    with stop_on_signals() as stop, open_session(args) as zsession:
        block = zenoh.CongestionControl.BLOCK
        publishers = {rid: zsession.declare_publisher(keys.cmd(rid), congestion_control=block) for rid in ids}

        def on_obs(sample: zenoh.Sample) -> None:
            header = decoder.decode(sample.payload.to_bytes())
            publisher = publishers.get(header.robot)
            if publisher is not None:
                publisher.put(wire.encode(Command(header.robot, header.tick)))
                answered[0] += 1

        # subscribe before the tokens, as a robot does: the first observation comes as soon as the last token
        zsession.declare_subscriber(keys.obs_any, on_obs)
        tokens = [zsession.liveliness().declare_token(keys.alive_robot(rid)) for rid in ids]
        print(f"ready {len(tokens)} tokens", flush=True)
        stop.wait()
        print(f"answered {answered[0]}", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = bench.parser("probes", __doc__)
    parser.add_argument("role", choices=("loop", "subscriber", "loadgen"))
    parser.add_argument("--robots", type=int, default=10)
    parser.add_argument("--ticks", type=int, default=20)
    parser.add_argument("--seed", type=int, default=2)
    parser.add_argument("--run", default="bench")
    add_zenoh_arguments(parser)
    args = parser.parse_args(argv)
    if not 1 <= args.robots <= wire.MAX_ROBOTS or args.ticks < 1:
        print(f"probes: --robots must be in 1..{wire.MAX_ROBOTS}, --ticks >= 1", file=sys.stderr)
        return 2
    if args.role == "loop":
        print(json.dumps(loop(args.robots, args.ticks, args.seed)), flush=True)
        return 0
    return reported("probes", lambda: {"subscriber": subscriber, "loadgen": loadgen}[args.role](args))


if __name__ == "__main__":
    sys.exit(main())
