"""The error models of `fallin.world.errors`, applied to the world's phases: the commands the bodies follow, the
odometry each base reports, the laser, the fiducials, and the time each robot sees.

`FieldErrors` holds each robot's fixed draws (made once, keyed by (seed, robot, purpose) at tick 0) and its
odometry estimate; everything else is drawn per tick, keyed by (seed, robot, tick, purpose[, beam or target]),
so that the same run gives the same floats in one process or across many (`fallin.world.keyed_noise.keyed`).

The odometry dead-reckons the true motion of each tick, as Stage's position model does in its "odom" mode
(libstage/model_position.cc:501-513), with Stage's per-robot scale errors on the distance and the angle it
counts, plus optional per-tick noise. Stage rotates each step by the heading after it; here the step is rotated
by the estimate's mid-tick heading, so that with no error the estimate is the truth (to rounding).
"""

from __future__ import annotations

import math

import msgspec
import numpy as np

from fallin.agents.wire import Fiducial, LaserScan, Observation, Odometry
from fallin.world.errors import ErrorParams
from fallin.world.keyed_noise import keyed, keyed_normal

# Purposes of uniform draws (`keyed`), and of normal ones (`keyed_normal`, which takes 2p and 2p + 1).
SPEED_SCALE, TURN_SCALE, ODOM_X, ODOM_Y, ODOM_HEADING, LASER_BIAS, CLOCK_DRIFT = range(100, 107)
LASER_DROPOUT, FIDUCIAL_MISS, OBS_DROP, OBS_DELAY = range(110, 114)
SPEED_SLIP, TURN_SLIP, ODOM_LINEAR, ODOM_ANGULAR, LASER_NOISE, CLOCK_OFFSET = range(6)
CLOCK_CLIP = 4.0
"""A clock offset is clipped to +-CLOCK_CLIP sigma."""


def symmetric(u: np.ndarray, half_width: float) -> np.ndarray:
    """Uniform draws in [0, 1) as draws uniform in [-half_width, half_width)."""
    return (2.0 * u - 1.0) * half_width


class FieldErrors:
    """The errors of one world's robots (`ids`, in the world's order), drawn from `seed`."""

    def __init__(self, errors: ErrorParams, ids: tuple[int, ...], seed: int, pose: np.ndarray) -> None:
        self.errors, self.seed = errors, seed
        self.ids = np.asarray(ids, dtype=np.int64)
        e, once = errors, self._once
        self.speed_scale = symmetric(once(SPEED_SCALE), e.speed_scale)
        self.turn_scale = symmetric(once(TURN_SCALE), e.turn_scale)
        self.odom_scale = np.stack(
            [
                symmetric(once(ODOM_X), e.odom_error_x / 2),
                symmetric(once(ODOM_Y), e.odom_error_y / 2),
                symmetric(once(ODOM_HEADING), e.odom_error_heading / 2),
            ]
        )
        self.laser_bias = symmetric(once(LASER_BIAS), e.laser_bias)
        self.clock_drift = symmetric(once(CLOCK_DRIFT), e.clock_drift)
        offset = keyed_normal(seed, 0, self.ids, CLOCK_OFFSET) * e.clock_offset
        self.clock_offset = np.clip(offset, -CLOCK_CLIP * e.clock_offset, CLOCK_CLIP * e.clock_offset)
        # The odometry estimate: x from the start, y and the (unwrapped) heading as the world's.
        self.estimate = np.stack([np.zeros(len(ids)), pose[:, 1], pose[:, 2]])
        self._start_x = pose[:, 0].copy()
        self._exact = not (
            e.odom_error_x or e.odom_error_y or e.odom_error_heading or e.odom_noise_linear or e.odom_noise_angular
        )
        self.actuates = bool(e.speed_scale or e.turn_scale or e.speed_slip or e.turn_slip)
        """Whether the bodies follow anything but their commands (`actuate` is then needed)."""
        self._sensing = bool(e.laser_sigma or e.laser_bias or e.laser_dropout or e.fiducial_miss)
        self._clocks = bool(e.clock_offset or e.clock_drift)

    def _once(self, purpose: int) -> np.ndarray:
        return keyed(self.seed, 0, self.ids, purpose)

    def _normal(self, tick: int, purpose: int, sigma: float) -> np.ndarray | float:
        return keyed_normal(self.seed, tick, self.ids, purpose) * sigma if sigma else 0.0

    # ---------------------------------------------------------------- actuation

    def actuate(self, command: np.ndarray, tick: int) -> np.ndarray:
        """The velocities the bodies follow for `command` ((3, n): linear, lateral, angular rows) at `tick`."""
        e = self.errors
        linear = (1.0 + self.speed_scale) * (1.0 + self._normal(tick, SPEED_SLIP, e.speed_slip))
        angular = (1.0 + self.turn_scale) * (1.0 + self._normal(tick, TURN_SLIP, e.turn_slip))
        return command * np.stack([linear, linear, angular])

    # ---------------------------------------------------------------- odometry

    @property
    def exact(self) -> bool:
        """Whether the odometry has no error (then `count` needs no pose before the tick)."""
        return self._exact

    def count(self, before: np.ndarray | None, after: np.ndarray, tick: int) -> None:
        """Dead-reckon the true motion from pose `before` to `after` ((n, 3): x, y, unwrapped heading) of the
        tick that ends at `tick`."""
        e = self.errors
        if self._exact or before is None:  # what the sums below give, to rounding, at a fraction of the cost
            self.estimate = np.stack([after[:, 0] - self._start_x, after[:, 1], after[:, 2]])
            return
        dx, dy = after[:, 0] - before[:, 0], after[:, 1] - before[:, 1]
        turned = after[:, 2] - before[:, 2]
        middle = before[:, 2] + turned / 2
        cos, sin = np.cos(middle), np.sin(middle)
        forward, left = dx * cos + dy * sin, dy * cos - dx * sin
        forward = forward * (1.0 + self.odom_scale[0] + self._normal(tick, ODOM_LINEAR, e.odom_noise_linear))
        left = left * (1.0 + self.odom_scale[1])
        turned = turned * (1.0 + self.odom_scale[2] + self._normal(tick, ODOM_ANGULAR, e.odom_noise_angular))
        x, y, heading = self.estimate
        middle = heading + turned / 2
        cos, sin = np.cos(middle), np.sin(middle)
        self.estimate = np.stack([x + forward * cos - left * sin, y + forward * sin + left * cos, heading + turned])

    # ---------------------------------------------------------------- sensors and clocks

    def observe(self, observations: dict[int, Observation], tick: int, t: float) -> dict[int, Observation]:
        """The observations of `tick` as the robots' imperfect sensors and clocks give them."""
        e, ids = self.errors, self.ids.tolist()
        columns: dict[str, list] = {}
        if e.odometry:
            columns["odometry"] = list(map(Odometry, *(row.tolist() for row in self.estimate)))
        if e.localization == "odom":
            columns["y"] = self.estimate[1].tolist()
            columns["heading"] = np.arctan2(np.sin(self.estimate[2]), np.cos(self.estimate[2])).tolist()
        if self._clocks:
            columns["t"] = np.maximum(0.0, t * (1.0 + self.clock_drift) + self.clock_offset).tolist()
        if self._sensing:
            columns["laser"] = self._lasers([observations[rid].laser for rid in ids], tick)
            columns["fiducials"] = self._fiducials([observations[rid].fiducials for rid in ids], tick)
        if not columns:
            return observations
        names = tuple(columns)
        rows = zip(*columns.values(), strict=True)
        return {
            rid: msgspec.structs.replace(observations[rid], **dict(zip(names, row, strict=True)))
            for rid, row in zip(ids, rows, strict=True)
        }

    def _lasers(self, scans: list[LaserScan | None], tick: int) -> list[LaserScan | None]:
        e = self.errors
        if not (e.laser_sigma or e.laser_bias or e.laser_dropout) or scans[0] is None:
            return scans
        ranges = np.array([scan.ranges for scan in scans])  # type: ignore[union-attr]
        beams = np.arange(ranges.shape[1])[None, :]
        robots = self.ids[:, None]
        hit = np.isfinite(ranges)
        noisy = ranges + self.laser_bias[:, None]
        if e.laser_sigma:
            noisy = noisy + keyed_normal(self.seed, tick, robots, LASER_NOISE, beams) * e.laser_sigma
        if e.laser_dropout:
            hit &= keyed(self.seed, tick, robots, LASER_DROPOUT, beams) >= e.laser_dropout
        range_max = scans[0].range_max  # type: ignore[union-attr]
        noisy = np.where(hit & (noisy <= range_max), np.maximum(noisy, 0.0), math.inf)
        return [
            msgspec.structs.replace(scan, ranges=tuple(row)) for scan, row in zip(scans, noisy.tolist(), strict=True)
        ]

    def _fiducials(self, readings: list[tuple[Fiducial, ...]], tick: int) -> list[tuple[Fiducial, ...]]:
        miss = self.errors.fiducial_miss
        if not miss:
            return readings
        out = []
        for rid, seen in zip(self.ids.tolist(), readings, strict=True):
            if not seen:
                out.append(seen)
                continue
            draws = keyed(self.seed, tick, rid, FIDUCIAL_MISS, [f.id for f in seen]).tolist()
            out.append(tuple(f for f, u in zip(seen, draws, strict=True) if u >= miss))
        return out
