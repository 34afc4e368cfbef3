"""fallin.world.geometry against numbers worked out by hand.

The reference box is centred on the origin, heading 0, 2 m long (x in [-1, 1]) and 1 m wide (y in [-0.5, 0.5]).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fallin.world import geometry as g

L, W = 2.0, 1.0


def seg(x0: float, y0: float, x1: float, y1: float, cx: float = 0.0, cy: float = 0.0, h: float = 0.0) -> bool:
    return bool(g.segment_hits_box(x0, y0, x1, y1, cx, cy, h, L, W))


def ray(ox: float, oy: float, angle: float, cx: float = 0.0, cy: float = 0.0, h: float = 0.0) -> float:
    return float(g.ray_box_distance(ox, oy, angle, cx, cy, h, L, W))


# ------------------------------------------------------------------ angles


@pytest.mark.parametrize(
    ("angle", "expected"),
    [
        (0.0, 0.0),
        (0.5, 0.5),
        (-0.5, -0.5),
        (math.pi, math.pi),
        (-math.pi, math.pi),  # the interval is (-pi, pi]
        (3 * math.pi, math.pi),
        (-3 * math.pi, math.pi),
        (2 * math.pi + 0.25, 0.25),
        (-2 * math.pi - 0.25, -0.25),
        (math.pi + 0.5, -math.pi + 0.5),
    ],
)
def test_wrap_angle_scalar(angle: float, expected: float) -> None:
    wrapped = g.wrap_angle(angle)
    assert isinstance(wrapped, float)
    assert wrapped == pytest.approx(expected, abs=1e-12)
    assert -math.pi < wrapped <= math.pi


def test_wrap_angle_array_matches_scalar() -> None:
    angles = np.array([0.0, math.pi, -math.pi, 7.0, -7.0, 100.0, -1e-300])
    wrapped = g.wrap_angle(angles)
    assert isinstance(wrapped, np.ndarray) and wrapped.shape == angles.shape
    assert np.all((wrapped > -math.pi) & (wrapped <= math.pi))
    assert wrapped.tolist() == [g.wrap_angle(float(a)) for a in angles]


# ------------------------------------------------------------------ corners


def test_box_corners_axis_aligned_and_rotated() -> None:
    corners = g.box_corners([[0.0, 0.0], [5.0, 1.0]], [0.0, math.pi / 2], L, W)
    assert corners.shape == (2, 4, 2)
    # front-right, front-left, rear-left, rear-right (counter-clockwise)
    np.testing.assert_allclose(corners[0], [[1, -0.5], [1, 0.5], [-1, 0.5], [-1, -0.5]], atol=1e-15)
    # Heading 90 degrees: the front is +y, the right is +x.
    np.testing.assert_allclose(corners[1], [[5.5, 2], [4.5, 2], [4.5, 0], [5.5, 0]], atol=1e-15)


# ------------------------------------------------------------------ segments


def test_segment_through_box() -> None:
    assert seg(-3, 0, 3, 0)
    assert seg(0, -3, 0, 3)
    assert seg(-3, -3, 3, 3)  # the diagonal
    assert seg(3, 0.4, -3, 0.4)  # direction does not matter


def test_segment_beside_box() -> None:
    assert not seg(-3, 1, 3, 1)  # parallel, 0.5 m above the top face
    assert not seg(-3, 0, -1.5, 0)  # pointing at the box but stops 0.5 m short
    assert not seg(2, -3, 2, 3)  # vertical, right of the box
    assert not seg(0, 1.6, 1.6, 0)  # x + y = 1.6 passes 0.1 m beyond the corner (1, 0.5)


def test_segment_touching_corner_or_edge_counts() -> None:
    # x + y = 1.5 meets the box only at its corner (1, 0.5): the box is closed, so it counts.
    assert seg(0, 1.5, 2, -0.5)
    # Running along the top face.
    assert seg(-3, 0.5, 3, 0.5)
    # Ending exactly on the left face.
    assert seg(-3, 0, -1, 0)


def test_segment_inside_box_and_zero_length() -> None:
    assert seg(-0.5, 0, 0.5, 0)  # wholly inside
    assert seg(0.2, 0.1, 0.2, 0.1)  # a point inside
    assert seg(1.0, 0.5, 1.0, 0.5)  # a point on the corner
    assert not seg(3, 3, 3, 3)  # a point outside


def test_segment_rotated_box() -> None:
    # Box at (5, 0) heading 90 degrees: x in [4.5, 5.5], y in [-1, 1].
    assert seg(4.6, 1.5, 4.6, 0.9, 5, 0, math.pi / 2)
    assert not seg(5, 1.5, 5, 3, 5, 0, math.pi / 2)
    assert not seg(4, -3, 4, 3, 5, 0, math.pi / 2)
    assert seg(4, 0.9, 6, 0.9, 5, 0, math.pi / 2)
    # Heading 45 degrees at the origin: the corner (1, 0.5) rotated sits at (0.3536, 1.0607).
    assert seg(-3, 1.0, 3, 1.0, 0, 0, math.pi / 4)
    assert not seg(-3, 1.1, 3, 1.1, 0, 0, math.pi / 4)


def test_segments_boxes_matrix() -> None:
    starts = [[-3, 0], [-3, 0.9], [4.6, 1.5]]
    ends = [[3, 0], [6, 0.9], [4.6, 0.9]]
    hits = g.segments_boxes_matrix(starts, ends, [[0, 0], [5, 0]], [0, math.pi / 2], L, W)
    assert hits.dtype == bool and hits.shape == (3, 2)
    assert hits.tolist() == [[True, False], [False, True], [False, True]]


# ------------------------------------------------------------------ rays


def test_ray_hits_face_at_known_distance() -> None:
    assert ray(-5, 0, 0.0) == pytest.approx(4.0, abs=1e-12)  # the left face x = -1
    assert ray(-5, 0.2, 0.0) == pytest.approx(4.0, abs=1e-12)
    assert ray(0, 3, -math.pi / 2) == pytest.approx(2.5, abs=1e-12)  # down onto the top face y = 0.5
    # Along y = x from (-2, -2): enters through the bottom face at (-0.5, -0.5), 1.5 * sqrt 2 away.
    assert ray(-2, -2, math.pi / 4) == pytest.approx(1.5 * math.sqrt(2), abs=1e-12)
    # A rotated box: at (3, 0) heading 90 degrees its near face is x = 2.5.
    assert ray(0, 0, 0.0, 3, 0, math.pi / 2) == pytest.approx(2.5, abs=1e-12)


def test_ray_missing() -> None:
    assert ray(-5, 2, 0.0) == math.inf  # passes above
    assert ray(-5, 0, math.pi) == math.inf  # points away
    assert ray(-5, 0, math.pi / 2) == math.inf  # crosses y = 0 never
    assert ray(5, 5, math.pi / 4) == math.inf


def test_ray_from_inside_reads_zero() -> None:
    assert ray(0, 0, 0.3) == 0.0
    assert ray(0.9, -0.4, math.pi) == 0.0
    assert ray(1.0, 0.0, 0.0) == 0.0  # on the face


def test_rays_boxes_matrix_takes_nearest_per_box() -> None:
    distances = g.rays_boxes_matrix([[-5, 0], [-5, 0], [0, 0]], [0.0, math.pi, 0.0], [[0, 0], [5, 0]], [0, 0], L, W)
    assert distances.shape == (3, 2)
    np.testing.assert_allclose(distances[0], [4.0, 9.0])
    assert distances[1].tolist() == [math.inf, math.inf]
    np.testing.assert_allclose(distances[2], [0.0, 4.0])


# ------------------------------------------------------------------ penetration


def test_box_penetration() -> None:
    assert g.box_penetration((0, 0), 0.0, (1.9, 0), 0.0, L, W) == pytest.approx(0.1)
    assert g.box_penetration((0, 0), 0.0, (0, 0.8), 0.0, L, W) == pytest.approx(0.2)
    assert g.box_penetration((0, 0), 0.0, (2.0, 0), 0.0, L, W) == 0.0  # touching
    assert g.box_penetration((0, 0), 0.0, (3.0, 0), 0.0, L, W) == 0.0
    # Crossed boxes: the second stands on end at (1.2, 0), x in [0.7, 1.7]: 0.3 m along x.
    assert g.box_penetration((0, 0), 0.0, (1.2, 0), math.pi / 2, L, W) == pytest.approx(0.3)
