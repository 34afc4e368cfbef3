"""fallin.world.keyed_noise: the keyed draws have the dense draws' distribution, and a reading's noise depends on its
own (seed, tick, viewer, target) only. Seeds are fixed, so every bound below is checked on one sample; each is
set several standard errors wide, so a change of seed would not trip it either."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fallin.world import indexed_sensors, keyed_noise
from fallin.world.scenario import BodyParams, SensorParams

HALF = 0.015


def keyed_sample(seed: int = 1, tick: int = 7) -> np.ndarray:
    viewer, target = np.meshgrid(np.arange(1, 501), np.arange(1, 401), indexing="ij")
    return keyed_noise.uniform_noise(seed, tick, viewer.ravel(), target.ravel(), keyed_noise.RANGE_STREAM, HALF)


def dense_sample(size: int, seed: int = 1) -> np.ndarray:
    """What the dense sensors draw: uniform noise from one numpy generator stream (World seeds its stream from
    (seed, fallin.world.sensors.NOISE_STREAM) = (seed, 0x5E4503))."""
    return np.random.default_rng(np.random.SeedSequence([seed, 0x5E_4503])).uniform(-HALF, HALF, size=size)


def ks_uniform(sample: np.ndarray) -> float:
    u = np.sort((sample + HALF) / (2 * HALF))
    k = np.arange(1, u.size + 1) / u.size
    return float(max(np.max(k - u), np.max(u - (k - 1 / u.size))))


def ks_two(a: np.ndarray, b: np.ndarray) -> float:
    grid = np.sort(np.concatenate([a, b]))
    cdf_a = np.searchsorted(np.sort(a), grid, side="right") / a.size
    cdf_b = np.searchsorted(np.sort(b), grid, side="right") / b.size
    return float(np.max(np.abs(cdf_a - cdf_b)))


def test_same_distribution_as_the_dense_draws() -> None:
    keyed = keyed_sample()
    dense = dense_sample(keyed.size)
    n = keyed.size  # 200,000
    for sample in (keyed, dense):
        assert sample.min() >= -HALF and sample.max() < HALF
        assert abs(sample.mean()) < 5 * HALF / math.sqrt(3 * n)  # 5 standard errors
        assert sample.var() == pytest.approx(HALF**2 / 3, rel=0.01)  # 15 standard errors
        assert ks_uniform(sample) < 2.7 / math.sqrt(n)  # the KS bound at p = 1e-6
    assert ks_two(keyed, dense) < 2.7 * math.sqrt(2 / n)
    # Spread across the whole interval, not just inside it: every one of 100 bins near its expected count.
    counts = np.histogram(keyed, bins=100, range=(-HALF, HALF))[0]
    assert np.all(np.abs(counts - n / 100) < 6 * math.sqrt(n / 100))


def test_streams_ticks_seeds_and_directions_are_uncorrelated() -> None:
    viewer, target = np.meshgrid(np.arange(1, 301), np.arange(1, 301), indexing="ij")
    v, t = viewer.ravel(), target.ravel()
    draws = {
        "range": keyed_noise.keyed_uniform(1, 7, v, t, 0),
        "bearing": keyed_noise.keyed_uniform(1, 7, v, t, 1),
        "next tick": keyed_noise.keyed_uniform(1, 8, v, t, 0),
        "other seed": keyed_noise.keyed_uniform(2, 7, v, t, 0),
        "reversed": keyed_noise.keyed_uniform(1, 7, t, v, 0),
        "next target": keyed_noise.keyed_uniform(1, 7, v, t + 1, 0),
    }
    bound = 5 / math.sqrt(v.size)  # 5 standard errors of a correlation of independent draws
    base = draws.pop("range")
    for name, other in draws.items():
        assert abs(np.corrcoef(base, other)[0, 1]) < bound, name


def test_draws_are_a_function_of_the_key_only() -> None:
    v, t = np.array([3, 3, 9]), np.array([7, 8, 7])
    alone = keyed_noise.keyed_uniform(5, 12, v[:1], t[:1], 0)
    together = keyed_noise.keyed_uniform(5, 12, v, t, 0)
    assert together[0] == alone[0]
    assert together.tolist() == keyed_noise.keyed_uniform(5, 12, v, t, 0).tolist()
    assert np.unique(together).size == 3


def test_a_readings_noise_does_not_depend_on_what_else_is_seen() -> None:
    """Adding a robot, out of range or in range and seen by everyone, leaves every other reading as it was."""
    sensors, body = SensorParams(), BodyParams()
    rng = np.random.default_rng(3)
    n = 80
    pos = np.c_[rng.permutation(n) * 1.0, rng.normal(0, 2, n)]
    head = rng.uniform(-math.pi, math.pi, n)
    ids = np.arange(1, n + 1)

    def readings(extra: tuple[float, float] | None) -> dict[tuple[int, int], tuple[float, float]]:
        p, h, i = pos, head, ids
        if extra is not None:
            p, h, i = np.vstack([pos, extra]), np.append(head, 0.0), np.append(ids, 999)
        got = indexed_sensors.fiducials(p, h, i, 41, 1, sensors, body)
        return {
            (int(i[a]), int(i[b])): (r, br)
            for a, b, r, br in zip(got.viewer, got.target, got.range.tolist(), got.bearing.tolist(), strict=True)
        }

    before = readings(None)
    far = readings((5000.0, 0.0))
    seen_by_all = readings((40.0, 45.0))  # above the swarm: in range of most, hiding nobody
    assert len(before) > 10 * n
    assert far == before
    new = {key for key in seen_by_all if 999 in key}
    assert len(new) > n
    assert {key: value for key, value in seen_by_all.items() if key not in new} == before


def test_bad_keys_are_clear_errors() -> None:
    with pytest.raises(ValueError, match=r"\[0, 2\*\*31\)"):
        keyed_noise.keyed_uniform(1, 0, [-1], [2], 0)
    with pytest.raises(ValueError, match=r"\[0, 2\*\*31\)"):
        keyed_noise.keyed_uniform(1, 0, [1], [2**31], 0)
    with pytest.raises(ValueError, match="stream"):
        keyed_noise.keyed_uniform(1, 0, [1], [2], 2)
    with pytest.raises(ValueError, match="seed and tick"):
        keyed_noise.keyed_uniform(-1, 0, [1], [2], 0)
    assert keyed_noise.uniform_noise(1, 0, [1, 2], [2, 1], 0, 0.0).tolist() == [0.0, 0.0]
