"""The controller's numpy-free parts against numpy itself: its keyed draws and its nearest laser return."""

from __future__ import annotations

import math
import random
import subprocess
import sys

import numpy as np
import pytest

from fallin.agents.controllers import paper as controller
from fallin.agents.controllers.draws import uniform
from fallin.agents.wire import LaserScan, Observation


def _keys() -> list[tuple[int, ...]]:
    rng = random.Random(20261215)
    keys = [(), (0,), (0, 0, 0), (1, 2, 3), (2**32, 1, 0), (2**64 - 1, 3, 2**33), (5, 1, 0, 9, 9, 9)]
    for _ in range(2000):
        bits = rng.choice((4, 16, 32, 48, 63))
        keys.append((rng.randrange(2**bits), rng.randrange(1, 1001), rng.randrange(60)))
    return keys


def test_uniform_equals_numpy_default_rng_bit_for_bit() -> None:
    rng = random.Random(7)
    for key in _keys():
        low, high = rng.uniform(-3.0, 0.5), rng.uniform(0.5, 20.0)
        expected = float(np.random.default_rng(list(key)).uniform(low, high))
        assert uniform(key, low, high) == expected, key


def test_uniform_rejects_a_negative_key() -> None:
    with pytest.raises(ValueError, match="non-negative"):
        uniform((1, -2, 0), 0.0, 1.0)


def _numpy_nearest(scan: LaserScan, half_angle: float) -> tuple[float, float]:
    """What the controller computed with numpy before it went without."""
    ranges = np.asarray(scan.ranges, dtype=float)
    angles = scan.angle_min + scan.angle_increment * np.arange(ranges.size)
    ranges = np.where(np.abs(angles) <= half_angle, ranges, math.inf)
    index = int(np.argmin(ranges))
    return float(ranges[index]), float(angles[index])


def test_nearest_in_front_equals_the_numpy_version() -> None:
    rng = random.Random(3)
    for trial in range(400):
        beams = rng.choice((1, 2, 7, 180))
        choices = (math.inf, 8.0, rng.uniform(0.1, 8.0), 0.5)  # repeated values: the first one wins
        ranges = tuple(rng.choice(choices) for _ in range(beams))
        increment = math.pi / max(beams - 1, 1)
        scan = LaserScan(angle_min=-math.pi / 2, angle_increment=increment, range_max=8.0, ranges=ranges)
        obs = Observation(robot=1, tick=0, t=0.0, y=0.0, heading=0.0, laser=scan)
        half = rng.choice((0.0, 0.3, math.pi / 4, math.pi))
        assert controller._nearest_in_front(obs, half) == _numpy_nearest(scan, half), trial


def test_a_robot_process_imports_no_numpy_pymunk_mcap_or_matplotlib() -> None:
    """Each of them costs a robot process megabytes that it never uses (`fallin robot`'s import chain)."""
    code = (
        "import sys; import fallin.tools.cli.main as cli; cli.build_parser('robot'); "
        "import fallin.tools.cli.commands.robot; "
        "tops = {m.split('.')[0] for m in sys.modules} | {'.'.join(m.split('.')[:2]) for m in sys.modules}; "
        "print(sorted(tops & {'numpy', 'pymunk', 'mcap', 'matplotlib', 'fallin.world'}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == "[]"
