"""Controllers from outside the tree, end to end: a package that `fallin new-controller` writes into a temporary
directory, pip-installed into a fresh venv, sorts paper-a in `fallin sim` and in `fallin run` (lockstep: the same
floats), and runs in `fallin sweep` beside paper, by its entry point; the same package as `module:NAME`, not
installed, does the same from its directory. A broken plugin is refused in one line, exit status 2, before any
process starts, for each way of breaking.

The fresh venv is made without pip and gets this venv's packages as its dependencies through a .pth file, so
nothing is downloaded; fallin itself and the plugin go in with pip (`fresh_venv`, shared with tests/test_api.py).
"""

from __future__ import annotations

import json
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from zenoh_helpers import REPO_ROOT, fallin, fallin_child, free_port, start_router, stop

from fallin.tools.plugins.template import CONTROLLER

PLUGIN = "sorter_plugin"
SIM = ("--scenario", "paper-a", "--profile", "ideal")


def make_venv(root: Path, source: Path = REPO_ROOT, editable: bool = True) -> Path:
    """A venv at `root` whose dependencies are this venv's packages (a .pth), with fallin pip-installed from
    `source` (editable, or built into a wheel and installed); its python."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root)], check=True, timeout=60)
    python = root / "bin" / "python"
    purelib = ["-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]
    site = subprocess.run([str(python), *purelib], capture_output=True, text=True, check=True).stdout.strip()
    Path(site, "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    pip_install(python, *(["-e"] if editable else []), str(source))
    return python


def pip_install(python: Path, *args: str) -> None:
    command = [sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps", *args]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr


@pytest.fixture(scope="module")
def plugin_dir(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("plugin") / "sorter-plugin"
    made = fallin("new-controller", str(directory), "--name", PLUGIN)
    assert made.returncode == 0, made.stderr
    assert (directory / PLUGIN / "controller.py").is_file() and (directory / "tests" / "test_controller.py").is_file()
    return directory


@pytest.fixture(scope="module")
def venv(tmp_path_factory, plugin_dir) -> Path:
    """A fresh venv with fallin and the plugin package installed by pip; its python."""
    python = make_venv(tmp_path_factory.mktemp("venv") / "venv")
    pip_install(python, str(plugin_dir))
    return python


def final_positions(report: dict) -> list[tuple]:
    return [(r["id"], r["x0"], r["y0"], r["x"], r["y"]) for r in report["robots"]]


def sim_then_run(name: str, **where) -> dict:
    """`fallin sim` and `fallin run --clock lockstep` of paper-a with controller `name`: both sorted, run == sim."""
    sim = fallin("sim", *SIM, "--controller", name, "--json", **where)
    assert sim.returncode == 0, sim.stderr
    expected = json.loads(sim.stdout)
    assert expected["sorted"] and expected["converged"]
    run = fallin("run", *SIM, "--controller", name, "--clock", "lockstep", "--json", timeout=180, **where)
    assert run.returncode == 0, run.stderr[-2000:]
    report = json.loads(run.stdout)
    assert report["rejected"] == {} and report["late_commands"] == {}
    assert final_positions(report) == final_positions(expected)  # ==, not approx
    assert (report["ticks"], report["convergence_time"]) == (expected["ticks"], expected["convergence_time"])
    return expected


def sweep_beside_paper(name: str, out: Path, **where) -> None:
    swept = fallin("sweep", *SIM, "--robots", "4", "--seeds", "2", "--jobs", "2", "--controller", "paper", name,
                   "--out", str(out), **where)  # fmt: skip
    assert swept.returncode == 0, swept.stderr
    conditions = json.loads(out.read_text())["conditions"]
    assert [c["settings"]["controller.name"] for c in conditions] == ["paper", name]
    assert all(run["summary"]["sorted"] and run["summary"]["converged"] for c in conditions for run in c["runs"])


def test_an_installed_plugin_sorts_in_sim_run_and_sweep_by_its_entry_point(venv, tmp_path):
    listed = subprocess.run(
        [str(venv), "-c", "from fallin.agents.controllers import plugins; print(plugins.installed())"],
        capture_output=True, text=True, check=True, cwd=tmp_path,
    )  # fmt: skip
    assert f"'{PLUGIN}': '{PLUGIN}.controller'" in listed.stdout
    expected = sim_then_run(PLUGIN, python=venv, cwd=tmp_path)
    assert expected["sim_time"] < 6.0  # the template's gain: paper-a in seconds, not paper's 16
    sweep_beside_paper(PLUGIN, tmp_path / "sweep.json", python=venv, cwd=tmp_path)
    checked = fallin("controller-check", PLUGIN, python=venv, cwd=tmp_path)
    assert checked.returncode == 0 and checked.stdout.count("PASS ") == 6, checked.stdout


def test_the_template_package_passes_its_own_test(venv, plugin_dir):
    tested = subprocess.run(
        [str(venv), "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"],
        cwd=plugin_dir, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert tested.returncode == 0, tested.stdout[-2000:]
    assert "2 passed" in tested.stdout


def test_the_same_package_as_module_name_without_installing(plugin_dir, tmp_path):
    name = f"{PLUGIN}.controller:"
    listed = fallin("sim", *SIM, "--controller", PLUGIN, "--max-time", "0.1")
    assert listed.returncode == 2, "the plugin must not be installed in this venv"
    sim_then_run(name, cwd=plugin_dir)
    sweep_beside_paper(name, tmp_path / "sweep.json", cwd=plugin_dir)
    recording = tmp_path / "mine.mcap"
    recorded = fallin("sim", *SIM, "--controller", name, "--record", str(recording), cwd=plugin_dir)
    assert recorded.returncode == 0, recorded.stderr
    analyzed = fallin("analyze", str(recording))
    assert analyzed.returncode == 0, analyzed.stderr
    assert "sorted    yes   converged yes" in analyzed.stdout
    assert "flow" in analyzed.stdout  # the plugin's own status states, per robot


def test_a_robot_that_cannot_load_the_worlds_plugin_says_so_in_one_line(plugin_dir):
    """The world loads the plugin from its directory; a robot started where the module is not importable gets
    the name in its claim reply and exits 1 with one line, as for any controller it does not have."""
    name, port = f"{PLUGIN}.controller:", free_port()
    connect = ("--connect", f"tcp/127.0.0.1:{port}")
    router = start_router(port)
    try:
        world = fallin_child("world", *SIM, "--run", "plugin-gap", *connect, "--controller", name, cwd=plugin_dir)
        try:
            robot = fallin("robot", "--run", "plugin-gap", "--id", "1", *connect, timeout=60)
        finally:
            assert stop(world) == 0
    finally:
        stop(router)
    assert robot.returncode == 1, robot.stderr
    [line] = robot.stderr.splitlines()
    assert line.startswith(f"fallin robot: robot 1: controller '{name}' does not load: ModuleNotFoundError"), line


BROKEN = {
    "does not import": (
        CONTROLLER.replace("import msgspec\n", "import msgspec\nimport a_package_nobody_has\n"),
        "controller 'broken:' does not load: ModuleNotFoundError: No module named 'a_package_nobody_has'",
    ),
    "a function missing": (
        CONTROLLER.replace("def status(", "def _status("),
        "controller 'broken:' is not a controller: it has no function status()",
    ),
    "keeps module state": (
        CONTROLLER.replace("    lower, upper =", "    STEPS.append(obs.tick)\n    lower, upper =") + "\nSTEPS = []\n",
        "controller 'broken:' breaks the contract: no module state: module state changed during the checks: "
        "broken.STEPS",
    ),
    "returns NaN": (
        CONTROLLER.replace("lateral=-s * vx + c * vy", "lateral=math.nan"),
        "controller 'broken:' breaks the contract: finite commands: a non-finite command",
    ),
}


@pytest.mark.parametrize("breakage", BROKEN, ids=lambda text: text.replace(" ", "-"))
def test_a_broken_plugin_is_refused_in_one_line_before_any_process(breakage, tmp_path):
    source, refusal = BROKEN[breakage]
    (tmp_path / "broken.py").write_text(source.format(package="broken"))
    for command in (
        ("sim", *SIM),
        ("run", *SIM),  # refused before the router: no process, no port
        ("world", *SIM, "--run", "r1"),
        ("sweep", *SIM, "--robots", "4", "--seeds", "1"),
    ):
        refused = fallin(*command, "--controller", "broken:", cwd=tmp_path, timeout=60)
        assert refused.returncode == 2, (command, refused.stderr)
        lines = refused.stderr.splitlines()
        assert len(lines) == 1 and refusal in lines[0], (command, refused.stderr)
        assert lines[0].startswith(f"fallin {command[0]}: ") and refused.stdout == ""
    checked = fallin("controller-check", "broken:", cwd=tmp_path)
    if breakage in ("does not import", "a function missing"):
        assert checked.returncode == 2 and refusal in checked.stderr
    else:
        rule = refusal.split(": ")[1]
        assert checked.returncode == 1 and f"FAIL {rule}: " in checked.stdout, checked.stdout


def test_a_scenario_file_names_a_plugin(plugin_dir, tmp_path):
    scenario = tmp_path / "mine.toml"
    scenario.write_text(
        (REPO_ROOT / "world" / "scenarios" / "paper-a.toml").read_text()
        + f'\n[controller]\nname = "{PLUGIN}.controller:"\n'
    )
    ran = fallin("sim", "--scenario", str(scenario), "--profile", "ideal", "--json", cwd=plugin_dir)
    assert ran.returncode == 0, ran.stderr
    assert json.loads(ran.stdout)["sorted"]
