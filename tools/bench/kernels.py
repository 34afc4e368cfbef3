"""Each compiled kernel of the world (fallin.world.kernels) beside the numpy code it replaces, on the same poses.

    python -m fallin.tools.bench.kernels [--sizes 100,1000] [--layouts line,spread] [--repeat 5] [--json]

For each layout and n (fallin.tools.bench.sensors' layouts, the lifelike profile's 50 m fiducial range and 180-beam 8 m
laser) it times, taking turns so that a busy machine slows both alike:

- `range query`: `spatial.pairs_within` against `spatial.pairs_within_numpy` (the pairs within 50 m);
- `occlusion`: `occlusion.occluded` against `occlusion.occluded_numpy` on every pair within 50 m;
- `laser`: `spatial.laser_ranges` against `spatial.laser_ranges_numpy`, given the pairs.

`same` says whether the two gave the same result (pairs with their floats, visibility, ranges bit for bit).
Medians of `--repeat` calls after one warm-up call each; `compile s` is the first call of the kernels in this
process (compiling them, or loading numba's on-disk cache when it is warm).

Exit status: 0 measured, 2 bad arguments.
"""

from __future__ import annotations

import json
import math
import sys
import time
from typing import Any

import numpy as np

from fallin.tools import bench
from fallin.tools.bench.sensors import layout, sizes_and_layouts, timed
from fallin.world import kernels, occlusion, spatial
from fallin.world import scenario as scenarios


def _pair_set(p: spatial.Pairs) -> set[tuple[Any, ...]]:
    return set(zip(*(a.tolist() for a in (p.viewer, p.target, p.dx, p.dy, p.dist)), strict=True))


def measure(kind: str, n: int, repeat: int) -> list[dict[str, Any]]:
    """One row per kernel: median ms of the kernel and of its numpy oracle, and whether they agree."""
    pos, head = layout(kind, n, seed=n)
    profile = scenarios.load("random", robots=max(n, 2), seed=1).profile
    sensors, body = profile.sensors, profile.body
    reach = math.hypot(body.length, body.width) / 2
    near = spatial.pairs_within(pos, sensors.fiducial_range)
    which = np.arange(near.half)
    laser_args = (pos, head, sensors.laser_fov, sensors.laser_samples, sensors.laser_range, body.length, body.width)
    laser_near = spatial.within(near, sensors.laser_range + reach)
    cases = (
        (
            "range query",
            lambda: spatial.pairs_within(pos, sensors.fiducial_range),
            lambda: spatial.pairs_within_numpy(pos, sensors.fiducial_range),
            lambda a, b: _pair_set(a) == _pair_set(b),
        ),
        (
            "occlusion",
            lambda: occlusion.occluded(pos, head, near, which, body.length, body.width),
            lambda: occlusion.occluded_numpy(pos, head, near, which, body.length, body.width),
            lambda a, b: a.tolist() == b.tolist(),
        ),
        (
            "laser",
            lambda: spatial.laser_ranges(*laser_args, laser_near),
            lambda: spatial.laser_ranges_numpy(*laser_args, laser_near),
            lambda a, b: a.tolist() == b.tolist(),
        ),
    )
    rows = []
    for name, compiled, oracle, same in cases:
        (_, kernel_s, got), (_, numpy_s, want) = timed([compiled, oracle], repeat)
        rows.append(
            {
                "kernel": name,
                "layout": kind,
                "n": n,
                "kernel_ms": kernel_s * 1e3,
                "numpy_ms": numpy_s * 1e3,
                "speedup": numpy_s / kernel_s,
                "same": bool(same(got, want)),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = bench.parser("kernels", __doc__)
    parser.add_argument("--sizes", default="100,1000", help="robot counts (default %(default)s)")
    parser.add_argument("--layouts", default="line,spread", help="line, spread (default %(default)s)")
    parser.add_argument("--repeat", type=int, default=5, help="timed calls per row (default 5)")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args(argv)
    try:
        sizes, kinds = sizes_and_layouts(args)
    except ValueError as exc:
        print(f"bench: {exc}", file=sys.stderr)
        return 2
    start = time.perf_counter()
    kernels.warm()
    compile_s = time.perf_counter() - start
    rows = [row for kind in kinds for n in sizes for row in measure(kind, n, args.repeat)]
    if args.json:
        print(json.dumps({"compile_s": compile_s, "rows": rows}, indent=2))
        return 0
    print(f"world kernels against their numpy oracles, median of {args.repeat}; compile/load {compile_s:.2f} s")
    print(f"{'kernel':<12} {'layout':<7} {'n':>5} {'kernel ms':>10} {'numpy ms':>9} {'speed-up':>8} {'same':>5}")
    for r in rows:
        print(
            f"{r['kernel']:<12} {r['layout']:<7} {r['n']:>5} {r['kernel_ms']:>10.2f} {r['numpy_ms']:>9.2f} "
            f"{r['speedup']:>7.1f}x {r['same']!s:>5}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
