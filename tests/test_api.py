"""The Python API (`import fallin`) in a fresh venv where fallin is pip-installed: the README's example runs as
written, from a directory of the user's; and next to a user package called `tools`, which shares its name with
one of fallin's internal packages, `import fallin` fails with one line that says so rather than deep inside."""

from __future__ import annotations

import re
import subprocess

import pytest
from test_docs import readme, section
from test_plugins import make_venv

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


def test_the_api_refuses_in_one_line_next_to_a_user_package_called_tools(venv, tmp_path):
    """A script beside its own `tools` package puts that first on sys.path: fallin's internal `tools` cannot be
    imported under the same name in the same process, and `import fallin` says so; away from it, all is well."""
    project = tmp_path / "project"
    (project / "tools").mkdir(parents=True)
    (project / "tools" / "__init__.py").write_text("")
    (project / "tools" / "helpers.py").write_text("def double(x):\n    return 2 * x\n")
    (project / "analysis.py").write_text("import tools.helpers\nimport fallin\nprint(tools.helpers.double(2))\n")
    ran = python_in(venv, project, "analysis.py")
    assert ran.returncode == 1
    last = ran.stderr.strip().splitlines()[-1]
    assert last.startswith("ImportError: fallin: the package 'tools' found first is ")
    assert f"{project / 'tools' / '__init__.py'}, not fallin's" in last
    assert "internal packages are named agents, world, tools" in last

    (project / "first.py").write_text("import fallin\nimport tools.helpers\n")  # fallin first: the same line
    assert "ImportError: fallin: the package 'tools' found first" in python_in(venv, project, "first.py").stderr

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    script = "import fallin; print(fallin.load_scenario('paper-a').n, fallin.__file__)"
    ran = python_in(venv, elsewhere, "-c", script)
    assert ran.returncode == 0, ran.stderr
    assert ran.stdout.startswith("4 ")
