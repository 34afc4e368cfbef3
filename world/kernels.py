"""Compiled kernels (numba `njit`, cached on disk) for the three sensor loops whose numpy form pays Python's call
cost many times a tick: the range query's candidate pairs, occlusion and the laser.

Each kernel does, element by element, the arithmetic of the numpy code it replaces (`fallin.world.spatial`,
`fallin.world.occlusion`), which stays as the oracle the tests compare against:

- `near_pairs` computes the range query's pairs with `spatial`'s expressions (its hypot is libm's, as numpy's);
- `occluded` answers the same segment-box test (`geometry.slab`, operation for operation, with the heading
  cosines and sines computed by numpy and passed in) on every body whose centre may lie within a half-diagonal
  of the segment, walking a grid from the near end and stopping at the first blocker;
- `laser` casts the same rays; its beam directions are libm's cos and sin, which are numpy's float64 ones on
  x86-64 without AVX-512 (there the ranges equal the oracle's bit for bit; elsewhere they may differ by an ulp
  of the direction, which `tests/test_kernels.py` allows for and no lockstep check sees, since the in-process
  loop and the world server both sense through `World.step`).

No kernel uses fastmath, so LLVM neither reorders nor fuses the floating-point operations. The first call in a
fresh environment compiles (about 5 s on 2 cores, `python -m fallin.world.kernels`); later processes load the cache.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from numba import njit
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

SLACK = 1e-6  # m, widens every cull so rounding can never drop a body the exact test accepts
MAX_CELLS_PER_BODY = 4  # the grid's cells grow until there are at most this many per body
OCCLUSION_CELL = 2.0  # half-diagonals, the side of the cells occlusion walks (1.5 to 10 measured alike)


@njit(cache=True)
def _grid(x: FloatArray, y: FloatArray, cell: float) -> tuple:
    """Bodies binned into square cells: (x0, y0, 1 / cell, columns, rows, starts, items), items[starts[c] ..
    starts[c + 1]] the bodies of cell c = row * columns + column. The cell grows until the grid has at most
    MAX_CELLS_PER_BODY cells a body, so a sparse world never allocates a huge grid."""
    n = x.size
    x0, x1, y0, y1 = (x.min(), x.max(), y.min(), y.max()) if n else (0.0, 0.0, 0.0, 0.0)
    while ((x1 - x0) / cell + 1) * ((y1 - y0) / cell + 1) > MAX_CELLS_PER_BODY * n + 16:
        cell *= 2.0
    inv = 1.0 / cell  # cells by multiplication: monotone in the coordinates, as the walks need
    columns = int((x1 - x0) * inv) + 1
    rows = int((y1 - y0) * inv) + 1
    where = np.empty(n, np.int64)
    starts = np.zeros(columns * rows + 1, np.int64)
    for k in range(n):
        c = min(int((y[k] - y0) * inv), rows - 1) * columns + min(int((x[k] - x0) * inv), columns - 1)
        where[k] = c
        starts[c + 1] += 1
    for c in range(columns * rows):
        starts[c + 1] += starts[c]
    fill = starts[:-1].copy()
    items = np.empty(n, np.int64)
    for k in range(n):
        items[fill[where[k]]] = k
        fill[where[k]] += 1
    return x0, y0, inv, columns, rows, starts, items


@njit(cache=True)
def near_pairs(x: FloatArray, y: FloatArray, radius: float) -> tuple:
    """spatial.Pairs' arrays (viewer, target, dx, dy, dist; the pairs with viewer < target, then their
    reverses in the same order) of every pair of centres within `radius`, with spatial._make_pairs's
    expressions (dist is libm's hypot, which is numpy's)."""
    # Cells a hair wider than radius / 2: the cells of a pair within radius are at most ceil(radius / cell) = 2
    # apart on each axis (1e-7 covers the rounding of the cell indices), fewer where the grid had to grow.
    x0, y0, inv, columns, rows, starts, items = _grid(x, y, max(radius / 2 * (1 + 1e-6), SLACK))
    reach = math.ceil(radius * inv + 1e-7)
    limit = (radius * (1 + 1e-9) + SLACK) ** 2
    size = max(16, 8 * x.size)
    first, second, dist = np.empty(size, np.int64), np.empty(size, np.int64), np.empty(size)
    count = 0
    for i in range(x.size):
        ci = min(int((x[i] - x0) * inv), columns - 1)
        ri = min(int((y[i] - y0) * inv), rows - 1)
        for r in range(max(ri - reach, 0), min(ri + reach, rows - 1) + 1):
            lo = r * columns + max(ci - reach, 0)
            hi = r * columns + min(ci + reach, columns - 1)
            for p in range(starts[lo], starts[hi + 1]):
                j = items[p]
                if j <= i:
                    continue
                gap_x, gap_y = x[j] - x[i], y[j] - y[i]
                if gap_x * gap_x + gap_y * gap_y > limit:  # libm's hypot costs ten multiplications: cull first
                    continue
                d = math.hypot(gap_x, gap_y)
                if d <= radius:
                    if count == size:
                        size *= 2
                        first, second, dist = _grown(first, size), _grown(second, size), _grown(dist, size)
                    first[count], second[count], dist[count] = i, j, d
                    count += 1
    viewer, target = np.empty(2 * count, np.int64), np.empty(2 * count, np.int64)
    dx, dy, both = np.empty(2 * count), np.empty(2 * count), np.empty(2 * count)
    for k in range(count):
        i, j = first[k], second[k]
        viewer[k], target[k], viewer[count + k], target[count + k] = i, j, j, i
        dx[k], dy[k] = x[j] - x[i], y[j] - y[i]
        dx[count + k], dy[count + k] = x[i] - x[j], y[i] - y[j]
        both[k] = both[count + k] = dist[k]
    return viewer, target, dx, dy, both


@njit(cache=True)
def _grown(a: NDArray, size: int) -> NDArray:
    b = np.empty(size, a.dtype)
    b[: a.size] = a
    return b


@njit(cache=True)
def _slab(u0: float, du: float, half: float) -> tuple[float, float]:
    """geometry.slab for one element."""
    if du == 0.0:
        if abs(u0) <= half:
            return -np.inf, np.inf
        return np.inf, -np.inf
    t_a = (-half - u0) / du
    t_b = (half - u0) / du
    return min(t_a, t_b), max(t_a, t_b)


@njit(cache=True)
def _blocks(
    x: FloatArray, y: FloatArray, cos: FloatArray, sin: FloatArray, ex: FloatArray, ey: FloatArray,
    hl: float, hw: float, a: int, b: int, m: int,
) -> bool:  # fmt: skip
    """occlusion._blocks for one (pair, body): the bounding-box cull, then the exact segment-box test."""
    if m in (a, b):
        return False
    xa, xb, ya, yb = x[a], x[b], y[a], y[b]
    if not (x[m] - ex[m] <= max(xa, xb) and x[m] + ex[m] >= min(xa, xb)):
        return False
    if not (y[m] - ey[m] <= max(ya, yb) and y[m] + ey[m] >= min(ya, yb)):
        return False
    dx, dy = xb - xa, yb - ya
    c, s = cos[m], sin[m]
    rx, ry = xa - x[m], ya - y[m]
    enter_u, leave_u = _slab(c * rx + s * ry, c * dx + s * dy, hl)
    enter_v, leave_v = _slab(-s * rx + c * ry, -s * dx + c * dy, hw)
    enter = max(max(enter_u, enter_v), 0.0)
    leave = min(min(leave_u, leave_v), 1.0)
    return enter <= leave


@njit(cache=True)
def _walk(
    x: FloatArray, y: FloatArray, cos: FloatArray, sin: FloatArray, ex: FloatArray, ey: FloatArray,
    hl: float, hw: float, a: int, b: int, grid: tuple, pad: float,
) -> int:  # fmt: skip
    """The first body found whose box meets the segment from a's centre to b's, or -1: the grid walked column by
    column along the segment's major axis from a's end; in each column, the rows the segment crosses there,
    widened by `pad` (a half-diagonal and slack)."""
    x0, y0, inv, columns, rows, starts, items = grid
    cell = 1.0 / inv
    along_x = abs(x[b] - x[a]) >= abs(y[b] - y[a])
    if along_x:
        ua, ub, va, vb, u0, v0, n_u, n_v = x[a], x[b], y[a], y[b], x0, y0, columns, rows
    else:
        ua, ub, va, vb, u0, v0, n_u, n_v = y[a], y[b], x[a], x[b], y0, x0, rows, columns
    lo_u, hi_u = min(ua, ub), max(ua, ub)
    slope = (vb - va) / (ub - ua) if ub != ua else 0.0
    c_first = max(math.floor((lo_u - pad - u0) * inv), 0)
    c_last = min(math.floor((hi_u + pad - u0) * inv), n_u - 1)
    step = 1 if ua <= ub else -1
    c, c_end = (c_first, c_last) if step == 1 else (c_last, c_first)
    while True:
        left = u0 + c * cell - pad
        s_lo, s_hi = min(max(left, lo_u), hi_u), min(max(left + cell + 2 * pad, lo_u), hi_u)
        if ub != ua:
            v_lo, v_hi = va + (s_lo - ua) * slope, va + (s_hi - ua) * slope
            v_min, v_max = min(v_lo, v_hi), max(v_lo, v_hi)
        else:
            v_min, v_max = min(va, vb), max(va, vb)
        r_lo = max(math.floor((v_min - pad - v0) * inv), 0)
        r_hi = min(math.floor((v_max + pad - v0) * inv), n_v - 1)
        for r in range(r_lo, r_hi + 1):
            cell_index = r * columns + c if along_x else c * columns + r
            for p in range(starts[cell_index], starts[cell_index + 1]):
                if _blocks(x, y, cos, sin, ex, ey, hl, hw, a, b, items[p]):
                    return items[p]
        if c == c_end:
            return -1
        c += step


@njit(cache=True)
def occluded(
    x: FloatArray, y: FloatArray, cos: FloatArray, sin: FloatArray, ex: FloatArray, ey: FloatArray,
    hl: float, hw: float, first: IntArray, second: IntArray, reach: float,
) -> BoolArray:  # fmt: skip
    """For each pair k: whether a third body's box meets the segment between the centres of first[k] and
    second[k]. The last blocker found for either end is tried first (down a line of robots, a's neighbour blocks
    every pair of a's beyond it), then the grid walk (`_walk`); the answer is whether any blocker exists, so
    the order of the tests does not change it."""
    grid = _grid(x, y, max(OCCLUSION_CELL * reach, SLACK))
    out = np.zeros(first.size, np.bool_)
    last = np.full(x.size, -1, np.int64)
    pad = reach + SLACK
    for k in range(first.size):
        a, b = first[k], second[k]
        for hint in (last[a], last[b]):
            if hint >= 0 and _blocks(x, y, cos, sin, ex, ey, hl, hw, a, b, hint):
                out[k] = True
                break
        if out[k]:
            continue
        blocker = _walk(x, y, cos, sin, ex, ey, hl, hw, a, b, grid, pad)
        if blocker >= 0:
            out[k] = True
            last[a] = last[b] = blocker
    return out


@njit(cache=True)
def laser(
    x: FloatArray, y: FloatArray, heads: FloatArray, cos: FloatArray, sin: FloatArray, viewer: IntArray,
    target: IntArray, dist: FloatArray, angles: FloatArray, laser_range: float, hl: float, hw: float, reach: float,
) -> FloatArray:  # fmt: skip
    """(n, samples) ranges: for every pair within laser_range + reach, the rays of the viewer's beams that can
    meet the target's box (those within asin(reach / d) of its bearing, with a beam's margin each side; every
    beam when the viewer is within reach), spatial._ray_hits for each, the minimum per beam, inf beyond the
    range. A beam already shorter than d - reach is not cast (the box cannot shorten it)."""
    samples = angles.size
    increment = (angles[-1] - angles[0]) / (samples - 1)
    ranges = np.full((x.size, samples), np.inf)
    for k in range(viewer.size):
        v, t, d = viewer[k], target[k], dist[k]
        if d > laser_range + reach:
            continue
        bearing = math.atan2(y[t] - y[v], x[t] - x[v]) - heads[v]
        half = math.asin(min(1.0, reach / d)) / increment if d > reach else np.inf
        for shift in (0.0, 2 * math.pi, -2 * math.pi):
            if d <= reach:
                if shift != 0.0:
                    break
                lo, hi = 0, samples - 1
            else:
                centre = ((bearing + math.pi) % (2 * math.pi) - math.pi + shift - angles[0]) / increment
                lo = max(math.ceil(centre - half) - 1, 0)
                hi = min(math.floor(centre + half) + 1, samples - 1)
            for beam in range(lo, hi + 1):
                if ranges[v, beam] <= d - reach - SLACK:
                    continue
                angle = heads[v] + angles[beam]
                dx, dy = math.cos(angle), math.sin(angle)
                c, s = cos[t], sin[t]
                rx, ry = x[v] - x[t], y[v] - y[t]
                enter_u, leave_u = _slab(c * rx + s * ry, c * dx + s * dy, hl)
                enter_v, leave_v = _slab(-s * rx + c * ry, -s * dx + c * dy, hw)
                enter = max(max(enter_u, enter_v), 0.0)
                if enter <= min(leave_u, leave_v) and enter <= laser_range and enter < ranges[v, beam]:
                    ranges[v, beam] = enter
    return ranges


def warm() -> float:
    """Compile (or load from the cache) every kernel on a small layout; the seconds it took."""
    start = time.perf_counter()
    rng = np.random.default_rng(0)
    x, y = rng.uniform(0, 10, 60), rng.uniform(0, 10, 60)
    heads = rng.uniform(-math.pi, math.pi, 60)
    cos, sin = np.cos(heads), np.sin(heads)
    ex = ey = np.full(60, 0.3)
    first, second = near_pairs(x, y, 5.0)[:2]
    occluded(x, y, cos, sin, ex, ey, 0.25, 0.2, first, second, 0.33)
    dist = np.hypot(x[second] - x[first], y[second] - y[first])
    angles = np.linspace(-1.0, 1.0, 5)
    laser(x, y, heads, cos, sin, first, second, dist, angles, 4.0, 0.25, 0.2, 0.33)
    return time.perf_counter() - start


if __name__ == "__main__":
    print(f"kernels ready in {warm():.2f} s")
    sys.exit(0)
