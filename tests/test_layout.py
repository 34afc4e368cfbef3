"""The layering of the packages, read from the source (ast), so that it stays true: agents <- world <- tools.

agents (the contract and the brain) imports nothing from world or tools; world (the engine) nothing from tools;
no tools module imports a command module (tools.commands.*) except cli.py, the one table of subcommands. And no
module of agents, world or tools is longer than MAX_LINES.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("agents", "world", "tools")
MAX_LINES = 400
# What each package may not import from.
FORBIDDEN = {"agents": ("world", "tools"), "world": ("tools",)}

# Known offenders: none. Add one only with the reason beside it.
KNOWN_UPWARD_IMPORTS: set[tuple[str, str]] = set()
# Modules allowed over MAX_LINES, each with its reason.
LONG_MODULES: dict[str, str] = {}


def modules() -> list[Path]:
    return sorted(path for package in PACKAGES for path in (ROOT / package).rglob("*.py"))


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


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
            for alias in node.names:  # `from tools.commands import sim` imports a module, `from x import f` a name
                qualified = f"{base}.{alias.name}"
                names.add(qualified if _is_module(qualified) else base)
    return names


def _is_module(name: str) -> bool:
    path = ROOT.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _within(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def upward_imports() -> set[tuple[str, str]]:
    found = set()
    for path in modules():
        rel = path.relative_to(ROOT).as_posix()
        top = rel.split("/")[0]
        for name in imported(path):
            if any(_within(name, banned) for banned in FORBIDDEN.get(top, ())):
                found.add((rel, name))
            commands = _within(name, "tools.commands") and name != "tools.commands"
            if top == "tools" and commands and rel != "tools/cli.py" and not rel.startswith("tools/commands/"):
                found.add((rel, name))
            if rel.startswith("tools/commands/") and commands:
                found.add((rel, name))
    return found


def test_the_import_reader_sees_what_a_module_imports():
    """The checker itself: plain, from- and relative imports, and imports inside functions, are all seen."""
    source = "\n".join(
        (
            "import world.world",
            "from . import sim",
            "from ..mcap import reader",
            "def f():",
            "    from tools.run import f",
        )
    )
    assert imports_of(source, ["tools", "commands"]) == {
        "world.world",
        "tools.commands.sim",
        "tools.mcap.reader",
        "tools.run",
    }


def test_no_import_points_up_and_no_module_imports_a_command():
    found = upward_imports()
    assert found - KNOWN_UPWARD_IMPORTS == set(), "imports that point up a layer, or at a command module"
    assert found >= KNOWN_UPWARD_IMPORTS, f"gone, remove from KNOWN_UPWARD_IMPORTS: {KNOWN_UPWARD_IMPORTS - found}"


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
