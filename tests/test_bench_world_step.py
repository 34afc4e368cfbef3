"""fallin.tools.bench.world_step: both drives of a small crowded run, timed beside each other, and bad arguments."""

from __future__ import annotations

import json

import pytest

from fallin.tools.bench import world_step


def test_both_drives_end_on_the_same_floats_and_the_bulk_row_has_its_ratio(capsys) -> None:
    argv = ["--sizes", "12", "--ticks", "3", "--warmup", "12", "--spacing", "0.45", "--json"]
    assert world_step.main(argv) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [(row["n"], row["drive"]) for row in rows] == [(12, "callbacks"), (12, "bulk")]
    for row in rows:
        assert row["same"] and row["contacts"] >= 1  # packed at 0.45 m, the crowd collided
        assert 0 < row["sensors_ms"] < row["step_ms"] and row["real_time"] == pytest.approx(100 / row["step_ms"])
    assert rows[1]["speedup"] == rows[0]["step_ms"] / rows[1]["step_ms"]


@pytest.mark.parametrize("argv", [["--sizes", "0"], ["--sizes", "ten"], ["--ticks", "0"], ["--spacing", "-1"]])
def test_bad_arguments_exit_2(argv: list[str], capsys) -> None:
    assert world_step.main(argv) == 2
    assert "bench:" in capsys.readouterr().err
