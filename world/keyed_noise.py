"""Counter-based sensor noise: each reading's draw is a hash of (seed, tick, viewer id, target id, stream).

The dense sensors drew a full n x n matrix of noise every tick so that a reading's noise did not depend on what
else was seen. A keyed draw has the same property and costs only the readings that exist: the draw for robot 3
seeing robot 7 at tick 12 is the same whether or not robot 9 is seen, exists or moved.

The hash is SplitMix64's output function (Steele, Lea and Flood 2014; the seeding mixer of numpy's SeedSequence
family and of java.util.SplittableRandom) applied to a 64-bit counter, which is SplitMix64 itself jumped to that
counter. `tools/bench/sensors.py --noise` measures it against numpy's keyed Philox (one generator per reading).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

# Distinct from the controllers' streams (agents/controllers/paper.py) and from fallin.world.world.NOISE_STREAM's use.
KEYED_NOISE_STREAM = 0x5E_4504
RANGE_STREAM = 0
BEARING_STREAM = 1
_GAMMA = 0x9E3779B97F4A7C15
_MASK = (1 << 64) - 1
_ID_LIMIT = 1 << 31


def _mix(z: int) -> int:
    """SplitMix64's output function on a Python int (for the per-tick key)."""
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def _mix_array(z: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """SplitMix64's output function, element-wise on uint64 (multiplication wraps modulo 2**64)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def tick_key(seed: int, tick: int) -> int:
    """The 64-bit key of one tick of one run."""
    if seed < 0 or tick < 0:
        raise ValueError(f"seed and tick must be >= 0, got seed={seed}, tick={tick}")
    return _mix((_mix((seed ^ (KEYED_NOISE_STREAM << 32)) & _MASK) + tick * _GAMMA) & _MASK)


def keyed_uniform(seed: int, tick: int, viewer: ArrayLike, target: ArrayLike, stream: int) -> FloatArray:
    """Uniform draws in [0, 1), one per (viewer, target) element, keyed by (seed, tick, viewer, target, stream).

    Ids must lie in [0, 2**31); stream in {0, 1}."""
    shape = np.shape(viewer)
    v = np.asarray(viewer, dtype=np.int64).reshape(-1)  # 1-d: uint64 arrays wrap silently, scalars warn
    t = np.broadcast_to(np.asarray(target, dtype=np.int64), shape).reshape(-1)
    if v.size and (min(v.min(), t.min()) < 0 or max(v.max(), t.max()) >= _ID_LIMIT):
        low, high = min(v.min(), t.min()), max(v.max(), t.max())
        raise ValueError(f"robot ids for keyed noise must be in [0, 2**31), got ids from {low} to {high}")
    if stream not in (0, 1):
        raise ValueError(f"stream must be 0 or 1, got {stream}")
    counter = (v.astype(np.uint64) << np.uint64(32) | t.astype(np.uint64)) << np.uint64(1) | np.uint64(stream)
    z = _mix_array(np.uint64(tick_key(seed, tick)) + counter * np.uint64(_GAMMA))
    return ((z >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))).reshape(shape)


def uniform_noise(
    seed: int, tick: int, viewer: ArrayLike, target: ArrayLike, stream: int, half_width: float
) -> FloatArray:
    """Noise uniform on [-half_width, half_width) for each (viewer, target) reading; zeros when half_width is 0."""
    shape = np.shape(viewer)
    if half_width == 0.0:
        return np.zeros(shape)
    u = keyed_uniform(seed, tick, viewer, target, stream)
    return -half_width + (2.0 * half_width) * u


_PURPOSE_GAMMA = 0xD1B54A32D192ED03  # another odd 64-bit constant: purposes keep clear of the sensor streams


def keyed(seed: int, tick: int, robot: ArrayLike, purpose: int, index: ArrayLike = 0) -> FloatArray:
    """Uniform draws in [0, 1), one per (robot, index) element, keyed by (seed, robot, tick, purpose, index): the
    error models' draws (`fallin.world.field`). A draw made once per robot uses tick 0. `purpose` is a small int >= 0
    naming what the draw is for; index (e.g. a beam, or a target robot) in [0, 2**32)."""
    shape = np.broadcast_shapes(np.shape(robot), np.shape(index))
    r = np.broadcast_to(np.asarray(robot, dtype=np.int64), shape).reshape(-1)
    i = np.broadcast_to(np.asarray(index, dtype=np.int64), shape).reshape(-1)
    if r.size and (r.min() < 0 or r.max() >= _ID_LIMIT or i.min() < 0 or i.max() >= 1 << 32):
        raise ValueError("keyed: robot ids must be in [0, 2**31) and indices in [0, 2**32)")
    if purpose < 0:
        raise ValueError(f"keyed: purpose must be >= 0, got {purpose}")
    key = _mix((tick_key(seed, tick) ^ ((purpose + 1) * _PURPOSE_GAMMA)) & _MASK)
    counter = r.astype(np.uint64) << np.uint64(32) | i.astype(np.uint64)
    z = _mix_array(np.uint64(key) + counter * np.uint64(_GAMMA))
    return ((z >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))).reshape(shape)


def keyed_normal(seed: int, tick: int, robot: ArrayLike, purpose: int, index: ArrayLike = 0) -> FloatArray:
    """Standard normal draws keyed as `keyed` (Box-Muller on purposes 2 purpose and 2 purpose + 1)."""
    u = keyed(seed, tick, robot, 2 * purpose, index)
    v = keyed(seed, tick, robot, 2 * purpose + 1, index)
    return np.sqrt(-2.0 * np.log1p(-u)) * np.cos(2.0 * np.pi * v)
