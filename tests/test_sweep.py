"""`fallin sweep`: its statistics on numbers worked out by hand, a tiny real sweep through the CLI (results file,
plot, rerun recipe, --compare), its refusals of bad input, and the Dask path equal to the local one."""

import argparse
import json
import math
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from zenoh_helpers import FALLIN, REPO_ROOT, clean_environment

from fallin.tools.cli.commands import sweep as command
from fallin.tools.cli.main import main
from fallin.tools.experiments import sweep, sweep_report
from fallin.world import scenario as sc

TINY = ["sweep", "--scenario", "random", "--robots", "4", "--seeds", "2", "--seed-base", "11", "--max-time", "30"]


def summaries(document: dict) -> list[dict]:
    return [run["summary"] for condition in document["conditions"] for run in condition["runs"]]


def test_wilson_interval_matches_the_hand_computation() -> None:
    # 8 of 10, z = 1.96: centre (8 + 1.9208) / 13.8416 = 0.71674, half 1.96 / 13.8416 * sqrt(1.6 + 0.9604) = 0.22658
    low, high = sweep_report.wilson(8, 10)
    assert low == pytest.approx(0.49016, abs=1e-4) and high == pytest.approx(0.94332, abs=1e-4)
    # 0 of 10: the interval starts at 0 and reaches 2 * 1.9208 / 13.8416 = 0.27754, not the normal one's 0 width.
    assert sweep_report.wilson(0, 10) == pytest.approx((0.0, 0.27754), abs=1e-4)
    assert sweep_report.wilson(10, 10) == pytest.approx((0.72246, 1.0), abs=1e-4)
    assert sweep_report.wilson(0, 0) == (0.0, 1.0)


def test_wilson_interval_holds_the_rate_exactly_at_the_ends() -> None:
    # Rounding once put 1 - 1e-16 as the top of 10 of 10, and the plot's error bar went negative.
    for runs in range(1, 61):
        assert sweep_report.wilson(0, runs)[0] == 0.0
        assert sweep_report.wilson(runs, runs)[1] == 1.0


def _run(ok: bool, t: float | None, collisions: int, error: float, bound: float | None) -> dict:
    summary = {"sorted": ok, "converged": t is not None, "convergence_time": t}
    return {"summary": {**summary, "collisions": collisions, "position_set_error": error}, "bound": bound}


def test_stats_of_a_known_case() -> None:
    runs = [
        _run(True, 40.0, 3, 0.5, 4.0),
        _run(True, 10.0, 1, 0.1, 2.0),
        _run(False, None, 9, 9.0, 6.0),
        _run(True, 30.0, 2, 0.3, None),
        _run(True, 20.0, 0, 0.2, 8.0),
        _run(False, 5.0, 4, 1.0, 1.0),  # converged but not sorted: a failure, its time left out
    ]
    stats = sweep_report.Stats.of(runs)
    assert (stats.runs, stats.successes) == (6, 4)
    assert (stats.ci_low, stats.ci_high) == sweep_report.wilson(4, 6)
    assert stats.time_median == 25.0  # of 10, 20, 30, 40
    assert stats.time_p90 == 40.0  # nearest rank: ceil(0.9 * 4) = the 4th
    assert stats.collisions_median == 2.5 and stats.set_error_median == 0.4
    assert stats.bound_median == 4.0  # of 1, 2, 4, 6, 8: the run without a bound left out


def test_physical_bound_is_the_longest_way_to_a_slot_over_the_top_speed() -> None:
    data = {"name": "t", "robots": [{"id": 1, "x": 3.0}, {"id": 2, "x": 0.0}, {"id": 3, "x": 1.0}]}
    # slots 0, 1, 3: rank 1 goes 3 -> 0, rank 2 0 -> 1, rank 3 1 -> 3; the longest is 3 m, at 1.2 m/s.
    assert sweep.physical_bound(sc.from_dict(data)) == pytest.approx(2.5)
    slower = sc.from_dict({**data, "controller": {"max_speed": 0.5}})
    assert sweep.physical_bound(slower) == pytest.approx(6.0)
    assert sweep.physical_bound(sc.from_dict(data, profile="ideal")) is None


def test_settings_parse_as_toml_values_and_format_back() -> None:
    assert sweep.parse_setting("controller.max_speed=0.5,1") == ("controller.max_speed", (0.5, 1))
    assert sweep.parse_setting("sensors.occlusion=false") == ("sensors.occlusion", (False,))
    assert sweep.parse_setting("controller.name=exchange") == ("controller.name", ("exchange",))
    for value in (0.1, 1e-5, 3, True, "exchange", "1.5", "a b"):
        assert sweep.parse_value(sweep.format_value(value)) == value
    spec = sweep.Spec(robots=(4, 8), seeds=3, settings=(("epsilon", (0.0, 0.05)),))
    assert [(c.robots, c.label) for c in spec.conditions()] == [
        (4, "epsilon=0.0"),
        (8, "epsilon=0.0"),
        (4, "epsilon=0.05"),
        (8, "epsilon=0.05"),
    ]
    assert len(spec.jobs()) == 12


@pytest.fixture(scope="module")
def local(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """The tiny sweep on two local worker processes, with its results file and plot."""
    folder = tmp_path_factory.mktemp("sweep")
    out = folder / "a.json"
    assert main([*TINY, "--jobs", "2", "--out", str(out), "--plot", str(folder / "a.png")]) == 0
    return folder, out.read_text()


def test_tiny_sweep_writes_results_that_rerun_any_run(local: tuple[Path, str], capsys) -> None:
    folder, text = local
    document = json.loads(text)
    assert document["command"].startswith("fallin sweep --scenario random --robots 4 --seeds 2 --seed-base 11")
    assert set(document["versions"]) >= {"fallin", "numpy", "pymunk"}
    assert document["seeds"] == [11, 12]
    assert document["scenario_file"]["name"] == "random"  # the file itself, for a worker or a reader without it
    [condition] = document["conditions"]
    assert [run["seed"] for run in condition["runs"]] == [11, 12]
    assert all(s["n"] == 4 and s["seed"] == seed for s, seed in zip(summaries(document), (11, 12), strict=True))
    assert (folder / "a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    rerun = condition["runs"][1]["rerun"]
    argv = shlex.split(rerun)
    assert argv[:2] == ["fallin", "sweep"] and "--seed-base" in argv and argv[argv.index("--seed-base") + 1] == "12"
    assert main([*argv[1:], "--jobs", "1", "--out", str(folder / "one.json")]) == 0
    one = json.loads((folder / "one.json").read_text())
    assert summaries(one) == [condition["runs"][1]["summary"]]
    table = capsys.readouterr().out
    assert "n=4 default" in table and "95% CI" in table


def test_compare_matches_conditions_across_the_compared_setting(local: tuple[Path, str], capsys) -> None:
    folder, _ = local
    other = folder / "eps.json"
    one_seed = [*TINY[:6], "1", *TINY[7:]]
    assert main([*one_seed, "--set", "epsilon=0.05", "--jobs", "1", "--out", str(other)]) == 0
    capsys.readouterr()
    assert main(["sweep", "--compare", str(folder / "a.json"), str(other), "--plot", str(folder / "cmp.png")]) == 0
    out = capsys.readouterr().out
    # epsilon is set in B only, so it is what is compared: the n = 4 rows are one row, with both files' numbers.
    [row] = [line for line in out.splitlines() if line.startswith("n=4")]
    a, b = (
        sweep_report.Stats.of(sweep_report.load(str(path))["conditions"][0]["runs"])
        for path in (folder / "a.json", other)
    )
    assert f" {a.successes}/2 (" in row and f" {b.successes}/1 (" in row
    assert "different seeds" in out
    assert (folder / "cmp.png").read_bytes()[:4] == b"\x89PNG"


def test_results_carry_the_printed_statistics(local: tuple[Path, str], capsys) -> None:
    """Each condition's "stats" are the numbers of its table row (a reader need not recompute them), equal to
    those of its runs, and --compare reads them rather than the runs."""
    folder, text = local
    document = json.loads(text)
    [condition] = document["conditions"]
    stats = condition["stats"]
    assert stats == sweep_report.Stats.of(condition["runs"]).as_dict()
    times = sorted(r["summary"]["convergence_time"] for r in condition["runs"] if r["summary"]["converged"])
    assert stats["runs"] == 2 and stats["successes"] == len(times) and stats["rate"] == len(times) / 2
    assert stats["ci95"] == list(sweep_report.wilson(len(times), 2))
    row = [cell for cell in sweep_report.report(document).splitlines()[-1].split("  ") if cell.strip()]
    printed = [f"{stats['successes']}/{stats['runs']}", f"{100 * stats['ci95'][0]:.0f}-{100 * stats['ci95'][1]:.0f}%"]
    assert [cell.strip() for cell in row[1:3]] == printed
    columns = ("time_median", "time_p90", "collisions_median", "set_error_median", "bound_median", "time_over_bound")
    for cell, key, digits in zip(row[3:], columns, (1, 1, 0, 3, 1, 1), strict=True):
        assert cell.strip() == ("-" if stats[key] is None else f"{stats[key]:.{digits}f}"), key
    without = json.loads(text)
    del without["conditions"][0]["stats"]
    assert sweep_report.report(without) == sweep_report.report(document)  # the same table from the runs
    tampered = folder / "tampered.json"
    document["conditions"][0]["stats"] = {**stats, "successes": 0, "ci95": [0.0, 0.5], "set_error_median": 9.875}
    tampered.write_text(json.dumps(document))
    assert main(["sweep", "--compare", str(tampered), str(folder / "a.json")]) == 0
    [row_text] = [line for line in capsys.readouterr().out.splitlines() if line.startswith("n=4")]
    assert " 0/2 (0-50%) " in row_text and " 9.875 " in row_text


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        (["--robots", "4,x"], "--robots"),
        (["--robots", "0"], "--robots"),
        (["--robots", "4,4"], "--robots"),
        (["--set", "controller.nonsense=1"], "controller.nonsense"),
        (["--set", "controller.max_speed"], "--set"),
        (["--set", "seed=3"], "--seed-base"),
        (["--set", "controller.epsilon=0.1"], "top-level epsilon"),  # the scenario would overwrite it unseen
        (["--controller", "no-such-controller"], "controller.name"),
        (["--seeds", "0"], "--seeds"),
        (["--out", "/no/such/dir/a.json"], "/no/such/dir"),
        (["--compare", "/no/such/a.json", "/no/such/b.json"], "/no/such/a.json"),
        (["--dask", "nonsense://x"], "unknown address scheme"),
    ],
)
def test_bad_input_exits_2_with_one_line(extra: list[str], says: str, capsys) -> None:
    assert main([*TINY, "--jobs", "1", *extra]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    [line] = captured.err.splitlines()
    assert line.startswith("fallin sweep: ") and says in line


def test_a_results_file_of_another_kind_is_refused(tmp_path: Path, capsys) -> None:
    path = tmp_path / "x.json"
    path.write_text(json.dumps({"conditions": []}))
    assert main(["sweep", "--compare", str(path), str(path)]) == 2
    assert "not a fallin sweep results file" in capsys.readouterr().err


def test_dask_cluster_gives_the_local_processes_summaries(local: tuple[Path, str], tmp_path: Path) -> None:
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        out = tmp_path / "dask.json"
        assert main([*TINY, "--dask", cluster.scheduler_address, "--out", str(out)]) == 0
    on_dask = json.loads(out.read_text())
    here = json.loads(local[1])
    assert summaries(on_dask) == summaries(here)
    assert all(math.isfinite(s["sim_time"]) for s in summaries(here))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_stop_signal_stops_the_workers_and_exits_130(sig: int) -> None:
    import psutil  # comes with distributed

    command = [sys.executable, *FALLIN, *TINY[:4], "8", "--seeds", "8", "--jobs", "2"]
    proc = subprocess.Popen(
        command, cwd=REPO_ROOT, env=clean_environment(), stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        parent = psutil.Process(proc.pid)
        deadline = time.monotonic() + 60
        workers: list[psutil.Process] = []
        while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
            workers = [c for c in parent.children() if "spawn_main" in " ".join(c.cmdline())]
            time.sleep(0.05)  # polling the process table for the workers, not waiting in their stead
        assert len(workers) == 2, "the pool's two workers never started"
        proc.send_signal(sig)  # to the parent alone: it must stop its workers itself
        _, stderr = proc.communicate(timeout=30)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 130, stderr.decode()
    _, alive = psutil.wait_procs(workers, timeout=10)
    assert alive == []
    assert b"Traceback" not in stderr


def test_a_sweep_run_is_the_fallin_sim_run_of_its_seed(local: tuple[Path, str]) -> None:
    from fallin.tools.experiments.inprocess import simulate

    recorded = json.loads(local[1])["conditions"][0]["runs"][0]["summary"]
    alone = simulate(sc.load("random", robots=4, seed=11, max_time=30)).to_dict()
    assert alone == {**recorded, "closest_approach": alone["closest_approach"]}
    assert recorded["closest_approach"] in (None, alone["closest_approach"])


def test_without_robots_a_sweep_runs_the_scenario_s_own_count() -> None:
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    assert command.spec_from_args(parser.parse_args(["--scenario", "paper-i"])).robots == (5,)
    assert command.spec_from_args(parser.parse_args([])).robots == (8,)  # random's count
    assert command.spec_from_args(parser.parse_args(["--scenario", "paper-i", "--robots", "3"])).robots == (3,)
    with pytest.raises(sweep.SweepError, match="no-such"):
        command.spec_from_args(parser.parse_args(["--scenario", "no-such"]))
