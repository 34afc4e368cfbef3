"""`fallin sensitivity`: the cells a study plans and the settings they reach, which error groups act on an
in-process run at all, a tiny real study through the CLI (table, plot, results file, rerun), and its refusals."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import msgspec
import pytest
from zenoh_helpers import fallin

from fallin.tools.cli.main import main
from fallin.tools.experiments import sensitivity, sweep, sweep_report
from fallin.tools.experiments.inprocess import simulate
from fallin.world import scenario as sc
from fallin.world.errors import field_errors


def test_a_plan_scales_one_group_at_a_time_and_shares_the_baseline() -> None:
    study = sensitivity.plan(
        scenario="random", robots=4, seeds=2, controllers=("exchange",), groups=("drive", "clocks", "gps"),
        multipliers=(0.0, 1.0, 3.0),
    )  # fmt: skip
    cells = {(cell.group, cell.multiplier): cell.condition for cell in study.cells()}
    # Every x1 cell is the field profile itself: one condition, run once.
    assert cells[("drive", 1.0)] == cells[("clocks", 1.0)] == cells[("field", 1.0)]
    assert len(study.conditions()) == 1 + 2 * 2 + 1
    assert len(study.jobs()) == 2 * len(study.conditions())
    field = field_errors()
    by_condition = {job.condition: job.scenario().profile.errors for job in study.jobs()}
    tripled = by_condition[cells[("drive", 3.0)]]
    assert (tripled.speed_scale, tripled.turn_scale, tripled.speed_slip, tripled.turn_slip) == (0.03, 0.06, 0.03, 0.06)
    assert (tripled.laser_sigma, tripled.clock_offset, tripled.localization) == (0.005, 0.0005, "odom")
    none = by_condition[cells[("clocks", 0.0)]]
    assert (none.clock_offset, none.clock_drift, none.speed_scale) == (0.0, 0.0, field.speed_scale)
    gps = by_condition[cells[("gps", None)]]
    assert gps.localization == "gps" and gps.odom_error_x == field.odom_error_x
    assert by_condition[cells[("field", 1.0)]] == field


def test_the_default_study_is_the_66_conditions_docs_field_md_counts() -> None:
    study = sensitivity.plan(seeds=1)
    assert study.groups == ("drive", "odometry", "laser", "fiducials", "clocks", "gps")
    assert len(study.conditions()) == 3 * (1 + 5 * 4 + 1) == 66
    assert "66 conditions" in (Path(__file__).parent.parent / "docs" / "field.md").read_text(encoding="utf-8")


def test_the_help_and_docs_name_each_group_with_its_settings() -> None:
    from fallin.tools.cli.commands import sensitivity as command

    page = (Path(__file__).parent.parent / "docs" / "field.md").read_text(encoding="utf-8")
    for name, group in sensitivity.GROUPS.items():
        assert f"{name} ({', '.join(group.keys)})" in " ".join((command.__doc__ or "").lower().split())
        if not group.left_out:
            assert f"| `{name}` | {', '.join(f'`{key}`' for key in group.keys)} |" in page


def _observed(group: str, multiplier: float) -> list:
    """Every observation of a 1 s in-process field run with `group` scaled, and the final poses."""
    keys = sensitivity.GROUPS[group].keys
    settings = tuple((f"errors.{k}", sensitivity.scaled(getattr(field_errors(), k), multiplier)) for k in keys)
    spec = sweep.Spec(scenario="random", profile="field", robots=(4,), max_time=1.0)
    job = sweep.Job(spec, sweep.Condition(4, settings), 3, sc.read("random"))
    seen: list = []
    summary = simulate(
        job.scenario(), observers=(lambda obs, commands, memories, state: seen.append(msgspec.to_builtins(obs)),)
    )
    return [seen, [(r.x, r.y) for r in summary.robots]]


@pytest.mark.parametrize("group", list(sensitivity.GROUPS))
def test_the_groups_the_study_runs_act_in_process_and_delivery_does_not(group: str) -> None:
    # This is why the study leaves delivery out: scaled or not, an in-process run sees exactly the same floats.
    changed = _observed(group, 0.0) != _observed(group, 2.0)
    assert changed == (not sensitivity.GROUPS[group].left_out)


TINY = ["sensitivity", "--scenario", "random", "--robots", "4", "--seeds", "2", "--seed-base", "11"]
TINY += ["--max-time", "10", "--controller", "exchange", "--groups", "drive", "clocks", "gps", "--multipliers", "0,2"]


def test_a_tiny_study_gives_its_table_plot_and_runs(tmp_path: Path) -> None:
    out, png, md = tmp_path / "s.json", tmp_path / "s.png", tmp_path / "s.md"
    done = fallin(*TINY, "--jobs", "2", "--out", str(out), "--plot", str(png), "--table", str(md), timeout=60)
    assert done.returncode == 0, done.stderr
    assert md.read_text() == done.stdout
    assert "left out: delivery, because it acts only on the realtime clock" in done.stdout
    assert "- drive: `speed_scale` 0.01, `turn_scale` 0.02, `speed_slip` 0.01, `turn_slip` 0.02" in done.stdout
    table = [line for line in done.stdout.splitlines() if line.startswith("| ")]
    assert table[0] == "| group | multiplier | exchange success | exchange t med | exchange runs ended |"
    rows = [[cell.strip() for cell in line.strip("|").split("|")] for line in table[2:]]
    labels = [(group, multiplier) for group, multiplier, *_ in rows]
    assert labels == [
        ("field", "x1 (every group)"), ("drive", "x0"), ("drive", "x2"), ("clocks", "x0"), ("clocks", "x2"),
        ("gps", "gps, not odom"),
    ]  # fmt: skip
    for _, _, success, _, ended in rows:  # each run counted once: a success, unsorted, or sorted and moving
        medians, _, failures = ended.partition("; ")
        assert re.fullmatch(r"[\d.]+ contacts, \d+\.\d{3} m", medians), ended
        failed = {what: int(count) for count, what in (part.split(" ") for part in failures.split(", ") if part)}
        assert set(failed) <= {"unsorted", "moving"}
        assert success == f"{2 - sum(failed.values())}/2"
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"

    document = sweep_report.load(str(out))  # a sweep results file: `fallin sweep --compare` reads it too
    assert len(document["conditions"]) == 6  # the x1 rows share the baseline's runs
    by_cells = {tuple(c["cells"][0]): c for c in document["conditions"]}
    doubled = by_cells[("drive", 2.0)]
    assert doubled["settings"] == {
        "controller.name": "exchange",
        "errors.speed_scale": 0.02, "errors.turn_scale": 0.04, "errors.speed_slip": 0.02, "errors.turn_slip": 0.04,
    }  # fmt: skip
    assert [r["summary"] for r in doubled["runs"]] != [r["summary"] for r in by_cells[("drive", 0.0)]["runs"]]
    assert document["sensitivity"]["left_out"] == {"delivery": sensitivity.GROUPS["delivery"].left_out}

    # Each run carries the `fallin sweep` command that gives exactly its floats again.
    again = tmp_path / "again.json"
    run = doubled["runs"][1]
    assert main([*shlex.split(run["rerun"])[1:], "--jobs", "1", "--out", str(again)]) == 0
    assert json.loads(again.read_text())["conditions"][0]["runs"][0]["summary"] == run["summary"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--groups", "wheels"], "--groups: unknown group 'wheels': choose from drive, odometry,"),
        (["--groups", "delivery"], "--groups delivery: cannot be studied: it acts only on the realtime clock"),
        (["--multipliers", "0", "-0.5"], "--multipliers: each must be a finite number >= 0, got -0.5"),
        (["--multipliers", "nan"], "--multipliers: each must be a finite number >= 0, got nan"),
        (["--multipliers", "two"], "--multipliers: 'two' is not a number"),
        (["--multipliers", "1,1.0"], "--multipliers: given twice: 1.0"),
        (
            ["--groups", "fiducials", "--multipliers", "50"],
            "--multipliers 50 takes group fiducials out of range: errors.fiducial_miss must be a finite number in"
            " [0, 1), got 1.0",
        ),
        (["--groups", "drive", "drive"], "--groups: given twice: drive"),
        (["--robots", "0"], "--robots and --seeds must be >= 1"),
        (["--controller", "nosuch"], "controller.name must be"),
    ],
)
def test_bad_input_is_one_line_and_exit_2_before_any_run(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s.json"
    assert main(["sensitivity", "--seeds", "1", "--jobs", "1", "--out", str(out), *args]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith(f"fallin sensitivity: {message}") and captured.err.count("\n") == 1
    assert captured.out == "" and not out.exists()


def test_outputs_are_checked_before_any_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    existing = tmp_path / "s.md"
    existing.write_text("kept")
    tiny = ["sensitivity", "--seeds", "1", "--jobs", "1", "--groups", "clocks", "--multipliers", "0"]
    assert main([*tiny, "--table", str(existing)]) == 2
    assert capsys.readouterr().err == f"fallin sensitivity: {existing} exists (pass --force to overwrite it)\n"
    out = tmp_path / "s.json"
    assert main([*tiny, "--out", str(out), "--table", str(out)]) == 2
    assert "named twice as an output" in capsys.readouterr().err
    assert existing.read_text() == "kept" and not out.exists()
