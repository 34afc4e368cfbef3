"""The world's sensor phase, dense against indexed, in one process on one core.

    python -m fallin.tools.bench.sensors [--sizes 10,100,256,1000] [--layouts line,spread] [--repeat 5] [--json]

For each layout and n it times one tick's observations (fiducials with range, field of view, occlusion and noise,
and the laser, turned into Observation messages) from the lifelike profile (50 m fiducial range, 180-beam 8 m
laser): the dense n x n oracle (`fallin.world.sensors.DenseSensors`) on the layout's poses
beside `fallin.world.indexed_sensors.sense` on the same poses; the ratio is dense / indexed. Memory is the peak
that tracemalloc sees during one call. `same` checks that both give the same visible pairs and laser ranges.
`arrays ms` is the indexed phase without building the Observation messages (numpy arrays out): the messages
are the same objects on both sides, and at n = 1000 they cost more than the sensing.

Layouts: `line`, the random scenario's start (n robots on a 1 m grid in random order, all on one line: the most
occlusion); `spread`, the swarm as a lifelike run spreads it (x on the grid +- 0.2 m, y normal with 3 m standard
deviation, any heading; a 100-robot run measured 2-9 m).

`--noise` adds the noise alone: per reading, the keyed hash against numpy's Philox keyed per reading, beside the
dense phase's two n x n matrices of draws.

Exit status: 0 measured, 2 bad arguments.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import time
import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np

from fallin.tools import bench
from fallin.world import indexed_sensors, keyed_noise, spatial
from fallin.world import scenario as scenarios
from fallin.world.sensors import DenseSensors

DEFAULT_SIZES = (10, 100, 256, 1000)
DEFAULT_LAYOUTS = ("line", "spread")


def layout(kind: str, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Poses (positions (n, 2), headings (n,)) of one of the benchmark's layouts."""
    rng = np.random.default_rng(seed)
    x = rng.permutation(n).astype(np.float64)
    if kind == "line":
        return np.c_[x, np.full(n, 0.01)], np.full(n, math.pi / 2)
    if kind == "spread":
        return np.c_[x + rng.normal(0, 0.2, n), rng.normal(0, 3.0, n)], rng.uniform(-math.pi, math.pi, n)
    raise ValueError(f"unknown layout {kind!r}: choose from {', '.join(DEFAULT_LAYOUTS)}")


def timed(calls: list[Callable[[], Any]], repeat: int) -> list[tuple[float, float, Any]]:
    """For each call, (best, median) seconds over `repeat` calls after one untimed warm-up, and its last result.
    The calls take turns, so that a machine shared with other work slows all of them alike."""
    results = [call() for call in calls]
    times: list[list[float]] = [[] for _ in calls]
    for _ in range(repeat):
        for k, call in enumerate(calls):
            start = time.perf_counter()
            results[k] = call()
            times[k].append(time.perf_counter() - start)
    return [(min(t), statistics.median(t), result) for t, result in zip(times, results, strict=True)]


def peak_bytes(call: Callable[[], Any]) -> int:
    tracemalloc.start()
    try:
        call()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def same_readings(dense: dict, indexed: dict) -> bool:
    for rid, a in dense.items():
        b = indexed[rid]
        if [f.id for f in a.fiducials] != [f.id for f in b.fiducials]:
            return False
        if not np.allclose(a.laser.ranges, b.laser.ranges, rtol=0, atol=1e-9):
            return False
    return True


def measure_sensors(kind: str, n: int, repeat: int) -> dict[str, Any]:
    pos, head = layout(kind, n, seed=n)
    scenario = scenarios.load("random", robots=n, seed=1)
    sensors, body = scenario.profile.sensors, scenario.profile.body
    ids = tuple(sorted(spec.id for spec in scenario.robots))
    oracle = DenseSensors(sensors, body, ids, scenario.seed)

    def dense() -> dict:
        return oracle.observe(pos, head, 0, 0.0).observations

    def arrays() -> None:
        near = spatial.pairs_within(pos, sensors.fiducial_range)  # as sense() shares it
        indexed_sensors.fiducials(pos, head, ids, 0, scenario.seed, sensors, body, near)
        indexed_sensors.laser(pos, head, sensors, body, near)
        indexed_sensors.closest_distance(pos, near)  # the dense phase updates closest_approach

    def indexed() -> dict:
        return indexed_sensors.sense(pos, head, ids, 0, 0.0, scenario.seed, sensors, body).observations

    (dense_best, dense_median, dense_obs), (arrays_best, _, _), (index_best, index_median, index_obs) = timed(
        [dense, arrays, indexed], repeat
    )
    return {
        "layout": kind,
        "n": n,
        "readings": sum(len(o.fiducials) for o in index_obs.values()),
        "dense_ms": dense_best * 1e3,
        "dense_median_ms": dense_median * 1e3,
        "indexed_arrays_ms": arrays_best * 1e3,
        "indexed_ms": index_best * 1e3,
        "indexed_median_ms": index_median * 1e3,
        "speedup": dense_best / index_best,
        "dense_peak_mb": peak_bytes(dense) / 1e6,
        "indexed_peak_mb": peak_bytes(indexed) / 1e6,
        "same": same_readings(dense_obs, index_obs),
    }


def measure_noise(readings: int, n_dense: int, repeat: int) -> list[dict[str, Any]]:
    """Cost per reading of each way of drawing the range and bearing noise of `readings` readings."""
    rng = np.random.default_rng(0)
    viewer = rng.integers(1, n_dense + 1, readings)
    target = rng.integers(1, n_dense + 1, readings)

    def keyed() -> None:
        for stream in (keyed_noise.RANGE_STREAM, keyed_noise.BEARING_STREAM):
            keyed_noise.uniform_noise(1, 12, viewer, target, stream, 0.015)

    philox_count = min(readings, 5000)  # one generator per reading: slow, so time fewer and scale

    def philox() -> None:
        for v, t in zip(viewer[:philox_count].tolist(), target[:philox_count].tolist(), strict=True):
            np.random.Generator(np.random.Philox(key=[1 << 32 | 12, v << 32 | t])).uniform(-0.015, 0.015, 2)

    generator = np.random.default_rng(np.random.SeedSequence([1, 0x5E_4503]))  # as World seeds its stream

    def dense() -> None:
        generator.uniform(-0.015, 0.015, size=(n_dense, n_dense))
        generator.uniform(-0.015, 0.015, size=(n_dense, n_dense))

    methods = (
        (f"dense: two {n_dense} x {n_dense} matrices", dense, readings),
        ("keyed hash (SplitMix64), vectorised", keyed, readings),
        ("numpy Philox keyed per reading", philox, philox_count),
    )
    best = [row[0] for row in timed([call for _, call, _ in methods], repeat)]
    rows = [
        {"method": name, "us_per_tick": seconds * 1e6 * readings / count, "readings": readings}
        for (name, _, count), seconds in zip(methods, best, strict=True)
    ]
    for row in rows:
        row["ratio"] = row["us_per_tick"] / rows[0]["us_per_tick"]
    return rows


def format_tables(rows: list[dict[str, Any]], noise: list[dict[str, Any]]) -> str:
    lines = [
        f"{'layout':<7} {'n':>5} {'readings':>8} {'dense ms':>9} {'arrays ms':>9} {'indexed ms':>10} {'speed-up':>8} "
        f"{'dense MB':>8} {'indexed MB':>10} {'same':>5}"
    ]
    for r in rows:
        lines.append(
            f"{r['layout']:<7} {r['n']:>5} {r['readings']:>8} {r['dense_ms']:>9.2f} {r['indexed_arrays_ms']:>9.2f} "
            f"{r['indexed_ms']:>10.2f} "
            f"{r['speedup']:>7.1f}x {r['dense_peak_mb']:>8.1f} {r['indexed_peak_mb']:>10.1f} {r['same']!s:>5}"
        )
    if noise:
        lines += ["", f"noise for {noise[0]['readings']} readings (range + bearing), against the dense draws"]
        lines.append(f"{'method':<40} {'us':>10} {'ratio':>7}")
        lines += [f"{r['method']:<40} {r['us_per_tick']:>10.0f} {r['ratio']:>6.2f}x" for r in noise]
    return "\n".join(lines)


def sizes_and_layouts(args: Any) -> tuple[list[int], list[str]]:
    """`--sizes` and `--layouts` of a sensor benchmark, checked with its `--repeat`; ValueError saying what is wrong."""
    sizes, kinds = parse_list(args.sizes, int), parse_list(args.layouts, str)
    for kind in kinds:
        layout(kind, 1, 0)
    if args.repeat < 1 or not sizes or min(sizes) < 1:
        raise ValueError("--repeat and every size must be >= 1")
    return sizes, kinds


def parse_list(text: str, cast: Callable[[str], Any]) -> list[Any]:
    return [cast(part) for part in text.split(",") if part.strip()]


def main(argv: list[str] | None = None) -> int:
    parser = bench.parser("sensors", __doc__)
    parser.add_argument("--sizes", default=",".join(map(str, DEFAULT_SIZES)), help="robot counts (default %(default)s)")
    parser.add_argument("--layouts", default=",".join(DEFAULT_LAYOUTS), help="line, spread (default %(default)s)")
    parser.add_argument("--repeat", type=int, default=5, help="timed calls per row; the best is shown (default 5)")
    parser.add_argument("--noise", action="store_true", help="also time the noise draws alone")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args(argv)
    try:
        sizes, kinds = sizes_and_layouts(args)
    except ValueError as exc:
        print(f"bench: {exc}", file=sys.stderr)
        return 2
    rows = []
    for kind in kinds:
        for n in sizes:
            print(f"bench: {kind} n={n} ...", file=sys.stderr, flush=True)
            rows.append(measure_sensors(kind, n, args.repeat))
    noise = []
    if args.noise:
        readings = max((r["readings"] for r in rows), default=40_000) or 1
        noise = measure_noise(readings, max(sizes), args.repeat)
    if args.json:
        print(json.dumps({"cpus": os.cpu_count(), "sensors": rows, "noise": noise}, indent=2))
    else:
        print(f"sensor phase per tick, lifelike profile, one process ({os.cpu_count()} CPUs); best of {args.repeat}")
        print(format_tables(rows, noise))
    return 0


if __name__ == "__main__":
    sys.exit(main())
