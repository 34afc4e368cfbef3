"""tools/bench/ideal_set.py: the ideal profile's final set at gain 1 against the scenario's ramped gain."""

from __future__ import annotations

import json

import pytest

from fallin.tools.bench import ideal_set


def test_a_wide_team_ends_nearer_its_set_at_the_ramped_gain_and_a_narrow_one_is_untouched(capsys) -> None:
    assert ideal_set.main(["--sizes", "4,24", "--seeds", "1", "--max-time", "250", "--workers", "1", "--json"]) == 0
    narrow, wide = json.loads(capsys.readouterr().out)
    assert (narrow["n"], wide["n"]) == (4, 24)
    assert narrow["start_gain"] == 1.0 and narrow["gain_1"] == narrow["ramped"]
    assert 0 < wide["start_gain"] < 1
    assert wide["gain_1"]["sorted"] == wide["ramped"]["sorted"] == 1
    # 24 robots at gain 1 end 1.2 mm off, at the ramped gain 0.13 mm (seed 1); the ramp costs time.
    assert wide["ramped"]["set_max"] < 0.0005 < wide["gain_1"]["set_max"]
    assert wide["set_ratio"] > 2 and wide["time_ratio"] > 1


def test_the_table_names_both_sides(capsys) -> None:
    assert ideal_set.main(["--sizes", "3", "--seeds", "1", "--max-time", "20", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "gain 1: sorted" in out and "ramped: sorted" in out and "set error / ramped" in out


@pytest.mark.parametrize(
    "argv", [["--sizes", "1"], ["--sizes", "x"], ["--seeds", "0"], ["--max-time", "nan"], ["--workers", "0"]]
)
def test_bad_arguments_exit_2(argv: list[str], capsys) -> None:
    assert ideal_set.main(argv) == 2
    assert "bench:" in capsys.readouterr().err
