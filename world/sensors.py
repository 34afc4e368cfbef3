"""The sensors of every robot, computed from the true poses: a fiducial finder (range and bearing to each visible
robot, with noise and occlusion) and a laser range finder. Two implementations of one interface,
`observe(positions, headings, tick, t) -> SensorPhase` (poses in, every robot's Observation out):

* `Sensors`, what the world uses: the pairs within range from a spatial index (`fallin.world.indexed_sensors`, on
  `fallin.world.spatial` and `fallin.world.occlusion`), so its cost grows with the neighbours a robot has, not with n^2;
  noise is drawn only for the readings that exist, keyed by (seed, tick, viewer, target) (`fallin.world.keyed_noise`),
  so a reading's noise does not depend on what else is seen.
* `DenseSensors`, the oracle: the same readings from dense n x n matrices, with noise from one generator stream
  (two full n x n draws a tick). The tests check that both see the same robots and the same laser ranges, with
  noise of the same distribution; `fallin bench` runs both.

`fallin.world.geometry` holds the exact box and ray tests, and the brute-force oracles the tests compare against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fallin.agents.wire import Fiducial, LaserScan, Observation
from fallin.world import geometry, spatial
from fallin.world.indexed_sensors import SensorPhase, sense
from fallin.world.scenario import BodyParams, SensorParams

NOISE_STREAM = 0x5E_4503
"""DenseSensors' generator is seeded from SeedSequence([seed, NOISE_STREAM]); controllers use other streams."""


class Sensors:
    """The sensors of a team of identical bodies on the spatial index (see the module docstring)."""

    def __init__(self, params: SensorParams, body: BodyParams, ids: tuple[int, ...], seed: int) -> None:
        self.params, self.body, self.ids, self.seed = params, body, ids, seed

    def observe(self, positions: np.ndarray, headings: np.ndarray, tick: int, t: float) -> SensorPhase:
        return sense(positions, headings, self.ids, tick, t, self.seed, self.params, self.body)


@dataclass(frozen=True)
class Readings:
    """What every robot's sensors read in one tick, by robot index (the order of the poses)."""

    fiducials: tuple[tuple[Fiducial, ...], ...]
    lasers: tuple[LaserScan | None, ...]
    nearest: float
    """The smallest centre-to-centre distance between two robots (math.inf with fewer than two)."""


class DenseSensors:
    """The oracle: the same readings as `Sensors` from dense n x n matrices, with noise from one generator stream
    that always draws the same amount in the same order whatever is seen."""

    def __init__(self, params: SensorParams, body: BodyParams, ids: tuple[int, ...], seed: int) -> None:
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, NOISE_STREAM]))
        self.params = params
        self.body = body
        self.ids = ids
        samples = params.laser_samples
        self._laser_increment = params.laser_fov / (samples - 1)
        self._laser_angles = (
            -params.laser_fov / 2 + np.arange(samples) * self._laser_increment if params.laser else np.zeros(0)
        )
        self._half_diagonal = math.hypot(body.length, body.width) / 2

    def observe(self, positions: np.ndarray, headings: np.ndarray, tick: int, t: float) -> SensorPhase:
        readings = self.read(positions, headings)
        head_wrapped = geometry.wrap_angle(headings).tolist()
        y_list = positions[:, 1].tolist()
        observations = {
            rid: Observation(
                robot=rid,
                tick=tick,
                t=t,
                y=y_list[k],
                heading=head_wrapped[k],
                fiducials=readings.fiducials[k],
                laser=readings.lasers[k],
            )
            for k, rid in enumerate(self.ids)
        }
        return SensorPhase(observations, readings.nearest)

    def read(self, positions: np.ndarray, headings: np.ndarray) -> Readings:
        """The readings for robots at `positions` ((n, 2), m) with `headings` ((n,), rad)."""
        rng = self.rng
        params, n = self.params, len(self.ids)
        x, y = positions[:, 0], positions[:, 1]
        # [i, j]: robot j as seen from robot i.
        dx = x[None, :] - x[:, None]
        dy = y[None, :] - y[:, None]
        dist = np.hypot(dx, dy)
        bearing = geometry.wrap_angle(np.arctan2(dy, dx) - headings[:, None])
        off_diagonal = ~np.eye(n, dtype=bool)
        nearest = float(dist[off_diagonal].min()) if n >= 2 else math.inf

        visible = off_diagonal & (dist <= params.fiducial_range)
        if params.fiducial_fov < 2 * math.pi:
            visible &= np.abs(bearing) <= params.fiducial_fov / 2
        if params.occlusion and n >= 3:
            visible &= ~occlusion(positions, headings, visible, self.body)
        # Always draw a full matrix of noise, so a reading's noise does not depend on what else is seen.
        range_noise = rng.uniform(-params.range_noise, params.range_noise, size=(n, n))
        bearing_noise = rng.uniform(-params.bearing_noise, params.bearing_noise, size=(n, n))
        ranges = np.maximum(dist + range_noise, 0.0)
        bearings = geometry.wrap_angle(bearing + bearing_noise)

        rows, cols = np.nonzero(visible)  # row-major, so each robot's readings come sorted by index = by id
        readings: list[list[Fiducial]] = [[] for _ in range(n)]
        for i, j, r, b in zip(
            rows.tolist(), cols.tolist(), ranges[rows, cols].tolist(), bearings[rows, cols].tolist(), strict=True
        ):
            readings[i].append(Fiducial(self.ids[j], r, b))
        lasers: tuple[LaserScan | None, ...] = (None,) * n
        if params.laser:
            lasers = tuple(
                LaserScan(
                    angle_min=float(self._laser_angles[0]),
                    angle_increment=self._laser_increment,
                    range_max=params.laser_range,
                    ranges=tuple(scan),
                )
                for scan in self._laser(positions, headings, dist, bearing)
            )
        return Readings(tuple(tuple(r) for r in readings), lasers, nearest)

    def _laser(
        self, positions: np.ndarray, headings: np.ndarray, dist: np.ndarray, bearing: np.ndarray
    ) -> list[list[float]]:
        """Each robot's laser ranges: for every beam the distance from its centre to the nearest other body
        rectangle, math.inf beyond laser_range."""
        params, body = self.params, self.body
        n, samples = len(self.ids), params.laser_samples
        ranges = np.full((n, samples), np.inf)
        reach = self._half_diagonal
        near = (dist <= params.laser_range + reach) & ~np.eye(n, dtype=bool)
        viewer, target = np.nonzero(near)
        if viewer.size:
            pair, beam = spatial.candidate_beams(
                dist[viewer, target], bearing[viewer, target], self._laser_angles, self._laser_increment, reach
            )
            if beam.size:
                v, tg = viewer[pair], target[pair]
                hits = geometry.ray_box_distance(
                    positions[v, 0], positions[v, 1], headings[v] + self._laser_angles[beam],
                    positions[tg, 0], positions[tg, 1], headings[tg], body.length, body.width,
                )  # fmt: skip
                np.minimum.at(ranges, (v, beam), hits)
        ranges[ranges > params.laser_range] = np.inf
        return ranges.tolist()


def occlusion(positions: np.ndarray, headings: np.ndarray, wanted: np.ndarray, body: BodyParams) -> np.ndarray:
    """(n, n) matrix: True where the segment between the centres of i and j crosses a third body. Only the
    pairs in `wanted` (either way round) are tested; the test is symmetric."""
    n = len(headings)
    length, width = body.length, body.width
    first, second = np.nonzero(np.triu(wanted | wanted.T, 1))
    occluded = np.zeros((n, n), dtype=bool)
    if first.size == 0:
        return occluded
    # Cull with axis-aligned bounding boxes before the exact test.
    cos, sin = np.abs(np.cos(headings)), np.abs(np.sin(headings))
    ex = length / 2 * cos + width / 2 * sin
    ey = length / 2 * sin + width / 2 * cos
    x, y = positions[:, 0], positions[:, 1]
    sx0, sx1 = np.minimum(x[first], x[second]), np.maximum(x[first], x[second])
    sy0, sy1 = np.minimum(y[first], y[second]), np.maximum(y[first], y[second])
    candidate = (
        ((x - ex)[None, :] <= sx1[:, None])
        & ((x + ex)[None, :] >= sx0[:, None])
        & ((y - ey)[None, :] <= sy1[:, None])
        & ((y + ey)[None, :] >= sy0[:, None])
    )
    pairs = np.arange(first.size)
    candidate[pairs, first] = False
    candidate[pairs, second] = False
    seg, box = np.nonzero(candidate)
    if seg.size == 0:
        return occluded
    a, b = first[seg], second[seg]
    hit = geometry.segment_hits_box(x[a], y[a], x[b], y[b], x[box], y[box], headings[box], length, width)
    blocked = np.zeros(first.size, dtype=bool)
    blocked[seg[hit]] = True
    occluded[first[blocked], second[blocked]] = True
    occluded |= occluded.T
    return occluded
