"""The Python API (`import fallin`) in a fresh venv where fallin is pip-installed: the README's example runs as
written, from a directory of the user's, and beside the user's own packages called `tools`, `agents` and `world`
(the names of the repository's folders, which install as fallin.tools, fallin.agents and fallin.world)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys

import pytest
from test_docs import readme, section
from test_plugins import make_venv
from zenoh_helpers import REPO_ROOT

from fallin.tools.processes.supervisor import child_environment


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    return make_venv(tmp_path_factory.mktemp("api") / "venv")


def python_in(venv, directory, *args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    """`venv`'s python run in `directory`, as a user runs it: no PYTHONPATH, no FALLIN_* settings."""
    env = child_environment(drop=("PYTHONPATH",), drop_prefix="FALLIN_")
    return subprocess.run(
        [str(venv), *args], cwd=directory, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )


def readme_example() -> str:
    blocks = re.findall(r"^```python\n(.*?)^```", section(readme(), "Your own controller"), flags=re.M | re.S)
    assert len(blocks) == 1, "the guide has one Python example"
    return blocks[0]


def test_the_readme_api_example_runs_as_written(venv, tmp_path):
    (tmp_path / "example.py").write_text(readme_example())
    ran = python_in(venv, tmp_path, "example.py")
    assert ran.returncode == 0, ran.stderr[-3000:]
    lines = ran.stdout.splitlines()
    assert lines[0].startswith("True ") and float(lines[0].split()[1]) > 0  # sorted, and when it converged
    assert float(lines[1]) < 0.01  # the ideal profile ends on the initial set of x
    assert any(re.match(r"n=4 controller\.name=paper\s+\d/3", line) for line in lines[2:]), ran.stdout
    assert any(re.match(r"n=4 controller\.name=ladder\s+\d/3", line) for line in lines[2:]), ran.stdout
    assert (tmp_path / "ideal.mcap").stat().st_size > 0


def test_the_api_runs_beside_user_packages_called_tools_agents_and_world(venv, tmp_path):
    """A script beside its own `tools`, `agents` and `world` packages (its directory is first on sys.path) imports
    them and fallin in the same process, in either order: fallin's internals are fallin.tools, fallin.agents and
    fallin.world, and claim no top-level name of their own. The README's example runs there too."""
    project = tmp_path / "project"
    for name in ("tools", "agents", "world"):
        (project / name).mkdir(parents=True)
        (project / name / "__init__.py").write_text("")
        (project / name / "helpers.py").write_text(f"def name():\n    return {name!r}\n")
    mine = "import agents.helpers, tools.helpers, world.helpers\n"
    uses = (
        "print(tools.helpers.name(), agents.helpers.name(), world.helpers.name(), tools.__file__)\n"
        "print(fallin.load_scenario('paper-a').n, fallin.run_sim('paper-a', profile='ideal').sorted)\n"
    )
    (project / "mine_first.py").write_text(mine + "import fallin\n" + uses)
    (project / "fallin_first.py").write_text("import fallin\n" + mine + uses)
    for script in ("mine_first.py", "fallin_first.py"):
        ran = python_in(venv, project, script)
        assert ran.returncode == 0, ran.stderr[-3000:]
        assert ran.stdout.splitlines() == [f"tools agents world {project / 'tools' / '__init__.py'}", "4 True"]

    (project / "example.py").write_text(mine + readme_example())
    ran = python_in(venv, project, "example.py")
    assert ran.returncode == 0, ran.stderr[-3000:]
    assert ran.stdout.startswith("True ")


def test_no_fallin_module_takes_a_top_level_name(venv, tmp_path):
    """After a run and an import of every subcommand's module, every module fallin loaded is fallin or under it."""
    code = (
        "import importlib, sys, fallin\n"
        "from fallin.tools.cli.main import SUBCOMMANDS\n"
        "for module, _ in SUBCOMMANDS.values():\n"
        "    importlib.import_module(module)\n"
        "fallin.run_sim('paper-a', profile='ideal')\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'agents', 'world', 'tools'}))\n"
    )
    ran = python_in(venv, tmp_path, "-c", code)
    assert ran.returncode == 0, ran.stderr[-3000:]
    assert ran.stdout.strip() == "[]"


def test_a_wheel_install_holds_the_internals_and_the_scenarios(tmp_path):
    """`pip install .` of what docker/Dockerfile copies (a wheel, not the checkout): the packages under fallin.,
    the console script and the built-in scenario files, run from another directory."""
    source = tmp_path / "source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO_ROOT / name, source / name)
    for name in ("agents", "world", "tools", "fallin"):
        shutil.copytree(REPO_ROOT / name, source / name, ignore=shutil.ignore_patterns("__pycache__"))
    python = make_venv(tmp_path / "venv", source=source, editable=False)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = python_in(python, elsewhere, "-c", "import fallin.world.scenario as s; print(s.__file__)")
    assert where.stdout.startswith(str(tmp_path / "venv" / "lib")), where.stderr
    script = str(python.parent / "fallin")
    assert python_in(script, elsewhere, "--version").stdout.startswith("fallin ")
    listed = python_in(script, elsewhere, "scenarios").stdout.splitlines()
    assert [line.split()[0] for line in listed] == ["paper-a", "paper-e", "paper-i", "random"]
    ran = python_in(script, elsewhere, "sim", "--scenario", "paper-e", "--profile", "ideal", "--json")
    assert ran.returncode == 0, ran.stderr[-3000:]
    assert json.loads(ran.stdout)["sorted"] is True


def test_import_fallin_loads_no_other_fallin_module():
    """Every process of a run imports fallin/__init__.py before its own modules: the API's names wait for their
    first use there, and a controller's `from fallin import Command` brings the wire types and no world."""
    code = (
        "import sys; import fallin; print(sorted(m for m in sys.modules if m.startswith('fallin')))\n"
        "from fallin import Command, Observation\n"
        "print(Command.__module__, sorted(m for m in sys.modules if m.startswith('fallin.world')))\n"
    )
    ran = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False)
    assert ran.returncode == 0, ran.stderr
    assert ran.stdout.splitlines() == ["['fallin']", "fallin.agents.wire.messages []"]
