"""The sensor phase on the spatial index: poses in, fiducial readings and laser ranges out.

What `World` computes with dense n x n matrices, computed from the pairs within range (`fallin.world.spatial`), with
noise drawn only for the readings that exist (`fallin.world.keyed_noise`). Visibility and laser ranges equal the dense
code's; the noise has the same distribution but other values, since it is keyed by (seed, tick, viewer id,
target id) rather than drawn from one generator stream.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fallin.agents.wire import Fiducial, LaserScan, Observation
from fallin.world import geometry, keyed_noise, occlusion, spatial
from fallin.world.scenario import BodyParams, SensorParams

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class FiducialReadings(NamedTuple):
    """The fiducial readings of one tick, sorted by (viewer, target) index: target is seen by viewer at
    `range` m (noisy, >= 0) and `bearing` rad (noisy, in the viewer's frame, wrapped to (-pi, pi])."""

    viewer: IntArray
    target: IntArray
    range: FloatArray
    bearing: FloatArray


def visible_pairs(
    positions: FloatArray,
    headings: FloatArray,
    sensors: SensorParams,
    body: BodyParams,
    near: spatial.Pairs | None = None,
) -> FiducialReadings:
    """The readings the fiducial finder takes, without noise (true range and bearing), sorted by (viewer,
    target): the pairs within range, inside the field of view and, with occlusion on, with no third body on
    the segment between the two centres. `near`, pairs within at least the range, saves the range query."""
    n = len(positions)
    if near is None or near.radius < sensors.fiducial_range:
        near = spatial.pairs_within(positions, sensors.fiducial_range)
    # Occlusion may look for blockers among all of `near`; the readings are the pairs within the range.
    in_range = spatial.within(near, sensors.fiducial_range)
    keep = np.ones(in_range.viewer.size, dtype=bool)
    if sensors.fiducial_fov < 2 * math.pi:
        keep &= np.abs(spatial.bearings(in_range, headings)) <= sensors.fiducial_fov / 2
    if sensors.occlusion and n >= 3:
        half = in_range.half
        # One test per unordered pair that either end wants to see: occlusion is symmetric.
        wanted = np.flatnonzero(keep[:half] | keep[half:])
        blocked = wanted[occlusion.occluded(positions, headings, in_range, wanted, body.length, body.width)]
        keep[blocked] = False
        keep[blocked + half] = False
    chosen = np.flatnonzero(keep)
    chosen = chosen[np.argsort(in_range.viewer[chosen] * n + in_range.target[chosen])]
    return FiducialReadings(
        in_range.viewer[chosen],
        in_range.target[chosen],
        in_range.dist[chosen],
        spatial.bearings(in_range, headings, chosen),
    )


def fiducials(
    positions: ArrayLike,
    headings: ArrayLike,
    ids: ArrayLike,
    tick: int,
    seed: int,
    sensors: SensorParams,
    body: BodyParams,
    near: spatial.Pairs | None = None,
) -> FiducialReadings:
    """Every fiducial reading of one tick. `ids` (robot ids, in [0, 2**31)) and (seed, tick) key the noise."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    heads = np.asarray(headings, dtype=np.float64).reshape(-1)
    robot_ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    if robot_ids.shape != heads.shape or len(pos) != heads.size:
        raise ValueError(f"need one position, heading and id per robot, got {len(pos)}, {heads.size}, {robot_ids.size}")
    true = visible_pairs(pos, heads, sensors, body, near)
    seen_by, seen = robot_ids[true.viewer], robot_ids[true.target]
    range_noise = keyed_noise.uniform_noise(seed, tick, seen_by, seen, keyed_noise.RANGE_STREAM, sensors.range_noise)
    bearing_noise = keyed_noise.uniform_noise(
        seed, tick, seen_by, seen, keyed_noise.BEARING_STREAM, sensors.bearing_noise
    )
    ranges = np.maximum(true.range + range_noise, 0.0)
    noisy_bearing = np.asarray(geometry.wrap_angle(true.bearing + bearing_noise))
    return FiducialReadings(true.viewer, true.target, ranges, noisy_bearing)


def laser(
    positions: ArrayLike,
    headings: ArrayLike,
    sensors: SensorParams,
    body: BodyParams,
    near: spatial.Pairs | None = None,
) -> FloatArray:
    """(n, laser_samples): every robot's laser ranges, math.inf beyond laser_range."""
    return spatial.laser_ranges(
        np.asarray(positions, dtype=np.float64).reshape(-1, 2),
        np.asarray(headings, dtype=np.float64).reshape(-1),
        sensors.laser_fov,
        sensors.laser_samples,
        sensors.laser_range,
        body.length,
        body.width,
        near,
    )


def closest_distance(positions: ArrayLike, near: spatial.Pairs | float) -> float:
    """The smallest centre-to-centre distance between two robots (math.inf with fewer than two): from `near`
    (pairs, or the radius to find them within) when it has any, else, every robot being farther than that
    from every other, from all pairs."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    if len(pos) < 2:
        return math.inf
    pairs = near if isinstance(near, spatial.Pairs) else spatial.pairs_within(pos, near)
    if pairs.dist.size == 0:
        pairs = spatial.pairs_within(pos, math.inf)
    return float(pairs.dist.min())


class SensorPhase(NamedTuple):
    observations: dict[int, Observation]  # by robot id
    closest: float  # the smallest centre-to-centre distance, for World.closest_approach


def sense(
    positions: ArrayLike,
    headings: ArrayLike,
    ids: tuple[int, ...],
    tick: int,
    t: float,
    seed: int,
    sensors: SensorParams,
    body: BodyParams,
) -> SensorPhase:
    """One tick's sensor phase: every robot's Observation, shaped as the dense phase shapes it (fiducials in
    index order, which is id order when `ids` ascend; the laser if the profile has one), from one range query
    shared by the fiducials, the laser and the closest distance."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    heads = np.asarray(headings, dtype=np.float64).reshape(-1)
    reach = math.hypot(body.length, body.width) / 2
    near = spatial.pairs_within(pos, max(sensors.fiducial_range, sensors.laser_range + reach if sensors.laser else 0))
    readings = fiducials(pos, heads, ids, tick, seed, sensors, body, near)
    # Each viewer's readings are one run of the sorted arrays.
    bounds = np.searchsorted(readings.viewer, np.arange(len(ids) + 1)).tolist()
    seen = np.asarray(ids, dtype=np.int64)[readings.target].tolist()
    ranges, bearing_list = readings.range.tolist(), readings.bearing.tolist()
    scans: list[LaserScan | None] = [None] * len(ids)
    if sensors.laser:
        angles, increment = spatial.laser_angles(sensors.laser_fov, sensors.laser_samples)
        angle_min, range_max = float(angles[0]), sensors.laser_range
        scans = [
            LaserScan(angle_min, increment, range_max, tuple(scan))
            for scan in laser(pos, heads, sensors, body, near).tolist()
        ]
    heading_list = np.asarray(geometry.wrap_angle(heads)).reshape(-1).tolist()
    y_list = pos[:, 1].tolist()
    result = {}
    for k, rid in enumerate(ids):
        lo, hi = bounds[k], bounds[k + 1]
        result[rid] = Observation(
            robot=rid,
            tick=tick,
            t=t,
            y=y_list[k],
            heading=heading_list[k],
            fiducials=tuple(map(Fiducial, seen[lo:hi], ranges[lo:hi], bearing_list[lo:hi])),
            laser=scans[k],
        )
    return SensorPhase(result, closest_distance(pos, near))
