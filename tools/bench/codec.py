"""Wire codec benchmark: encode and decode of a lifelike 100-robot observation and world state.

    python -m fallin.tools.bench.codec [--robots 100] [--ticks 5] [--samples 200] [--json]
    python -m fallin.tools.bench.codec --old old_wire.py     # also time another codec module, e.g. wire v1's
                                                      # (git show 0733ba2:agents/wire.py > old_wire.py)

The messages come from a real `World` of the `random` scenario (lifelike profile) after a few ticks driven by
the controllers: the observation is the one with the most fiducials, with its laser scan. Each row gives the
median time of one operation (µs) for the standard library's json doing the same work (the baseline, measured
in the same run), for fallin.agents.wire, and their ratio; with --old, that codec's time and old/new.

Exit status: 0 measured, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
import sys
import time
from collections.abc import Callable
from types import ModuleType
from typing import Any

from fallin.agents import wire
from fallin.agents.controllers import paper as controller
from fallin.tools.cli.terminal import table
from fallin.world import scenario as scenarios
from fallin.world.world import World


def lifelike_messages(robots: int, ticks: int, seed: int = 1) -> dict[str, Any]:
    """An observation (the one with the most fiducials) and the world state of a lifelike random run."""
    scenario = scenarios.load("random", profile="lifelike", robots=robots, seed=seed)
    world = World(scenario)
    params = scenario.profile.controller
    memories = {spec.id: controller.initial_memory(spec.id, scenario.seed) for spec in scenario.robots}
    state = world.state()
    for _ in range(ticks):
        commands = {}
        for robot_id, obs in world.observe().items():
            commands[robot_id], memories[robot_id] = controller.step(obs, memories[robot_id], params)
        state = world.step(commands)
    observation = max(world.observe().values(), key=lambda o: (len(o.fiducials), o.robot))
    return {"obs": observation, "world_state": state}


def medians_us(operations: list[Callable[[], object]], samples: int, number: int = 20) -> list[float]:
    """The median over `samples` of the mean time of `number` calls of each operation, in µs. The operations
    take turns within each sample, so that a busy machine slows them alike."""
    times: list[list[float]] = [[] for _ in operations]
    for _ in range(samples):
        for operation, out in zip(operations, times, strict=True):
            start = time.perf_counter_ns()
            for _ in range(number):
                operation()
            out.append((time.perf_counter_ns() - start) / number / 1000.0)
    return [statistics.median(out) for out in times]


def load_codec(path: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_old_wire", path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load a module from {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is made
    spec.loader.exec_module(module)
    return module


def measure(messages: dict[str, Any], samples: int, old: ModuleType | None) -> list[dict[str, Any]]:
    rows = []
    for name, message in messages.items():
        payload = wire.encode(message)
        plain = json.loads(payload)
        old_message = old.decode(payload) if old is not None else None
        ops: dict[str, tuple[Callable[[], object], Callable[[], object], Callable[[], object] | None]] = {
            "encode": (
                lambda plain=plain: json.dumps(plain, separators=(",", ":"), ensure_ascii=False).encode(),
                lambda message=message: wire.encode(message),
                None if old is None else lambda m=old_message: old.encode(m),
            ),
            "decode": (
                lambda payload=payload: json.loads(payload),
                lambda payload=payload: wire.decode(payload),
                None if old is None else lambda payload=payload: old.decode(payload),
            ),
        }
        for op, (baseline, new, previous) in ops.items():
            row: dict[str, Any] = {"message": name, "op": op, "bytes": len(payload)}
            timed = medians_us([baseline, new] + ([previous] if previous is not None else []), samples)
            row["json_us"], row["wire_us"] = timed[0], timed[1]
            row["wire_vs_json"] = row["wire_us"] / row["json_us"]
            if previous is not None:
                row["old_us"] = timed[2]
                row["old_vs_wire"] = row["old_us"] / row["wire_us"]
            rows.append(row)
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    columns = [("message", "message", "{}"), ("op", "op", "{}"), ("bytes", "bytes", "{}")]
    columns += [("json_us", "stdlib json µs", "{:.1f}"), ("wire_us", "wire µs", "{:.1f}")]
    columns += [("wire_vs_json", "wire/json", "{:.2f}x")]
    if rows and "old_us" in rows[0]:
        columns += [("old_us", "old µs", "{:.1f}"), ("old_vs_wire", "old/wire", "{:.1f}x")]
    body = [[fmt.format(row[key]) for key, _, fmt in columns] for row in rows]
    return table([title for _, title, _ in columns], body)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m fallin.tools.bench.codec", description=(__doc__ or "").strip(),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    parser.add_argument("--robots", type=int, default=100, help="robots in the world (default 100)")
    parser.add_argument("--ticks", type=int, default=5, help="ticks before the messages are taken (default 5)")
    parser.add_argument("--samples", type=int, default=200, help="timing samples per cell (default 200)")
    parser.add_argument("--old", metavar="MODULE.py", help="also time this codec module (encode, decode)")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args(argv)
    if not 2 <= args.robots <= wire.MAX_ROBOTS or args.ticks < 0 or args.samples < 1:
        print("bench codec: --robots must be in 2..1024, --ticks >= 0, --samples >= 1", file=sys.stderr)
        return 2
    try:
        old = load_codec(args.old) if args.old else None
    except (OSError, ImportError, SyntaxError) as exc:
        print(f"bench codec: --old {args.old}: {exc}", file=sys.stderr)
        return 2
    rows = measure(lifelike_messages(args.robots, args.ticks), args.samples, old)
    print(json.dumps(rows) if args.json else format_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
