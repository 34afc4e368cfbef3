"""Plane geometry for the world's sensors: oriented boxes, segments and rays, vectorised with numpy.

A robot body is an oriented box: a centre (cx, cy), a heading h (the direction of its length) and a
length x width footprint. Boxes are closed sets: a segment or ray that only touches an edge or a corner
counts as meeting the box.

The kernels (`segment_hits_box`, `ray_box_distance`) work element by element and broadcast like any numpy
ufunc, so the same code tests one segment against one box, many segments against many boxes, or a list of
(segment, box) pairs picked by a cheaper cull; the `*_matrix` wrappers give the all-pairs matrices.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

TWO_PI = 2.0 * math.pi


def wrap_angle(angle: ArrayLike) -> FloatArray | float:
    """Wrap angles (rad) to (-pi, pi]. A scalar gives a float, an array an array of the same shape."""
    if isinstance(angle, int | float):
        wrapped_scalar = (float(angle) + math.pi) % TWO_PI - math.pi
        return math.pi if wrapped_scalar <= -math.pi else wrapped_scalar
    a = np.asarray(angle, dtype=np.float64)
    wrapped = np.mod(a + math.pi, TWO_PI) - math.pi  # in [-pi, pi)
    wrapped = np.where(wrapped <= -math.pi, math.pi, wrapped)
    if wrapped.ndim == 0:
        return float(wrapped)
    return wrapped


def box_corners(centers: ArrayLike, headings: ArrayLike, length: ArrayLike, width: ArrayLike) -> FloatArray:
    """Corners of oriented boxes, shape (B, 4, 2), counter-clockwise: front-right, front-left, rear-left,
    rear-right (front is the heading direction, left is +90 degrees from it).

    `centers` is (B, 2), `headings` (B,), `length` (along the heading) and `width` scalars or (B,)."""
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    h = np.asarray(headings, dtype=np.float64).reshape(-1)
    hl = np.broadcast_to(np.asarray(length, dtype=np.float64) / 2.0, h.shape)
    hw = np.broadcast_to(np.asarray(width, dtype=np.float64) / 2.0, h.shape)
    local = np.stack(
        [np.stack([hl, -hw], -1), np.stack([hl, hw], -1), np.stack([-hl, hw], -1), np.stack([-hl, -hw], -1)],
        axis=1,
    )  # (B, 4, 2)
    cos, sin = np.cos(h)[:, None], np.sin(h)[:, None]
    x = c[:, None, 0] + cos * local[..., 0] - sin * local[..., 1]
    y = c[:, None, 1] + sin * local[..., 0] + cos * local[..., 1]
    return np.stack([x, y], axis=-1)


def slab(u0: FloatArray, du: FloatArray, half: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Parameter interval [enter, leave] over which u0 + t * du lies in [-half, half] (one axis of a slab
    test). Where du == 0 the interval is everything (inside the slab) or empty (outside)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t_a = (-half - u0) / du
        t_b = (half - u0) / du
    parallel = du == 0.0
    inside = np.abs(u0) <= half
    enter = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(t_a, t_b))
    leave = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(t_a, t_b))
    return enter, leave


def _to_box_frame(
    px: ArrayLike, py: ArrayLike, dx: ArrayLike, dy: ArrayLike, cx: ArrayLike, cy: ArrayLike, heading: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """A point p and a direction d expressed in the frame of a box at (cx, cy) with the given heading."""
    cos, sin = np.cos(heading), np.sin(heading)
    rx, ry = np.subtract(px, cx), np.subtract(py, cy)
    return (
        cos * rx + sin * ry,
        -sin * rx + cos * ry,
        cos * np.asarray(dx) + sin * np.asarray(dy),
        -sin * np.asarray(dx) + cos * np.asarray(dy),
    )


def segment_hits_box(
    x0: ArrayLike,
    y0: ArrayLike,
    x1: ArrayLike,
    y1: ArrayLike,
    cx: ArrayLike,
    cy: ArrayLike,
    heading: ArrayLike,
    length: ArrayLike,
    width: ArrayLike,
) -> BoolArray:
    """Whether the segment (x0, y0)-(x1, y1) meets the closed oriented box (element-wise, broadcasting).

    A zero-length segment is a point: it meets the box when the point is in it."""
    u0, v0, du, dv = _to_box_frame(x0, y0, np.subtract(x1, x0), np.subtract(y1, y0), cx, cy, heading)
    enter_u, leave_u = slab(u0, du, np.asarray(length, dtype=np.float64) / 2.0)
    enter_v, leave_v = slab(v0, dv, np.asarray(width, dtype=np.float64) / 2.0)
    enter = np.maximum(np.maximum(enter_u, enter_v), 0.0)
    leave = np.minimum(np.minimum(leave_u, leave_v), 1.0)
    return enter <= leave


def ray_box_distance(
    ox: ArrayLike,
    oy: ArrayLike,
    angle: ArrayLike,
    cx: ArrayLike,
    cy: ArrayLike,
    heading: ArrayLike,
    length: ArrayLike,
    width: ArrayLike,
) -> FloatArray:
    """Distance from (ox, oy) along the world-frame direction `angle` to the closed oriented box, element-wise
    and broadcasting: math.inf when the ray misses, 0 when it starts inside (or on the edge of) the box."""
    u0, v0, du, dv = _to_box_frame(ox, oy, np.cos(angle), np.sin(angle), cx, cy, heading)
    enter_u, leave_u = slab(u0, du, np.asarray(length, dtype=np.float64) / 2.0)
    enter_v, leave_v = slab(v0, dv, np.asarray(width, dtype=np.float64) / 2.0)
    enter = np.maximum(np.maximum(enter_u, enter_v), 0.0)
    leave = np.minimum(leave_u, leave_v)
    return np.where(enter <= leave, enter, np.inf)


def segments_boxes_matrix(
    starts: ArrayLike,
    ends: ArrayLike,
    centers: ArrayLike,
    headings: ArrayLike,
    length: ArrayLike,
    width: ArrayLike,
) -> BoolArray:
    """(S, B) matrix: entry [s, b] says whether segment s (starts[s] to ends[s], each (S, 2)) meets box b
    (centers (B, 2), headings (B,), length and width scalars or (B,))."""
    p0 = np.asarray(starts, dtype=np.float64).reshape(-1, 2)
    p1 = np.asarray(ends, dtype=np.float64).reshape(-1, 2)
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    h = np.asarray(headings, dtype=np.float64).reshape(-1)
    return segment_hits_box(
        p0[:, None, 0], p0[:, None, 1], p1[:, None, 0], p1[:, None, 1],
        c[None, :, 0], c[None, :, 1], h[None, :],
        _per_box(length, h.shape), _per_box(width, h.shape),
    )  # fmt: skip


def rays_boxes_matrix(
    origins: ArrayLike,
    angles: ArrayLike,
    centers: ArrayLike,
    headings: ArrayLike,
    length: ArrayLike,
    width: ArrayLike,
) -> FloatArray:
    """(R, B) matrix of distances along ray r (origins (R, 2), world-frame angles (R,)) to box b (centers
    (B, 2), headings (B,)): math.inf for a miss, 0 for a ray starting inside the box."""
    o = np.asarray(origins, dtype=np.float64).reshape(-1, 2)
    a = np.asarray(angles, dtype=np.float64).reshape(-1)
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    h = np.asarray(headings, dtype=np.float64).reshape(-1)
    return ray_box_distance(
        o[:, None, 0], o[:, None, 1], a[:, None],
        c[None, :, 0], c[None, :, 1], h[None, :],
        _per_box(length, h.shape), _per_box(width, h.shape),
    )  # fmt: skip


def _per_box(value: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    v = np.asarray(value, dtype=np.float64)
    return v if v.ndim == 0 else np.broadcast_to(v, shape)[None, :]


def box_penetration(
    center_a: ArrayLike,
    heading_a: float,
    center_b: ArrayLike,
    heading_b: float,
    length: float,
    width: float,
) -> float:
    """How deep two equal oriented boxes overlap (m): the smallest overlap of their projections over the four
    edge normals (separating-axis theorem), 0 when they are apart or only touch."""
    corners = box_corners(np.array([center_a, center_b], dtype=np.float64), [heading_a, heading_b], length, width)
    depth = math.inf
    for heading in (heading_a, heading_b):
        for axis in ((math.cos(heading), math.sin(heading)), (-math.sin(heading), math.cos(heading))):
            proj = corners @ np.asarray(axis)  # (2, 4)
            overlap = min(proj[0].max(), proj[1].max()) - max(proj[0].min(), proj[1].min())
            depth = min(depth, overlap)
    return max(depth, 0.0)
