"""The compiled kernels (fallin.world.kernels) against the numpy code they replace, kept as their oracles: the same
pairs with the same floats, the same visibility and the same laser ranges, bit for bit, on random layouts (lines,
crowds of overlapping bodies, lattices of touching ones, sparse worlds that make the grid grow)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fallin.world import kernels, occlusion, spatial

LENGTH, WIDTH = 0.44, 0.38


def layout(kind: str, n: int, seed: int, scale: float) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    heads = rng.uniform(-4, 4, n)
    if kind == "line":  # a lifelike line: 1 m apart, a little off the line
        return np.c_[rng.permutation(n) + rng.normal(0, 0.1, n), rng.normal(0, 0.05 * scale, n)], heads
    if kind == "exact_line":  # on one line exactly: every segment along an axis, blockers at its middle
        return np.c_[rng.permutation(n) * 1.0, np.zeros(n)], np.zeros(n)
    if kind == "lattice":  # boxes edge to edge and corner to corner
        side = math.ceil(math.sqrt(n))
        cells = rng.permutation(side**2)[:n]
        return np.c_[(cells % side) * LENGTH, (cells // side) * WIDTH], np.zeros(n)
    if kind == "sparse":  # clusters far apart: the grid grows its cells
        centres = rng.uniform(-1e5, 1e5, (4, 2))[rng.integers(0, 4, n)]
        return centres + rng.uniform(0, scale, (n, 2)), heads
    return rng.uniform(0, scale * math.sqrt(n), (n, 2)), heads  # a crowd, overlapping where scale is small


def pair_set(p: spatial.Pairs) -> set[tuple[int, int, float, float, float]]:
    return set(zip(*(a.tolist() for a in (p.viewer, p.target, p.dx, p.dy, p.dist)), strict=True))


LAYOUTS = dict(
    kind=st.sampled_from(["line", "exact_line", "lattice", "sparse", "crowd"]),
    n=st.integers(spatial.DENSE_BELOW, 260),
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([0.3, 1.0, 3.0]),
)


@settings(max_examples=40)
@given(radius=st.sampled_from([0.0, 0.5, 2.0, 8.33, 50.0]), **LAYOUTS)
def test_range_query_equals_numpy(kind: str, n: int, seed: int, scale: float, radius: float) -> None:
    pos, _ = layout(kind, n, seed, scale)
    got, want = spatial.pairs_within(pos, radius), spatial.pairs_within_numpy(pos, radius)
    assert pair_set(got) == pair_set(want)
    half = got.half
    assert np.array_equal(got.viewer[:half], got.target[half:]) and np.all(got.viewer[:half] < got.target[:half])
    assert got.viewer.dtype == want.viewer.dtype and got.dist.dtype == want.dist.dtype


@settings(max_examples=40)
@given(radius=st.sampled_from([1.5, 6.0, 50.0]), **LAYOUTS)
def test_occlusion_equals_numpy(kind: str, n: int, seed: int, scale: float, radius: float) -> None:
    pos, heads = layout(kind, n, seed, scale)
    near = spatial.pairs_within(pos, radius)
    which = np.arange(near.half)
    got = occlusion.occluded(pos, heads, near, which, LENGTH, WIDTH)
    want = occlusion.occluded_numpy(pos, heads, near, which, LENGTH, WIDTH)
    assert got.tolist() == want.tolist()


def libm_is_numpys() -> bool:
    """Whether numpy's float64 cos and sin are libm's here (they are on x86-64 without AVX-512, where numpy has
    no vector kernels of its own for them): then the laser's ranges are the oracle's to the last bit."""
    a = np.random.default_rng(0).uniform(-8, 8, 20_000)
    return np.cos(a).tolist() == [math.cos(v) for v in a.tolist()] and np.sin(a).tolist() == [
        math.sin(v) for v in a.tolist()
    ]


@settings(max_examples=40)
@given(
    laser_range=st.sampled_from([2.0, 8.0]),
    fov=st.sampled_from([math.pi, 2 * math.pi, 1.0]),
    samples=st.sampled_from([2, 37, 180]),
    **LAYOUTS,
)
def test_laser_equals_numpy(
    kind: str, n: int, seed: int, scale: float, laser_range: float, fov: float, samples: int
) -> None:
    pos, heads = layout(kind, n, seed, scale)
    got = spatial.laser_ranges(pos, heads, fov, samples, laser_range, LENGTH, WIDTH)
    want = spatial.laser_ranges_numpy(pos, heads, fov, samples, laser_range, LENGTH, WIDTH)
    assert np.array_equal(np.isinf(got), np.isinf(want)) or not libm_is_numpys()
    if libm_is_numpys():
        assert got.tolist() == want.tolist()
    else:  # a beam's direction may differ by an ulp; a grazing beam may then hit or miss
        np.testing.assert_allclose(
            got[np.isfinite(got) & np.isfinite(want)], want[np.isfinite(got) & np.isfinite(want)], rtol=1e-9
        )


def test_the_kernels_cover_a_lifelike_tick() -> None:
    """One tick of the 1,000-robot lifelike run's sensing (fiducials within 50 m, laser 8 m): kernel = numpy."""
    pos, heads = layout("line", 1000, 7, 1.0)
    reach = math.hypot(LENGTH, WIDTH) / 2
    near = spatial.pairs_within(pos, 50.0)
    assert pair_set(near) == pair_set(spatial.pairs_within_numpy(pos, 50.0))
    which = np.arange(near.half)
    blocked = occlusion.occluded(pos, heads, near, which, LENGTH, WIDTH)
    assert blocked.tolist() == occlusion.occluded_numpy(pos, heads, near, which, LENGTH, WIDTH).tolist()
    assert 0.5 < blocked.mean() < 1.0  # most pairs down a line are blocked, the neighbours are not
    laser = spatial.laser_ranges(pos, heads, math.pi, 180, 8.0, LENGTH, WIDTH, spatial.within(near, 8.0 + reach))
    want = spatial.laser_ranges_numpy(pos, heads, math.pi, 180, 8.0, LENGTH, WIDTH)
    assert np.isfinite(laser).any()
    assert laser.tolist() == want.tolist() or not libm_is_numpys()


@pytest.mark.parametrize("n", [0, 1, 2, 3])
def test_tiny_inputs(n: int) -> None:
    pos, heads = np.c_[np.arange(n) * 1.0, np.zeros(n)], np.zeros(n)
    near = spatial.pairs_within(pos, 5.0)
    assert occlusion.occluded(pos, heads, near, np.arange(near.half), LENGTH, WIDTH).tolist() == (
        [False, True, False] if n == 3 else [False] * near.half
    )
    assert spatial.laser_ranges(pos, heads, math.pi, 5, 8.0, LENGTH, WIDTH).shape == (n, 5)
    x = pos[:, 0].copy()
    assert kernels.near_pairs(x, x * 0, 5.0)[0].size == n * (n - 1)


def test_python_m_world_kernels_compiles_and_says_so() -> None:
    """What the Docker image runs at build time to fill the cache."""
    done = subprocess.run([sys.executable, "-m", "fallin.world.kernels"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("kernels ready in ")
