"""Bad input is refused before anything starts, and no file is lost (issue 11, defects 1-4): the robot-count limit
of the wire checked in the scenario, and one output policy (tools/cli/outputs.py) for every command that writes a
file: refuse an existing file unless --force, never write onto an input, leave no half-written file."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from test_recording import fallin

from fallin.agents.wire import MAX_ROBOTS
from fallin.tools.cli import main as cli
from fallin.tools.cli import outputs
from fallin.tools.cli.errors import BadInput
from fallin.tools.mcap import writer
from fallin.tools.mcap.reader import Recording

TOO_MANY = f"the number of robots must be in [1, {MAX_ROBOTS}]"
QUICK = 30.0
"""Seconds a refusal may take in a subprocess: far less than starting any run (it starts none)."""


def one_line(err: str, command: str, fragment: str) -> None:
    assert err.startswith(f"fallin {command}: ") and err.count("\n") == 1 and fragment in err, err


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    """A real recording: `fallin sim --record` of one simulated second of paper-a, ideal."""
    path = tmp_path_factory.mktemp("rec") / "in.mcap"
    assert cli.main(["sim", "--profile", "ideal", "--max-time", "1", "--record", str(path), "--json"]) in (0, 1)
    assert Recording(path).overview().messages > 0
    return path


# --- defect 1: the robot-count limit, in the one place scenarios are validated ---


def test_sim_refuses_more_robots_than_the_wire_allows(capsys):
    assert cli.main(["sim", "--scenario", "random", "--robots", "100000"]) == 2
    one_line(capsys.readouterr().err, "sim", TOO_MANY)


@pytest.mark.parametrize("command", ["run", "world"])
def test_distributed_commands_refuse_too_many_robots_before_starting_anything(command, tmp_path):
    started = time.monotonic()
    done = fallin(command, "--scenario", "random", "--robots", "100000", "--run", "big", timeout=QUICK)
    assert done.returncode == 2, done.stderr
    one_line(done.stderr, command, TOO_MANY)
    assert done.stdout == ""
    assert time.monotonic() - started < QUICK


def test_a_scenario_file_with_too_many_robots(tmp_path, capsys):
    path = tmp_path / "many.toml"
    path.write_text("".join(f"[[robots]]\nid = {i}\nx = {i}.0\n" for i in range(1, MAX_ROBOTS + 2)))
    assert cli.main(["sim", "--scenario", str(path), "--max-time", "0.1"]) == 2
    one_line(capsys.readouterr().err, "sim", f"at most {MAX_ROBOTS} robots, this one lists {MAX_ROBOTS + 1}")


# --- defect 2: no partial files ---


def test_sim_record_with_too_many_robots_leaves_no_file(tmp_path, capsys):
    out = tmp_path / "r.mcap"
    assert cli.main(["sim", "--scenario", "random", "--robots", str(MAX_ROBOTS + 1), "--record", str(out)]) == 2
    one_line(capsys.readouterr().err, "sim", TOO_MANY)
    assert list(tmp_path.iterdir()) == []


def test_a_recorder_whose_header_cannot_be_written_leaves_no_file(tmp_path, monkeypatch):
    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(writer.Writer, "add_metadata", full_disk)
    out = tmp_path / "r.mcap"
    with pytest.raises(OSError, match="No space"):
        writer.Recorder(out, "r", writer.run_metadata("r", writer.SIM_CLOCK))
    assert not out.exists()


def test_removed_on_failure_keeps_a_file_it_did_not_touch(tmp_path):
    kept, made = tmp_path / "kept", tmp_path / "made"
    kept.write_text("mine")
    for path in (kept, made):
        with pytest.raises(RuntimeError), outputs.removed_on_failure(path):
            if path == made:
                path.write_text("half")
            raise RuntimeError("failed")
    assert kept.read_text() == "mine" and not made.exists()


# --- defect 3: one output policy ---


def test_sim_record_refuses_an_existing_file_unless_force(tmp_path, capsys):
    out = tmp_path / "r.mcap"
    out.write_bytes(b"precious")
    argv = ["sim", "--profile", "ideal", "--max-time", "0.1", "--record", str(out)]
    assert cli.main(argv) == 2
    one_line(capsys.readouterr().err, "sim", "exists (pass --force to overwrite it)")
    assert out.read_bytes() == b"precious"
    assert cli.main([*argv, "--force"]) in (0, 1)
    assert Recording(out).overview().finalized


@pytest.mark.parametrize("spelling", ["same", "dotted", "symlink"])
def test_analyze_never_plots_onto_its_input(recording, tmp_path, capsys, spelling):
    before = recording.read_bytes()
    target = {
        "same": recording,
        "dotted": recording.parent / "." / recording.name,
        "symlink": tmp_path / "link.mcap",
    }[spelling]
    if spelling == "symlink":
        target.symlink_to(recording)
    assert cli.main(["analyze", str(recording), "--plot", str(target), "--force"]) == 2
    one_line(capsys.readouterr().err, "analyze", "refusing to write")
    assert recording.read_bytes() == before


def test_analyze_plot_refuses_an_existing_file_unless_force(recording, tmp_path, capsys):
    plot = tmp_path / "fig.png"
    plot.write_bytes(b"mine")
    assert cli.main(["analyze", str(recording), "--plot", str(plot)]) == 2
    one_line(capsys.readouterr().err, "analyze", "exists (pass --force")
    assert plot.read_bytes() == b"mine"
    assert cli.main(["analyze", str(recording), "--plot", str(plot), "--force"]) in (0, 1)
    assert plot.read_bytes().startswith(b"\x89PNG")


def test_sweep_refuses_existing_outputs_and_its_inputs(tmp_path, capsys):
    existing = tmp_path / "old.json"
    existing.write_text("{}")
    tiny = ["sweep", "--robots", "2", "--seeds", "1", "--max-time", "1", "--jobs", "1"]
    assert cli.main([*tiny, "--out", str(existing)]) == 2
    assert "exists (pass --force" in capsys.readouterr().err
    assert cli.main([*tiny, "--out", str(tmp_path / "a.json"), "--plot", str(tmp_path / "a.json")]) == 2
    assert "named twice" in capsys.readouterr().err
    assert cli.main(["sweep", "--compare", str(existing), str(existing), "--plot", str(existing), "--force"]) == 2
    assert "refusing to write" in capsys.readouterr().err
    assert existing.read_text() == "{}"


def test_acl_never_overwrites_its_users_file(tmp_path, capsys):
    out = tmp_path / "acl"
    assert cli.main(["acl", "--run", "x", "--robots", "2", "--out", str(out)]) == 0
    users = out / "credentials.txt"
    before = users.read_text()
    assert cli.main(["acl", "--run", "x", "--robots", "2", "--out", str(out), "--users", str(users), "--force"]) == 2
    one_line(capsys.readouterr().err, "acl", "refusing to write")
    assert users.read_text() == before


def test_check_outputs():
    with pytest.raises(BadInput, match="is a directory"):
        outputs.check_outputs(".", force=True)
    with pytest.raises(BadInput, match="no directory /no/such"):
        outputs.check_outputs("/no/such/out.json", force=True)
    assert outputs.check_outputs(None, "x.json", force=False) == [Path("x.json")]


# --- defect 4: run --record with an unusable output starts nothing ---


@pytest.mark.parametrize("problem", ["missing directory", "existing file", "stats onto the recording"])
def test_run_with_an_unusable_record_exits_2_before_starting_anything(tmp_path, problem):
    out = tmp_path / "r.mcap"
    extra: list[str] = []
    if problem == "missing directory":
        out = tmp_path / "nowhere" / "r.mcap"
    elif problem == "existing file":
        out.write_bytes(b"precious")
    else:
        extra = ["--stats", str(out)]
    done = fallin("run", "--profile", "ideal", "--max-time", "1", "--record", str(out), *extra, timeout=QUICK)
    assert done.returncode == 2, done.stderr
    one_line(done.stderr, "run", str(out))
    assert "router" not in done.stderr and done.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == (["r.mcap"] if problem == "existing file" else [])
    if problem == "existing file":
        assert out.read_bytes() == b"precious"
