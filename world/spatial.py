"""Sensors whose cost grows with the neighbours, not with n^2: a uniform grid over the robots' centres, the
range query on it, and the laser that uses it (occlusion, the third sensor, is `fallin.world.occlusion`).

Each function is pure (poses in, readings out) and gives exactly what the dense all-pairs code gives: the same
pairs and the same floats, because every distance, bearing and hit is computed by the same element-wise
expression on the same two bodies (numpy's element-wise functions do not depend on where in an array an element
sits; the tests pin this). The index only decides which pairs reach those expressions, and it always passes a
superset of the pairs the dense code could accept:

- range pairs: cells a hair wider than radius / 2; each robot looks at its own cell and the ones to its right,
  and at 5 cells in each of the 2 rows above, so each pair is found once (`pairs_within`);
- laser: the pairs within laser range + a half-diagonal, then the dense laser's run of beams per pair
  (`laser_ranges`).

Below 48 robots, or with an infinite range, the all-pairs matrix is cheaper and is used. Indices are positions
in the pose arrays (0..n-1); robot ids only matter for the noise (`fallin.world.keyed_noise`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from fallin.world import geometry, kernels

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

GRID_REACH = 2  # cells each side a range query looks at: cell = radius / GRID_REACH
DENSE_BELOW = 48  # below this many robots the all-pairs matrix is cheaper than the grid
# Slack (m) on every cull so that rounding in the cull can never drop a pair the exact test would accept.
SLACK = 1e-6
LASER_ROUNDS = (1.0, 2.0, 4.0)  # m: the laser casts rays at the targets nearer than each, in turn
LASER_ROUNDS_ABOVE = 2000  # pairs in laser range; with fewer, one round costs less than the rays it saves


class Pairs(NamedTuple):
    """Directed pairs (viewer i, target j), i != j: dx = x[j] - x[i], dy = y[j] - y[i], dist = hypot(dx, dy)
    (the dense code's expressions). The first half are the pairs with i < j, the second half the same pairs
    reversed in the same order, so the reverse of pair k is pair (k + half) % size."""

    viewer: IntArray
    target: IntArray
    dx: FloatArray
    dy: FloatArray
    dist: FloatArray
    radius: float  # every pair within this distance is here

    @property
    def half(self) -> int:
        return self.viewer.size // 2


def spread(owner: IntArray, lo: IntArray, count: IntArray) -> tuple[IntArray, IntArray]:
    """Expand ranges: for each k, the positions lo[k] .. lo[k] + count[k] - 1, each tagged with owner[k]."""
    total = int(count.sum())
    if total == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    starts = np.cumsum(count) - count
    return np.repeat(owner, count), np.repeat(lo - starts, count) + np.arange(total)


def _make_pairs(positions: FloatArray, viewer: IntArray, target: IntArray, radius: float) -> Pairs:
    """The candidate pairs with viewer < target that are within radius, and their reverses. The reverses'
    differences are subtracted again rather than negated (x - x is +0, its negation -0, and arctan2 tells them
    apart); hypot ignores signs, so their distances are the same floats."""
    upper = viewer < target
    viewer, target = viewer[upper], target[upper]
    x, y = positions[:, 0], positions[:, 1]
    dx = x[target] - x[viewer]
    dy = y[target] - y[viewer]
    dist = np.hypot(dx, dy)
    keep = dist <= radius
    viewer, target, dx, dy, dist = viewer[keep], target[keep], dx[keep], dy[keep], dist[keep]
    return Pairs(
        np.concatenate([viewer, target]),
        np.concatenate([target, viewer]),
        np.concatenate([dx, x[viewer] - x[target]]),
        np.concatenate([dy, y[viewer] - y[target]]),
        np.concatenate([dist, dist]),
        radius,
    )


def pairs_within(positions: FloatArray, radius: float) -> Pairs:
    """Every directed pair of distinct robots whose centres are at most `radius` apart (radius may be inf), from
    the compiled grid (`fallin.world.kernels.near_pairs`) from DENSE_BELOW robots on."""
    return _pairs_within(positions, radius, compiled=True)


def pairs_within_numpy(positions: FloatArray, radius: float) -> Pairs:
    """`pairs_within` on numpy's sorted grid: the oracle of the compiled one (the same pairs, maybe in another
    order)."""
    return _pairs_within(positions, radius, compiled=False)


def _pairs_within(positions: FloatArray, radius: float, compiled: bool) -> Pairs:
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    n = len(pos)
    if not np.isfinite(pos).all():
        raise ValueError("robot positions must be finite")
    if n < 2 or not radius >= 0:
        empty = np.zeros(0, np.int64)
        return Pairs(empty, empty, *(np.zeros(0),) * 3, radius)
    if n < DENSE_BELOW or not math.isfinite(radius):
        viewer, target = np.nonzero(np.triu(np.ones((n, n), dtype=bool), 1))
        return _make_pairs(pos, viewer, target, radius)
    if compiled:
        x, y = np.ascontiguousarray(pos[:, 0]), np.ascontiguousarray(pos[:, 1])
        return Pairs(*kernels.near_pairs(x, y, float(radius)), radius)
    owner, other = _grid_pairs(pos, radius)
    return _make_pairs(pos, np.minimum(owner, other), np.maximum(owner, other), radius)


def _grid_pairs(pos: FloatArray, radius: float) -> tuple[IntArray, IntArray]:
    """numpy's candidate pairs, each once, from a grid sorted by cell."""
    n = len(pos)
    # Cells a hair wider than radius / GRID_REACH, so that any pair within radius is at most GRID_REACH cells
    # apart on each axis even after rounding; and at most 2**24 of them a side, so the keys fit in int64.
    extent = float(np.ptp(pos, axis=0).max())
    cell = max(radius / GRID_REACH * (1 + 1e-9), extent / 2**24, SLACK)
    ix = np.floor(pos[:, 0] / cell).astype(np.int64)
    iy = np.floor(pos[:, 1] / cell).astype(np.int64)
    ix -= ix.min()
    iy -= iy.min()
    k = GRID_REACH
    row = int(ix.max()) + 2 * k + 1  # padded so a row's window never spills into the next row
    key = iy * row + ix + k
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    # Each pair once: from the robot in the lower row, or within one row from the robot in the left cell, or
    # within one cell from the robot of lower index. So each robot looks at its own cell and the k to its right,
    # and at 2k + 1 cells in each of the k rows above.
    shift = np.arange(0, k + 1) * row
    window = (shift[:, None] + sorted_key[None, :]).ravel()  # row by row: sorted runs search fast
    left = np.repeat(np.where(shift == 0, 0, -k), n)
    lo = np.searchsorted(sorted_key, window + left, side="left")
    hi = np.searchsorted(sorted_key, window + k, side="right")
    owner, position = spread(np.tile(order, k + 1), lo, hi - lo)
    other = order[position]
    once = (key[owner] != key[other]) | (owner < other)
    return owner[once], other[once]


def within(pairs: Pairs, radius: float) -> Pairs:
    """The pairs of `pairs` whose centres are at most `radius` apart (radius <= pairs.radius), halves kept."""
    if radius >= pairs.radius:
        return pairs
    keep = np.flatnonzero(pairs.dist[: pairs.half] <= radius)
    index = np.concatenate([keep, keep + pairs.half])
    return Pairs(pairs.viewer[index], pairs.target[index], pairs.dx[index], pairs.dy[index], pairs.dist[index], radius)


def bearings(pairs: Pairs, headings: FloatArray, which: IntArray | slice = slice(None)) -> FloatArray:
    """The bearings of pairs[which]'s targets in their viewers' frames, wrapped to (-pi, pi] (the dense
    expression)."""
    dy, dx, viewer = pairs.dy[which], pairs.dx[which], pairs.viewer[which]
    return np.asarray(geometry.wrap_angle(np.arctan2(dy, dx) - headings[viewer]))


def laser_angles(fov: float, samples: int) -> tuple[FloatArray, float]:
    """The laser's beam angles in the body frame (-fov / 2 .. fov / 2) and the step between them."""
    increment = fov / (samples - 1)
    return -fov / 2 + np.arange(samples) * increment, increment


def candidate_beams(
    dist: FloatArray, bearing: FloatArray, angles: FloatArray, increment: float, reach: float
) -> tuple[IntArray, IntArray]:
    """(pair, beam) for the beams that can meet each pair's target: a beam can only hit a box if it passes within
    `reach` of the box's centre, so the run of beams within asin(reach / d) of the target's bearing (and of the
    bearing +-2 pi, for a wide laser); every beam when the viewer is within reach of the target."""
    samples = angles.size
    inside = dist <= reach
    with np.errstate(divide="ignore"):
        half = np.arcsin(np.minimum(1.0, reach / dist)) / increment
    first, count = [], []
    for shift in (0.0, 2 * math.pi, -2 * math.pi):
        centre = (bearing + shift - angles[0]) / increment
        lo = np.maximum(np.ceil(centre - half - 1e-9), 0).astype(np.int64)
        hi = np.minimum(np.floor(centre + half + 1e-9), samples - 1).astype(np.int64)
        if shift == 0.0:
            lo = np.where(inside, 0, lo)
            hi = np.where(inside, samples - 1, hi)
        else:
            hi = np.where(inside, -1, hi)
        first.append(lo)
        count.append(np.maximum(hi - lo + 1, 0))
    owner = np.tile(np.arange(dist.size), 3)
    pair, position = spread(owner, np.concatenate(first), np.concatenate(count))
    return pair, position


def _ray_hits(
    pos: FloatArray,
    cos: FloatArray,
    sin: FloatArray,
    viewer: IntArray,
    angle: FloatArray,
    target: IntArray,
    length: float,
    width: float,
) -> FloatArray:
    """geometry.ray_box_distance from each viewer's centre along `angle` to the target's box, operation for
    operation, with the targets' heading cosines and sines looked up (numpy's cos of an element does not
    depend on the array it sits in, so the floats are the same)."""
    c, s = cos[target], sin[target]
    rx, ry = pos[viewer, 0] - pos[target, 0], pos[viewer, 1] - pos[target, 1]
    dx, dy = np.cos(angle), np.sin(angle)
    enter_u, leave_u = geometry.slab(c * rx + s * ry, c * dx + s * dy, np.asarray(length, dtype=np.float64) / 2.0)
    enter_v, leave_v = geometry.slab(-s * rx + c * ry, -s * dx + c * dy, np.asarray(width, dtype=np.float64) / 2.0)
    enter = np.maximum(np.maximum(enter_u, enter_v), 0.0)
    leave = np.minimum(leave_u, leave_v)
    return np.where(enter <= leave, enter, np.inf)


def laser_ranges(
    positions: FloatArray,
    headings: FloatArray,
    fov: float,
    samples: int,
    laser_range: float,
    length: float,
    width: float,
    near: Pairs | None = None,
) -> FloatArray:
    """(n, samples): each robot's laser, the distance along every beam from its centre to the nearest other body
    box, math.inf beyond laser_range (the dense laser's floats), cast by the compiled kernel (`fallin.world.kernels`).
    `near`, pairs within at least laser_range + a half-diagonal, saves the range query."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    heads = np.asarray(headings, dtype=np.float64).reshape(-1)
    angles, _ = laser_angles(fov, samples)
    reach = math.hypot(length, width) / 2
    radius = laser_range + reach
    near = near if near is not None and near.radius >= radius else pairs_within(pos, radius)
    x, y = np.ascontiguousarray(pos[:, 0]), np.ascontiguousarray(pos[:, 1])
    half_length, half_width = float(np.float64(length) / 2.0), float(np.float64(width) / 2.0)
    args = (near.viewer, near.target, near.dist, angles, float(laser_range), half_length, half_width, reach)
    return kernels.laser(x, y, heads, np.cos(heads), np.sin(heads), *args)


def laser_ranges_numpy(
    positions: FloatArray,
    headings: FloatArray,
    fov: float,
    samples: int,
    laser_range: float,
    length: float,
    width: float,
    near: Pairs | None = None,
) -> FloatArray:
    """`laser_ranges` in numpy, the kernel's oracle."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    heads = np.asarray(headings, dtype=np.float64).reshape(-1)
    angles, increment = laser_angles(fov, samples)
    ranges = np.full((len(pos), samples), np.inf)
    reach = math.hypot(length, width) / 2
    radius = laser_range + reach
    near = within(near, radius) if near is not None and near.radius >= radius else pairs_within(pos, radius)
    if near.viewer.size:
        bearing, cos, sin = bearings(near, heads), np.cos(heads), np.sin(heads)
        # Nearest targets first: a beam that already reads r cannot be shortened by a box whose centre is
        # farther than r + reach (every point of the box is farther than r), so those rays are not cast.
        lower = -1.0
        rounds = LASER_ROUNDS if near.viewer.size >= LASER_ROUNDS_ABOVE else ()
        for upper in (*rounds, math.inf):
            chosen = np.flatnonzero((near.dist > lower) & (near.dist <= upper))
            lower = upper
            if chosen.size == 0:
                continue
            pair, beam = candidate_beams(near.dist[chosen], bearing[chosen], angles, increment, reach)
            pair = chosen[pair]
            v = near.viewer[pair]
            open_beam = ranges[v, beam] > near.dist[pair] - reach
            pair, beam, v = pair[open_beam], beam[open_beam], v[open_beam]
            tg = near.target[pair]
            hits = _ray_hits(pos, cos, sin, v, heads[v] + angles[beam], tg, length, width)
            close = np.flatnonzero(hits <= laser_range)  # the rest read inf anyway
            np.minimum.at(ranges, (v[close], beam[close]), hits[close])
    ranges[ranges > laser_range] = np.inf
    return ranges
