"""`fallin bench`: the quick run CI smokes (every section, each figure positive beside a positive baseline, or
"not available" with its reason), --only, bad input, and the table."""

from __future__ import annotations

import contextlib
import json
import math
import signal
import sys
import time
from pathlib import Path

from zenoh_helpers import fallin_child

from fallin.tools.bench import suite
from fallin.tools.processes.supervisor import Child

QUICK_BUDGET = 85.0  # s: `--quick` promises under a minute on 2 idle cores; CI's are shared


def bench(*argv: str, timeout: float = QUICK_BUDGET) -> tuple[int, list[str], list[str]]:
    proc = fallin_child("bench", *argv, stderr="pipe")  # a group of its own: SIGINT stops it all
    status = proc.finish(timeout)
    return status, proc.out, proc.err


def positive(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value) and value > 0


def test_quick_json_has_every_section_with_positive_figures_or_reasons() -> None:
    started = time.monotonic()
    status, out, err = bench("--quick", "--json")
    elapsed = time.monotonic() - started
    assert status == 0, err[-10:]
    assert elapsed < QUICK_BUDGET
    document = json.loads(out[-1])
    assert document["quick"] is True and positive(document["cpus"]) and len(document["load"]) == 3
    rows = document["rows"]
    assert {row["section"] for row in rows} == set(suite.SECTIONS)
    assert set(document["bounds"]) == set(suite.SECTIONS) and all(document["bounds"].values())
    for row in rows:
        assert row["figure"], row
        assert row["available"], row  # every section runs on any machine with fallin installed
        assert positive(row["value"]) and positive(row["baseline"]) and positive(row["ratio"]), row
        assert math.isclose(row["ratio"], row["value"] / row["baseline"]), row
        assert row["unit"] and row["baseline_is"], row
    figures = [row["figure"] for row in rows]
    assert [f for f in figures if f.startswith("real-time factor")] == [
        "real-time factor, n=10", "real-time factor, n=100", "real-time factor, n=1000",
    ]  # fmt: skip
    assert "lockstep ticks/s, n=4 (processes)" in figures and "obs -> cmd median, n=4" in figures


def test_only_runs_the_sections_named_and_prints_a_table() -> None:
    status, out, err = bench("--quick", "--only", "codec")
    assert status == 0, err[-10:]
    text = "\n".join(out)
    assert "stdlib json" in text and "ratio" in out[2] and "real-time factor" not in text
    assert "codec: serialisation" in text


def processes_of(run: str) -> list[int]:
    """The pids of this interpreter's processes whose command line names `run`."""
    found = []
    for entry in Path("/proc").iterdir():
        with contextlib.suppress(OSError):
            argv = (entry / "cmdline").read_bytes().split(b"\0")
            if argv[0].decode() == sys.executable and run.encode() in argv:
                found.append(int(entry.name))
    return found


def test_sigint_stops_the_section_and_its_children_and_says_so() -> None:
    proc = fallin_child("bench", "--quick", "--json", "--only", "server,codec", stderr="pipe")
    run = "bench-server-1000"
    proc.expect(r"^fallin bench: server: the world and the load generator .* are up", "err", timeout=60)
    assert len(processes_of(run)) == 2
    proc.send(signal.SIGINT)
    assert proc.finish(60) == 1
    rows = json.loads(proc.out[-1])["rows"]
    assert [(row["section"], row["available"], row["reason"]) for row in rows] == [
        ("server", False, "interrupted"), ("codec", False, "interrupted"),
    ]  # fmt: skip
    assert processes_of(run) == []


def test_unknown_section_is_bad_input() -> None:
    status, _, err = bench("--only", "codec,warp", timeout=30)
    assert status == 2
    assert any("unknown section warp" in line for line in err)


def test_a_missing_benchmark_is_a_row_with_its_reason() -> None:
    rows = [suite.unavailable("sensors", "sensor phase", "fallin.tools.bench.sensors is not in this tree")]
    rows.append(suite.figure("codec", "obs encode", 10.0, "µs", 20.0, "stdlib json"))
    assert rows[1]["ratio"] == 0.5
    lines = suite.format_table(rows).splitlines()
    assert "not available" in lines[2] and "not in this tree" in lines[2]
    assert "0.50x" in lines[3] and "stdlib json" in lines[3]


def test_each_benchmark_entry_point_reports_a_bad_zenoh_config_as_bad_input(tmp_path: Path) -> None:
    """The zenoh processes of the benchmarks go through fallin.tools.cli.errors.reported, as the commands do: one line
    naming the file, exit status 2, no traceback."""
    missing = str(tmp_path / "missing.json5")
    for module, argv, prog in (
        ("fallin.tools.bench.probes", ["subscriber"], "probes"),
        ("fallin.tools.bench.record", ["publish"], "bench record"),
        ("fallin.tools.bench.pingpong", ["--role", "pong"], "bench"),
    ):
        proc = Child(["-m", module, *argv, "--zenoh-config", missing], stderr="pipe")
        assert proc.finish(30) == 2, (module, proc.err)
        assert proc.err == [f"{prog}: cannot read zenoh config file {missing}: No such file or directory"], module
