"""The layering of the packages, read from the source (ast), so that it stays true: agents <- world <- tools <- fallin.

The folders agents/, world/ and tools/ install as fallin.agents, fallin.world and fallin.tools (pyproject's
package-dir), and fallin/ is the Python API on top. fallin.agents (the contract and the brain) imports nothing from
fallin.world or fallin.tools; fallin.world (the engine) nothing from fallin.tools; none of them anything of the API
(fallin itself, fallin.api, fallin.env); no tools module imports a command module (fallin.tools.cli.commands.*)
except tools/cli/main.py, the one table of subcommands; no two modules import each other, however indirectly (no
cycle). pyproject lists every package of the tree. And no module of agents, world or tools is longer than
MAX_LINES, and no loose module sits at the top of tools/ (each belongs to a sub-package).
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# Each folder of code, and the import name its modules have.
PACKAGES = {"agents": "fallin.agents", "world": "fallin.world", "tools": "fallin.tools", "fallin": "fallin"}
MAX_LINES = 400
# What each folder's modules may not import from (the API is what is in fallin and in none of the three).
FORBIDDEN = {"agents": ("world", "tools", "fallin"), "world": ("tools", "fallin"), "tools": ("fallin",)}

# Known offenders: none. Add one only with the reason beside it.
KNOWN_UPWARD_IMPORTS: set[tuple[str, str]] = set()
# Modules allowed over MAX_LINES, each with its reason.
LONG_MODULES: dict[str, str] = {}


def modules() -> list[Path]:
    return sorted(path for package in PACKAGES for path in (ROOT / package).rglob("*.py"))


def module_name(path: Path) -> str:
    folder, *parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join([PACKAGES[folder], *(parts[:-1] if parts[-1] == "__init__" else parts)])


def folder_of(name: str) -> str | None:
    """The folder of code that holds the module called `name` (None: not fallin's)."""
    found = [folder for folder, package in PACKAGES.items() if _within(name, package)]
    return max(found, key=lambda folder: len(PACKAGES[folder]), default=None)


def imported(path: Path) -> set[str]:
    """Every module `path` imports, absolute (relative imports resolved), at any depth of the file."""
    package = module_name(path).split(".")
    return imports_of(path.read_text(encoding="utf-8"), package if path.name == "__init__.py" else package[:-1])


def imports_of(source: str, package: list[str]) -> set[str]:
    """The modules `source`, a module of `package`, imports."""
    tree = ast.parse(source)
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join([*package[: len(package) - node.level + 1], *([base] if base else [])])
            # `from fallin.tools.cli.commands import sim` imports a module, `from x import f` a name.
            for alias in node.names:
                qualified = f"{base}.{alias.name}"
                names.add(qualified if _is_module(qualified) else base)
    return names


def _is_module(name: str) -> bool:
    folder = folder_of(name)
    if folder is None:
        return False
    path = ROOT.joinpath(folder, *name.split(".")[len(PACKAGES[folder].split(".")) :])
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _within(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def upward_imports() -> set[tuple[str, str]]:
    found = set()
    for path in modules():
        rel = path.relative_to(ROOT).as_posix()
        top = rel.split("/")[0]
        for name in imported(path):
            if folder_of(name) in FORBIDDEN.get(top, ()):
                found.add((rel, name))
            commands = _within(name, "fallin.tools.cli.commands") and name != "fallin.tools.cli.commands"
            if top == "tools" and commands and rel != "tools/cli/main.py" and not rel.startswith("tools/cli/commands/"):
                found.add((rel, name))
            if rel.startswith("tools/cli/commands/") and commands:
                found.add((rel, name))
    return found


def test_the_import_reader_sees_what_a_module_imports():
    """The checker itself: plain, from- and relative imports, and imports inside functions, are all seen."""
    source = "\n".join(
        (
            "import fallin.world.world",
            "from . import sim",
            "from ...mcap import reader",
            "from fallin.agents import wire",
            "def f():",
            "    from fallin.tools.run import f",
        )
    )
    assert imports_of(source, ["fallin", "tools", "cli", "commands"]) == {
        "fallin.world.world",
        "fallin.tools.cli.commands.sim",
        "fallin.tools.mcap.reader",
        "fallin.agents.wire",
        "fallin.tools.run",
    }


def test_the_layers_are_told_by_import_name():
    assert module_name(ROOT / "agents" / "wire" / "__init__.py") == "fallin.agents.wire"
    assert module_name(ROOT / "fallin" / "api.py") == "fallin.api"
    assert [folder_of(name) for name in ("fallin.world.scenario", "fallin.api", "fallin", "world", "msgspec")] == [
        "world",
        "fallin",
        "fallin",
        None,
        None,
    ]


def test_pyproject_lists_every_package_of_the_tree():
    """Package discovery cannot rename agents/ to fallin.agents, so pyproject lists the packages: a new one must
    be added there, or a wheel (the Docker image) goes without it while an editable install still finds it."""
    settings = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    tree = {module_name(path) for path in modules() if path.name == "__init__.py"}
    assert sorted(settings["packages"]) == sorted(tree)
    assert {settings["package-dir"][name]: name for name in settings["package-dir"]} == PACKAGES


def test_no_import_points_up_and_no_module_imports_a_command():
    found = upward_imports()
    assert found - KNOWN_UPWARD_IMPORTS == set(), "imports that point up a layer, or at a command module"
    assert found >= KNOWN_UPWARD_IMPORTS, f"gone, remove from KNOWN_UPWARD_IMPORTS: {KNOWN_UPWARD_IMPORTS - found}"


def import_graph() -> dict[str, set[str]]:
    """Module -> the project's modules it imports (anywhere in the file, a function's body included)."""
    names = {module_name(path) for path in modules()}
    return {module_name(path): {name for name in imported(path) if name in names} for path in modules()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module, and the modules that import themselves (Tarjan's
    algorithm, iterative so that a deep chain cannot hit the recursion limit)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, edges = work[-1]
            child = next(edges, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1 or node in graph.get(node, ()):
                    found.append(sorted(component))
    return found


def test_the_cycle_finder_finds_cycles_and_only_cycles():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": {"e"}, "f": set()}
    assert sorted(cycles(graph)) == [["a", "b", "c"], ["e"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle():
    assert cycles(import_graph()) == [], "modules that import each other (break the cycle: move what both need)"


def test_no_loose_module_at_the_top_of_tools():
    loose = sorted(path.name for path in (ROOT / "tools").glob("*.py") if path.name != "__init__.py")
    assert loose == [], f"tools/ holds sub-packages only; give these one: {loose}"


@pytest.mark.parametrize("path", modules(), ids=lambda path: path.relative_to(ROOT).as_posix())
def test_no_module_is_too_long(path):
    rel = path.relative_to(ROOT).as_posix()
    lines = len(path.read_text(encoding="utf-8").splitlines())
    if rel in LONG_MODULES:
        assert lines > MAX_LINES, f"{rel} is short now ({lines} lines): remove it from LONG_MODULES"
    else:
        assert lines <= MAX_LINES, f"{rel} has {lines} lines (at most {MAX_LINES})"


MAX_FUNCTION_LINES = 60


@pytest.mark.parametrize("path", modules(), ids=lambda path: path.relative_to(ROOT).as_posix())
def test_no_function_is_too_long(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    functions = [node for node in ast.walk(tree) if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)]
    long = [
        f"{node.name} ({node.end_lineno - node.lineno + 1} lines, from line {node.lineno})"
        for node in functions
        if node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES
    ]
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: {long}"
