"""Does pymunk 7's `pymunk.batch` beat one Python call per body? Measured on a World-like space of n bodies.

    python -m fallin.tools.bench.pymunk_batch [--n 1000] [--repeat 20] [--json]

Rows (each against its per-body baseline, measured in the same run):
- read poses: positions and angles of every body (the world's sensor input): a list comprehension over the
  bodies against `get_space_bodies` into a reused Buffer, viewed as a numpy array;
- read truth: positions, angles, velocities and angular velocities (the world's ground truth);
- write velocities: every body's velocity and angular velocity (the world's start-of-tick drive);
- physics tick: 10 sub-steps of `space.step` with a Python velocity callback on every body (how World drove
  them before) against the same sub-steps with no callbacks and velocities written in bulk before each
  sub-step (how World now drives the bodies that touch nobody: world/world.py's docstring; a whole World.step
  with both drives is tools/bench/world_step.py).

Bodies are Pioneer-sized boxes 1 m apart on a line, in contact with nobody, as the random scenario starts.
Exit status: 0 measured, 2 bad arguments.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pymunk
import pymunk.batch as batch

from fallin.tools import bench

Fields = batch.BodyFields


def build(n: int, callbacks: bool) -> tuple[pymunk.Space, list[pymunk.Body]]:
    space = pymunk.Space()
    space.iterations = 10
    bodies = []
    speed = [0.3] * n
    for k in range(n):
        body = pymunk.Body(9.0, pymunk.moment_for_box(9.0, (0.44, 0.38)))
        body.position = (float(k), 0.01)
        body.angle = math.pi / 2
        if callbacks:

            def drive(body: pymunk.Body, gravity: object, damping: float, dt: float, k: int = k) -> None:
                cos, sin = math.cos(body.angle), math.sin(body.angle)
                body.velocity = (speed[k] * cos, speed[k] * sin)
                body.angular_velocity = 0.1

            body.velocity_func = drive
        space.add(body, pymunk.Poly.create_box(body, (0.44, 0.38), radius=0.005))
        bodies.append(body)
    return space, bodies


def best_of(call: Callable[[], Any], repeat: int) -> float:
    """The best of `repeat` timed calls (s), after one untimed warm-up."""
    call()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return min(times)


def measure(n: int, repeat: int) -> list[dict[str, Any]]:
    space, bodies = build(n, callbacks=False)
    buffer = batch.Buffer()

    def bulk(fields: Fields) -> np.ndarray:
        buffer.clear()
        batch.get_space_bodies(space, fields, buffer)
        return np.frombuffer(buffer.float_buf(), dtype=np.float64).reshape(n, -1)

    def poses_each() -> None:
        np.array([tuple(b.position) for b in bodies]), np.array([b.angle for b in bodies])

    def truth_each() -> None:
        [(b.position, b.angle, b.velocity, b.angular_velocity) for b in bodies]

    truth_fields = Fields.POSITION | Fields.ANGLE | Fields.VELOCITY | Fields.ANGULAR_VELOCITY
    write_fields = Fields.VELOCITY | Fields.ANGULAR_VELOCITY
    layout = batch.get_body_layout(write_fields)
    records = np.zeros((n, layout.float_stride))
    records[:, layout[Fields.VELOCITY][0]] = 0.3
    updates = batch.Buffer()

    def write_each() -> None:
        for b in bodies:
            b.velocity = (0.3, 0.0)
            b.angular_velocity = 0.0

    def write_bulk() -> None:
        updates.set_float_buf(records)
        batch.set_space_bodies(space, write_fields, updates)

    driven, _ = build(n, callbacks=True)

    def tick_callbacks() -> None:
        for _ in range(10):
            driven.step(0.01)

    def tick_bulk() -> None:
        for _ in range(10):
            write_bulk()
            space.step(0.01)

    rows = []
    for name, each, bulk_call in (
        ("read poses", poses_each, lambda: bulk(Fields.POSITION | Fields.ANGLE)),
        ("read truth", truth_each, lambda: bulk(truth_fields)),
        ("write velocities", write_each, write_bulk),
        ("physics tick (10 sub-steps)", tick_callbacks, tick_bulk),
    ):
        per_body, batched = best_of(each, repeat), best_of(bulk_call, repeat)
        row = {"what": name, "per_body_ms": per_body * 1e3, "batch_ms": batched * 1e3, "speedup": per_body / batched}
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = bench.parser("pymunk_batch", __doc__)
    parser.add_argument("--n", type=int, default=1000, help="bodies (default 1000)")
    parser.add_argument("--repeat", type=int, default=20, help="timed calls per row (default 20)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.n < 1 or args.repeat < 1:
        print("bench: --n and --repeat must be >= 1", file=sys.stderr)
        return 2
    rows = measure(args.n, args.repeat)
    if args.json:
        print(json.dumps({"n": args.n, "pymunk": pymunk.version, "cpus": os.cpu_count(), "rows": rows}, indent=2))
        return 0
    print(f"pymunk {pymunk.version}, n = {args.n} bodies, one process ({os.cpu_count()} CPUs)")
    print(f"{'what':<30} {'per body ms':>11} {'batch ms':>9} {'speed-up':>8}")
    for r in rows:
        print(f"{r['what']:<30} {r['per_body_ms']:>11.3f} {r['batch_ms']:>9.3f} {r['speedup']:>7.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
