"""tools/bench/transposition_model.py: the lower bound on sorting by swapping rank neighbours' slots."""

from __future__ import annotations

import json

import pytest

from fallin.tools.bench import transposition_model as model


def test_known_cases() -> None:
    assert model.sort_time([0.0, 1.0, 2.0], overhead=5.0, speed=1.0) == 0.0
    assert model.sort_time([1.0, 0.0], overhead=2.0, speed=1.0) == 3.0
    # 2,1,0: ranks 1-2 swap at 0 s (1 m); ranks 2-3 at 1 s (2 m, until 3 s); ranks 1-2 wait for rank 2 to be
    # idle and for an even instant, 4 s, and swap 1 m: done at 5 s.
    assert model.sort_time([2.0, 1.0, 0.0], overhead=0.0, speed=1.0) == 5.0
    assert model.physical_bound([2.0, 1.0, 0.0], speed=2.0) == 1.0


def test_the_time_grows_with_the_overhead_and_faster_than_the_bound(capsys) -> None:
    assert model.main(["--sizes", "8,16", "--seeds", "5", "--overheads", "0,5", "--json"]) == 0
    rows = {(r["n"], r["overhead"]): r for r in json.loads(capsys.readouterr().out)}
    assert rows[8, 5.0]["t_median"] > rows[8, 0.0]["t_median"] >= rows[8, 0.0]["bound_median"]
    assert rows[16, 0.0]["t_over_bound"] > rows[8, 0.0]["t_over_bound"]


@pytest.mark.parametrize("argv", [["--sizes", "1"], ["--overheads", "-1"], ["--seeds", "0"], ["--speed", "0"]])
def test_bad_arguments_exit_2(argv: list[str], capsys) -> None:
    assert model.main(argv) == 2
    assert "bench:" in capsys.readouterr().err
