"""fallin.tools.bench.kernels (each kernel beside its numpy oracle) and fallin.tools.bench.publish (the world server's
put path through a real router to a subscriber in another process): small real runs, their tables, bad arguments."""

from __future__ import annotations

import json

import pytest

from fallin.tools.bench import kernels, publish


def test_every_kernel_is_timed_beside_its_oracle_and_agrees(capsys) -> None:
    assert kernels.main(["--sizes", "60", "--layouts", "line,spread", "--repeat", "1", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["compile_s"] > 0
    rows = got["rows"]
    assert [(r["layout"], r["kernel"]) for r in rows] == [
        (layout, kernel) for layout in ("line", "spread") for kernel in ("range query", "occlusion", "laser")
    ]
    for row in rows:
        assert row["same"] is True and row["kernel_ms"] > 0 and row["numpy_ms"] > 0
        assert row["speedup"] == pytest.approx(row["numpy_ms"] / row["kernel_ms"])


def test_the_kernels_table_prints(capsys) -> None:
    assert kernels.main(["--sizes", "50", "--layouts", "line", "--repeat", "1"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "compile/load" in out[0] and "numpy ms" in out[1] and len(out) == 5


def test_every_way_of_putting_delivers_every_message(capsys) -> None:
    assert publish.main(["--robots", "12", "--ticks", "3", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [r["way"] for r in rows] == ["publisher per robot", "session.put", "one batch"]
    assert [r["messages_per_tick"] for r in rows] == [12, 12, 1]
    assert all(r["received_all"] and r["tick_ms"] > 0 and r["payload_bytes"] > 500 for r in rows)


@pytest.mark.parametrize(
    ("main", "argv"),
    [
        (kernels.main, ["--sizes", "0"]),
        (kernels.main, ["--layouts", "ring"]),
        (kernels.main, ["--repeat", "0"]),
        (publish.main, ["--robots", "0"]),
        (publish.main, ["--ticks", "0"]),
    ],
)
def test_bad_arguments_exit_2(main, argv: list[str], capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("bench:")
