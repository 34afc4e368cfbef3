"""The indexed sensors (fallin.world.spatial, fallin.world.occlusion, fallin.world.indexed_sensors) against the dense
all-pairs computation as the oracle, on random layouts: clusters of overlapping bodies, lines of touching bodies, robots
at exactly the range, spread swarms large enough for the grid, n = 1 and 2; and against World itself."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fallin.agents.wire import Command
from fallin.world import geometry, indexed_sensors, spatial
from fallin.world.scenario import BodyParams, SensorParams, from_dict
from fallin.world.sensors import DenseSensors
from fallin.world.world import World

BODY = BodyParams()


def dense_visible(pos: np.ndarray, head: np.ndarray, sensors: SensorParams, body: BodyParams) -> set[tuple[int, int]]:
    """The dense sensor phase's visibility, all pairs against all bodies: range, field of view, then for each
    pair either end wants the bounding-box cull and the exact segment test against every third body."""
    n = len(pos)
    x, y = pos[:, 0], pos[:, 1]
    dx, dy = x[None, :] - x[:, None], y[None, :] - y[:, None]
    bearing = geometry.wrap_angle(np.arctan2(dy, dx) - head[:, None])
    visible = ~np.eye(n, dtype=bool) & (np.hypot(dx, dy) <= sensors.fiducial_range)
    if sensors.fiducial_fov < 2 * math.pi:
        visible &= np.abs(bearing) <= sensors.fiducial_fov / 2
    if sensors.occlusion and n >= 3:
        a, b = np.nonzero(np.triu(visible | visible.T, 1))
        cos, sin = np.abs(np.cos(head)), np.abs(np.sin(head))
        ex = body.length / 2 * cos + body.width / 2 * sin
        ey = body.length / 2 * sin + body.width / 2 * cos
        cull = (
            ((x - ex)[None, :] <= np.maximum(x[a], x[b])[:, None])
            & ((x + ex)[None, :] >= np.minimum(x[a], x[b])[:, None])
            & ((y - ey)[None, :] <= np.maximum(y[a], y[b])[:, None])
            & ((y + ey)[None, :] >= np.minimum(y[a], y[b])[:, None])
        )
        hit = geometry.segments_boxes_matrix(pos[a], pos[b], pos, head, body.length, body.width) & cull
        hit[np.arange(a.size), a] = False
        hit[np.arange(a.size), b] = False
        blocked = hit.any(axis=1)
        visible[a[blocked], b[blocked]] = False
        visible[b[blocked], a[blocked]] = False
    return set(zip(*(v.tolist() for v in np.nonzero(visible)), strict=True))


def dense_laser(pos: np.ndarray, head: np.ndarray, sensors: SensorParams, body: BodyParams) -> np.ndarray:
    """Every beam of every robot against every other body."""
    n = len(pos)
    angles, _ = spatial.laser_angles(sensors.laser_fov, sensors.laser_samples)
    ranges = np.full((n, angles.size), np.inf)
    for k in range(n):
        others = np.delete(np.arange(n), k)
        if others.size:
            origins = np.repeat(pos[k : k + 1], angles.size, axis=0)
            ranges[k] = geometry.rays_boxes_matrix(
                origins, head[k] + angles, pos[others], head[others], body.length, body.width
            ).min(axis=1)
    ranges[ranges > sensors.laser_range] = np.inf
    return ranges


def layout(kind: str, n: int, seed: int, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Poses of n robots: a cluster of overlapping bodies, a line of touching ones, a lattice of touching ones,
    robots spaced at exactly `scale` m (the range), or a swarm spread about a line as a lifelike run spreads it."""
    rng = np.random.default_rng(seed)
    if kind == "cluster":
        return rng.uniform(0, scale, (n, 2)), rng.uniform(-4, 4, n)
    if kind == "touching":  # heading 90 degrees: bodies 0.38 m wide along x, edge to edge
        return np.c_[rng.permutation(n) * BODY.width, np.full(n, 0.01)], np.full(n, math.pi / 2)
    if kind == "lattice":  # heading 0: boxes edge to edge and corner to corner, segments through corners
        side = math.ceil(math.sqrt(n))
        cells = rng.permutation(side**2)[:n]
        return np.c_[(cells % side) * BODY.length, (cells // side) * BODY.width], np.zeros(n)
    if kind == "at_range":
        return np.c_[rng.permutation(n) * scale, rng.integers(0, 2, n) * scale], rng.uniform(-4, 4, n)
    return np.c_[rng.permutation(n) + rng.normal(0, 0.2, n), rng.normal(0, scale, n)], rng.uniform(-4, 4, n)


def check(pos: np.ndarray, head: np.ndarray, sensors: SensorParams) -> None:
    got = indexed_sensors.visible_pairs(pos, head, sensors, BODY)
    assert set(zip(got.viewer.tolist(), got.target.tolist(), strict=True)) == dense_visible(pos, head, sensors, BODY)
    order = got.viewer * max(len(pos), 1) + got.target
    assert np.all(np.diff(order) > 0), "readings sorted by (viewer, target)"
    if got.viewer.size:
        # Contiguous, as in the dense matrices: numpy's vector loops and its strided ones can differ by an ulp.
        dx = pos[got.target, 0] - pos[got.viewer, 0]
        dy = pos[got.target, 1] - pos[got.viewer, 1]
        assert got.range.tolist() == np.hypot(dx, dy).tolist()
        expected = geometry.wrap_angle(np.arctan2(dy, dx) - head[got.viewer])
        assert got.bearing.tolist() == np.asarray(expected).tolist()
    if sensors.laser:
        laser = indexed_sensors.laser(pos, head, sensors, BODY)
        np.testing.assert_allclose(laser, dense_laser(pos, head, sensors, BODY), rtol=0, atol=1e-12)


SENSORS = st.builds(
    SensorParams,
    fiducial_range=st.sampled_from([3.0, 6.0, 50.0, math.inf]),
    fiducial_fov=st.sampled_from([2 * math.pi, 2.0]),
    range_noise=st.just(0.0),
    bearing_noise=st.just(0.0),
    occlusion=st.booleans(),
    laser=st.booleans(),
    laser_range=st.sampled_from([2.0, 8.0]),
    laser_samples=st.sampled_from([180, 37]),
    laser_fov=st.sampled_from([math.pi, 2 * math.pi]),
)


@settings(max_examples=60)
@given(
    kind=st.sampled_from(["cluster", "touching", "lattice", "at_range", "spread"]),
    n=st.integers(1, 130),
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([0.5, 3.0, 6.0]),
    sensors=SENSORS,
)
def test_indexed_sensors_equal_dense_on_random_layouts(
    kind: str, n: int, seed: int, scale: float, sensors: SensorParams
) -> None:
    if kind == "at_range":
        sensors = dataclasses.replace(sensors, fiducial_range=scale)
    pos, head = layout(kind, n, seed, scale)
    check(pos, head, sensors)


@pytest.mark.parametrize("kind", ["spread", "touching", "cluster", "lattice"])
def test_lifelike_swarm_of_300_equals_dense(kind: str) -> None:
    """Big enough for every stage of the occlusion search: long segments, the range shell, short segments."""
    pos, head = layout(kind, 300, 11, {"spread": 3.0, "touching": 0.0, "cluster": 12.0, "lattice": 0.0}[kind])
    check(pos, head, SensorParams(range_noise=0.0, bearing_noise=0.0))


@pytest.mark.parametrize("n", [1, 2])
def test_one_and_two_robots(n: int) -> None:
    pos, head = np.array([[0.0, 0.0], [1.0, 0.0]])[:n], np.array([0.0, 1.0])[:n]
    sensors = SensorParams(range_noise=0.0, bearing_noise=0.0)
    check(pos, head, sensors)
    got = indexed_sensors.visible_pairs(pos, head, sensors, BODY)
    assert got.viewer.tolist() == ([0, 1] if n == 2 else [])
    assert indexed_sensors.closest_distance(pos, 50.0) == (1.0 if n == 2 else math.inf)


def test_pairs_exactly_at_the_range_are_in() -> None:
    n = 200
    pos = np.c_[np.arange(n) * 6.0, np.zeros(n)]
    pairs = spatial.pairs_within(pos, 6.0)
    assert sorted(zip(pairs.viewer.tolist(), pairs.target.tolist(), strict=True)) == sorted(
        [(k, k + 1) for k in range(n - 1)] + [(k + 1, k) for k in range(n - 1)]
    )
    assert set(pairs.dist.tolist()) == {6.0}


def test_pairs_come_once_with_their_reverses() -> None:
    pos, _ = layout("spread", 500, 3, 4.0)
    pairs = spatial.pairs_within(pos, 10.0)
    half = pairs.half
    assert np.array_equal(pairs.viewer[:half], pairs.target[half:])
    assert np.all(pairs.viewer[:half] < pairs.target[:half])
    codes = pairs.viewer * 500 + pairs.target
    assert np.unique(codes).size == codes.size
    dense = np.hypot(*(pos[None, :, :] - pos[:, None, :]).transpose(2, 0, 1))
    np.fill_diagonal(dense, np.inf)
    assert codes.size == int((dense <= 10.0).sum())
    assert pairs.dist.tolist() == dense[pairs.viewer, pairs.target].tolist()


def test_tiny_range_over_a_wide_world() -> None:
    """A range of 0 over 10 km: the grid stays small enough for its keys, and finds the coincident pair."""
    pos = np.c_[np.linspace(0, 1e4, 300), np.linspace(0, 1e4, 300)]
    pos[7] = pos[8]
    pairs = spatial.pairs_within(pos, 0.0)
    assert sorted(zip(pairs.viewer.tolist(), pairs.target.tolist(), strict=True)) == [(7, 8), (8, 7)]


def test_closest_distance_beyond_the_range() -> None:
    pos = np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 70.0]])
    assert indexed_sensors.closest_distance(pos, 50.0) == 70.0


def test_bad_input_is_a_clear_error() -> None:
    sensors = SensorParams()
    with pytest.raises(ValueError, match="finite"):
        spatial.pairs_within(np.array([[0.0, 0.0], [math.nan, 1.0]]), 5.0)
    with pytest.raises(ValueError, match="one position, heading and id"):
        indexed_sensors.fiducials(np.zeros((3, 2)), np.zeros(3), [1, 2], 0, 1, sensors, BODY)


def test_equals_the_world_on_a_driven_swarm() -> None:
    """The real dense sensor phase (World, noise off) against the indexed one on the poses World reports."""
    rng = np.random.default_rng(5)
    n = 70
    quiet = {"range_noise": 0.0, "bearing_noise": 0.0, "fiducial_range": 6.0}
    robots = [{"id": k + 1, "x": float(x), "heading": 90.0} for k, x in enumerate(rng.permutation(n) * 0.7)]
    scenario = from_dict({"profile": "lifelike", "seed": 1, "robots": robots, "sensors": quiet})
    world = World(scenario, sensors=DenseSensors)  # the oracle
    sensors, body = scenario.profile.sensors, scenario.profile.body
    for _ in range(10):
        world.step(
            {
                rid: Command(rid, world.tick, linear=float(rng.uniform(-1, 1)), angular=float(rng.uniform(-1.7, 1.7)))
                for rid in world.robot_ids
            }
        )
    robots_now = world.state().robots
    pos = np.array([[r.x, r.y] for r in robots_now])
    head = np.array([r.heading for r in robots_now])
    ids = tuple(r.id for r in robots_now)
    phase = indexed_sensors.sense(pos, head, ids, world.tick, world.t, 1, sensors, body)
    mine, theirs = phase.observations, world.observe()
    closest = min(np.hypot(*(pos[i] - pos[j])) for i in range(n) for j in range(i))
    assert phase.closest == pytest.approx(closest, abs=1e-12)
    assert sum(len(o.fiducials) for o in theirs.values()) > n  # the swarm sees something
    for rid in ids:
        a, b = theirs[rid], mine[rid]
        assert (a.robot, a.tick, a.t, a.y, a.heading) == (b.robot, b.tick, b.t, b.y, b.heading)
        assert [f.id for f in a.fiducials] == [f.id for f in b.fiducials]
        # World turns its bodies by unwrapped angles; the state reports them wrapped, a few ulps off.
        np.testing.assert_allclose([f.range for f in a.fiducials], [f.range for f in b.fiducials], atol=1e-12)
        np.testing.assert_allclose([f.bearing for f in a.fiducials], [f.bearing for f in b.fiducials], atol=1e-9)
        assert (a.laser.angle_min, a.laser.angle_increment, a.laser.range_max) == (
            b.laser.angle_min,
            b.laser.angle_increment,
            b.laser.range_max,
        )
        np.testing.assert_allclose(a.laser.ranges, b.laser.ranges, rtol=0, atol=1e-9)


def test_kernels_give_geometrys_floats() -> None:
    """The indexed kernels look cosines up instead of computing them again; the floats must not change."""
    from fallin.world import occlusion

    rng = np.random.default_rng(9)
    n = 400
    pos, head = rng.uniform(-5, 5, (n, 2)), rng.uniform(-7, 7, n)
    v, t = rng.integers(0, n, 5000), rng.integers(0, n, 5000)
    angle = rng.uniform(-7, 7, 5000)
    rays = spatial._ray_hits(pos, np.cos(head), np.sin(head), v, angle, t, BODY.length, BODY.width)
    expected = geometry.ray_box_distance(
        pos[v, 0], pos[v, 1], angle, pos[t, 0], pos[t, 1], head[t], BODY.length, BODY.width
    )
    assert np.isfinite(rays).sum() > 100
    assert rays.tolist() == expected.tolist()
    m = rng.integers(0, n, 5000)
    bodies = occlusion._bodies(pos, head, BODY.length, BODY.width)
    hits = occlusion._segment_hits(bodies, v, t, m)
    expected_hits = geometry.segment_hits_box(
        pos[v, 0], pos[v, 1], pos[t, 0], pos[t, 1], pos[m, 0], pos[m, 1], head[m], BODY.length, BODY.width
    )
    assert hits.sum() > 100
    assert hits.tolist() == expected_hits.tolist()
