"""fallin.tools.bench.tick_profile: the phases of a small run partition its tick, the wrappers come off, bad
arguments."""

from __future__ import annotations

import json

import pytest

from fallin.tools.bench import tick_profile
from fallin.world import indexed_sensors, keyed_noise, occlusion, spatial


def test_the_phases_partition_the_tick_and_each_sensor_phase_was_timed(capsys) -> None:
    originals = [getattr(module, attr) for _, module, attr in tick_profile.WRAPPED]
    assert tick_profile.main(["--sizes", "60", "--ticks", "3", "--warmup", "2", "--json"]) == 0
    (result,) = json.loads(capsys.readouterr().out)["results"]
    assert result["n"] == 60 and result["ticks"] == 3
    # 60 robots: over the dense threshold, so the range query, occlusion and laser all run on the index
    for phase in ("range query", "occlusion", "noise", "laser", "messages", "controllers"):
        assert result[phase] > 0, phase
    # the phases partition the tick: a wrapped call counted twice (or nested calls counted in two phases) would
    # leave the remainders, physics and messages, negative
    assert all(result[phase] >= 0 for phase in tick_profile.PHASES) and result["physics"] > 0
    assert result["real_time"] == pytest.approx(0.1 / result["tick_s"])
    # the benchmark's wrappers are gone again
    now = (spatial.pairs_within, indexed_sensors.fiducials, occlusion.occluded, keyed_noise.uniform_noise)
    assert [*now, spatial.laser_ranges] == originals


def test_the_table_and_the_profile_print(capsys) -> None:
    assert tick_profile.main(["--sizes", "5", "--ticks", "1", "--warmup", "0", "--top", "3"]) == 0
    out = capsys.readouterr().out
    assert "occlusion" in out and "x real time" in out and "function calls" in out


@pytest.mark.parametrize("argv", [["--sizes", "0"], ["--sizes", "x"], ["--ticks", "0"], ["--top", "-1"]])
def test_bad_arguments_exit_2(argv: list[str], capsys) -> None:
    assert tick_profile.main(argv) == 2
    assert "bench:" in capsys.readouterr().err
