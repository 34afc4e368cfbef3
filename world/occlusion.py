"""Occlusion on the spatial index (numpy's three stages, the oracle of `fallin.world.kernels.occluded`, which
`occluded` calls): whether the segment between two robots' centres meets a third body's box.

The answer is the dense code's, pair for pair: every candidate goes through the same bounding-box cull and exact
segment-box test (`fallin.world.geometry`) as there; only the candidates differ, and they always include every body the
dense code could find on the segment (each stage below passes a superset of the bodies whose centre lies within
a half-diagonal of the segment). Three stages, each on the pairs still open:

1. likely blockers: the bodies next to the far end in the near end's order of bearing (on a line of robots the
   one just before the far end settles the pair at once);
2. long steep segments (4 m up to the range less a diagonal, more than STEEP_SLOPE off both axes): from the end
   farther from a blocker, that blocker lies within asin(reach / (d / 2 - reach)) of the segment's bearing, so
   each end looks only at that window of its bearing-sorted neighbours;
3. the rest (short segments, segments close to an axis, and segments so close to the range that a blocker may be
   out of the far end's range): the bodies sorted by (column, cross coordinate) along the segment's major axis,
   one range per column. Near an axis a column's range holds little more than the bodies on the segment, where on
   a line of robots every robot down the line is in the segment's bearing window (there stage 2 took 41-55 ms
   against the strips' 29-35 at n = 1000, tick 20 of the random scenario; in 2-D crowds the two were even).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from fallin.world import geometry, kernels
from fallin.world.spatial import SLACK, BoolArray, FloatArray, IntArray, Pairs, spread

ALL_BODIES_BELOW = 20_000  # (pair, body) tests below which the stages cost more than testing every body
STRIP_WIDTH = 3.0  # m, width of the columns of stage 3
LONG_SEGMENT = 4.0  # m, shortest segment for stage 2 (needs d / 2 - reach > reach)
TIE_BREAK_CAP = 1000.0  # m: the bearing keys carry min(dist, cap) * 1e-9 to break ties by distance
STEEP_SLOPE = 0.25  # |minor| / |major| component of a segment above which stage 2 takes it
ANGLE_SLACK = 2e-6  # rad, on stage 2's windows: more than the tie-break and the keys' rounding


class _Bodies(NamedTuple):
    """What the occlusion test needs of the bodies, computed once per tick: centres, heading cosines and
    sines, half footprint and axis-aligned extents."""

    x: FloatArray
    y: FloatArray
    cos: FloatArray
    sin: FloatArray
    half_length: float
    half_width: float
    ex: FloatArray
    ey: FloatArray


def _bodies(positions: FloatArray, headings: FloatArray, length: float, width: float) -> _Bodies:
    x, y = positions[:, 0], positions[:, 1]
    cos, sin = np.cos(headings), np.sin(headings)
    ex = length / 2 * np.abs(cos) + width / 2 * np.abs(sin)
    ey = length / 2 * np.abs(sin) + width / 2 * np.abs(cos)
    return _Bodies(x, y, cos, sin, length / 2.0, width / 2.0, ex, ey)


def _segment_hits(bodies: _Bodies, a: IntArray, b: IntArray, m: IntArray) -> BoolArray:
    """geometry.segment_hits_box for the segments from centre a to centre b against box m, operation for
    operation, but with the box's cosine and sine looked up rather than computed again (numpy's cos of an
    element does not depend on the array it sits in, so the floats are the same)."""
    x, y = bodies.x, bodies.y
    x0, y0, cx, cy = x[a], y[a], x[m], y[m]
    dx, dy = x[b] - x0, y[b] - y0
    cos, sin = bodies.cos[m], bodies.sin[m]
    rx, ry = x0 - cx, y0 - cy
    enter_u, leave_u = geometry.slab(cos * rx + sin * ry, cos * dx + sin * dy, bodies.half_length)
    enter_v, leave_v = geometry.slab(-sin * rx + cos * ry, -sin * dx + cos * dy, bodies.half_width)
    enter = np.maximum(np.maximum(enter_u, enter_v), 0.0)
    leave = np.minimum(np.minimum(leave_u, leave_v), 1.0)
    return enter <= leave


def _blocks(bodies: _Bodies, a: IntArray, b: IntArray, m: IntArray) -> BoolArray:
    """Whether body m (a third one) meets the segment between the centres of a and b (a < b): the dense code's
    bounding-box cull and exact test, element for element."""
    x, y, ex, ey = bodies.x, bodies.y, bodies.ex, bodies.ey
    xa, xb, ya, yb = x[a], x[b], y[a], y[b]
    cull = (
        (m != a)
        & (m != b)
        & ((x - ex)[m] <= np.maximum(xa, xb))
        & ((x + ex)[m] >= np.minimum(xa, xb))
        & ((y - ey)[m] <= np.maximum(ya, yb))
        & ((y + ey)[m] >= np.minimum(ya, yb))
    )
    hit = np.zeros(a.size, dtype=bool)
    idx = np.flatnonzero(cull)
    hit[idx] = _segment_hits(bodies, a[idx], b[idx], m[idx])
    return hit


class _BearingOrder(NamedTuple):
    """The near pairs sorted by viewer, then world bearing, then (a hair) distance."""

    bearing: FloatArray  # world bearing of each near pair, (-pi, pi]
    order: IntArray  # near pair indices in key order
    rank: IntArray  # position of each near pair in `order`
    key: FloatArray  # sorted keys: viewer * 8 + bearing + 4 + min(dist, cap) * 1e-9


def _bearing_order(near: Pairs) -> _BearingOrder:
    bearing = np.arctan2(near.dy, near.dx)
    # Bearings are in (-pi, pi], so + 4 keeps each viewer's keys inside (8 v, 8 v + 8).
    key = near.viewer * 8.0 + (bearing + 4.0) + np.minimum(near.dist, TIE_BREAK_CAP) * 1e-9
    order = np.argsort(key)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return _BearingOrder(bearing, order, rank, key[order])


def _likely_blockers(bodies: _Bodies, near: Pairs, which: IntArray, by: _BearingOrder, reach: float) -> BoolArray:
    """Test each near pair of `which` (a < b) against the bodies beside its ends in bearing order: in a's
    order of world bearing (ties by distance) the ones just before and after b, then the same in b's order.
    On a line of robots the first of these, the robot just before b, settles the pair. Each round tests only
    the pairs still open. True where a blocker was found; False says nothing."""
    order, rank = by.order, by.rank
    blocked = np.zeros(which.size, dtype=bool)
    todo = np.arange(which.size)
    for reverse, step in ((0, -1), (0, 1), (near.half, -1), (near.half, 1)):
        directed = which[todo] + reverse
        beside = order[np.clip(rank[directed] + step, 0, order.size - 1)]
        # Beside b in a's order and no farther from a than b (a body beyond b cannot block a's view of it).
        ok = (near.viewer[beside] == near.viewer[directed]) & (near.dist[beside] <= near.dist[directed] + reach)
        pair, beside = todo[ok], beside[ok]
        pair = pair[_blocks(bodies, near.viewer[which[pair]], near.target[which[pair]], near.target[beside])]
        blocked[pair] = True
        todo = todo[~blocked[todo]]
    return blocked


def _window_candidates(near: Pairs, which: IntArray, by: _BearingOrder, reach: float) -> tuple[IntArray, IntArray]:
    """Stage 2 for near pairs `which` (long segments of length d): from each end, its neighbours at distances
    d / 2 - reach to d + reach whose bearing lies within asin(reach / (d / 2 - reach)) of the other end's.
    Returns (index into which, body)."""
    directed = np.concatenate([which, which + near.half])
    owner = np.tile(np.arange(which.size), 2)
    d = np.tile(near.dist[which], 2)
    alpha = np.arcsin(np.minimum(1.0, reach / (near.dist[directed] / 2 - reach))) + ANGLE_SLACK
    theta = by.bearing[directed]
    base = near.viewer[directed] * 8.0 + 4.0
    lo_keys, hi_keys, owners, spans = [], [], [], []
    for shift in (0.0, 2 * math.pi, -2 * math.pi):
        # The window itself, and its part beyond -pi or pi, wrapped round, where there is one.
        w = slice(None) if shift == 0.0 else np.flatnonzero(np.abs(theta + shift) - alpha <= math.pi)
        lo_keys.append(np.maximum(base[w] + (theta[w] + shift - alpha[w]), base[w] - (math.pi + ANGLE_SLACK)))
        hi_keys.append(np.minimum(base[w] + (theta[w] + shift + alpha[w]), base[w] + (math.pi + ANGLE_SLACK)))
        owners.append(owner[w])
        spans.append(d[w])
    lo_key, hi_key, window_owner = np.concatenate(lo_keys), np.concatenate(hi_keys), np.concatenate(owners)
    window_d = np.concatenate(spans)
    ascending = np.argsort(lo_key)  # searches over ascending keys run several times faster
    lo = np.searchsorted(by.key, lo_key[ascending], side="left")
    hi = np.searchsorted(by.key, hi_key[ascending], side="right")
    count = np.maximum(hi - lo, 0)
    seg, position = spread(window_owner[ascending], lo, count)
    candidate = by.order[position]
    span = np.repeat(window_d[ascending], count)
    # Only blockers between d / 2 - reach and d + reach from this end: the other end's view has the rest.
    keep = (near.dist[candidate] >= span / 2 - reach - SLACK) & (near.dist[candidate] <= span + reach + SLACK)
    return seg[keep], near.target[candidate[keep]]


def _strip_candidates(
    u: FloatArray, v: FloatArray, a: IntArray, b: IntArray, reach: float
) -> tuple[IntArray, IntArray]:
    """Bodies whose centre (u, v) may lie within `reach` of segment k (from body a[k] to b[k], |du| >= |dv|):
    the bodies are sorted by (column of u, v), and each column the segment crosses is one range of v.
    Returns (segment index, body) candidates."""
    col = np.floor(u / STRIP_WIDTH)
    col0 = col.min()
    col -= col0
    v0 = v.min()
    span = float(v.max() - v0) + 4 * reach + 1.0  # one column's keys never reach the next column's
    key = col * span + (v - v0)
    order = np.argsort(key)
    sorted_key = key[order]
    slack = max(SLACK, 8 * float(np.spacing(np.abs(sorted_key).max())))
    forward = u[a] <= u[b]
    ua, ub = np.where(forward, u[a], u[b]), np.where(forward, u[b], u[a])
    va, vb = np.where(forward, v[a], v[b]), np.where(forward, v[b], v[a])
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(ub > ua, (vb - va) / (ub - ua), 0.0)
    c_lo = np.maximum(np.floor((ua - reach - slack) / STRIP_WIDTH) - col0, 0).astype(np.int64)
    c_hi = np.minimum(np.floor((ub + reach + slack) / STRIP_WIDTH) - col0, col.max()).astype(np.int64)
    by_start = np.argsort(c_lo, kind="stable")  # queries in near-ascending order search faster
    seg, c = spread(by_start, c_lo[by_start], np.maximum(c_hi - c_lo + 1, 0)[by_start])
    left = (c + col0) * STRIP_WIDTH - reach - slack
    u_lo = np.clip(left, ua[seg], ub[seg])
    u_hi = np.clip(left + STRIP_WIDTH + 2 * (reach + slack), ua[seg], ub[seg])
    v_at_lo = va[seg] + (u_lo - ua[seg]) * slope[seg]
    v_at_hi = va[seg] + (u_hi - ua[seg]) * slope[seg]
    base = c * span - v0
    lo = np.searchsorted(sorted_key, base + np.minimum(v_at_lo, v_at_hi) - reach - slack, side="left")
    hi = np.searchsorted(sorted_key, base + np.maximum(v_at_lo, v_at_hi) + reach + slack, side="right")
    owner, position = spread(seg, lo, np.maximum(hi - lo, 0))
    return owner, order[position]


def occluded(
    positions: FloatArray, headings: FloatArray, near: Pairs, which: IntArray, length: float, width: float
) -> BoolArray:
    """For each of the near pairs `which` (indices below near.half, so viewer < target): whether the segment
    between the two centres meets the box of a third body, as the dense occlusion test says; by the compiled
    grid walk (`fallin.world.kernels.occluded`), whose oracle is `occluded_numpy`."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    which = np.asarray(which, dtype=np.int64)
    if which.size == 0 or len(pos) < 3:
        return np.zeros(which.size, dtype=bool)
    b = _bodies(pos, np.asarray(headings, dtype=np.float64).reshape(-1), length, width)
    x, y = np.ascontiguousarray(b.x), np.ascontiguousarray(b.y)
    reach = math.hypot(length, width) / 2
    pair = (near.viewer[which], near.target[which], reach)
    return kernels.occluded(x, y, b.cos, b.sin, b.ex, b.ey, b.half_length, b.half_width, *pair)


def occluded_numpy(
    positions: FloatArray, headings: FloatArray, near: Pairs, which: IntArray, length: float, width: float
) -> BoolArray:
    """`occluded` on numpy's three stages (the module docstring): the kernel's oracle. `near` must hold
    the pairs within at least the longest segment's length."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    which = np.asarray(which, dtype=np.int64)
    if which.size == 0 or len(pos) < 3:
        return np.zeros(which.size, dtype=bool)
    bodies = _bodies(pos, np.asarray(headings, dtype=np.float64).reshape(-1), length, width)
    first, second = near.viewer[which], near.target[which]
    if which.size * len(pos) <= ALL_BODIES_BELOW:  # few enough to test every body, as the dense code does
        seg, m = np.repeat(np.arange(which.size), len(pos)), np.tile(np.arange(len(pos)), which.size)
        blocked = np.zeros(which.size, dtype=bool)
        blocked[seg[_blocks(bodies, first[seg], second[seg], m)]] = True
        return blocked
    by = _bearing_order(near)
    reach = math.hypot(length, width) / 2 + SLACK
    blocked = _likely_blockers(bodies, near, which, by, reach)
    still_open = np.flatnonzero(~blocked)
    d = near.dist[which[still_open]]
    dx, dy = np.abs(near.dx[which[still_open]]), np.abs(near.dy[which[still_open]])
    steep = np.minimum(dx, dy) > STEEP_SLOPE * np.maximum(dx, dy)
    windowed = (d >= LONG_SEGMENT) & (d <= near.radius - 2 * reach) & steep
    todo = still_open[windowed]
    seg, m = _window_candidates(near, which[todo], by, reach)
    seg = todo[seg]
    blocked[seg[_blocks(bodies, first[seg], second[seg], m)]] = True
    rest = still_open[~windowed]
    along_x = dx[~windowed] >= dy[~windowed]
    for axis, u, v in ((True, bodies.x, bodies.y), (False, bodies.y, bodies.x)):
        todo = rest[along_x == axis]
        if todo.size == 0:
            continue
        seg, m = _strip_candidates(u, v, first[todo], second[todo], reach)
        seg = todo[seg]
        blocked[seg[_blocks(bodies, first[seg], second[seg], m)]] = True
    return blocked
