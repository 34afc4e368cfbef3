"""Controllers from outside the tree: an installed package's entry point, or `module:NAME`.

A name with a colon, `package.module:NAME`, is imported (from the installed packages, PYTHONPATH, or the current
directory, which is searched last so that it shadows nothing); NAME is a Controller, a module or any object with
the three functions. Any other name is looked up in the entry-point group `fallin.controllers` of the installed
distributions. Either way the controller is held to the contract (agents/controllers/contract.py) before it is
used, and anything wrong is one ValueError that names the plugin and says why.
"""

from __future__ import annotations

import functools
import importlib
import importlib.metadata
import os
import sys
import types
from typing import Any

from fallin.agents.controllers.contract import Controller, checks, controller_of, owners

GROUP = "fallin.controllers"
"""The entry-point group a package declares its controllers in."""


def installed() -> dict[str, str]:
    """The controllers installed packages declare: entry-point name -> its value (`module` or `module:attr`)."""
    return {point.name: point.value for point in importlib.metadata.entry_points(group=GROUP)}


@functools.lru_cache(maxsize=64)
def load(name: str, builtins: tuple[str, ...] = ()) -> Controller:
    """The plugin called `name`, loaded and checked once per process; ValueError in one line otherwise (naming
    the `builtins` too when no plugin has that name)."""
    source, modules = _resolve(name, builtins)
    try:
        controller = controller_of(source)
    except ValueError as error:
        raise ValueError(f"controller {name!r} is not a controller: {error}") from None
    failed = [check for check in checks(controller, owners(controller, *modules), name) if not check.passed]
    if failed:
        raise ValueError(f"controller {name!r} breaks the contract: {failed[0].name}: {_line(failed[0].problem)}")
    return controller


def resolve(name: str, builtins: tuple[str, ...] = ()) -> tuple[Any, list[types.ModuleType]]:
    """What `name` names, unchecked, and the modules whose state it must not change (for `fallin controller-check`)."""
    return _resolve(name, builtins)


def _resolve(name: str, builtins: tuple[str, ...]) -> tuple[Any, list[types.ModuleType]]:
    if ":" in name:
        module_name, _, attribute = name.partition(":")
        return _from_module(name, module_name, attribute)
    points = [point for point in importlib.metadata.entry_points(group=GROUP) if point.name == name]
    if not points:
        known = ", ".join(sorted(installed())) or "none installed"
        raise ValueError(
            f"controller.name must be {' or '.join(map(repr, builtins))}, an installed plugin ({GROUP}: {known}) "
            f"or module:NAME, got {name!r}"
        )
    module_name, _, attribute = points[0].value.partition(":")
    return _from_module(name, module_name.strip(), attribute.strip())


def _from_module(name: str, module_name: str, attribute: str) -> tuple[Any, list[types.ModuleType]]:
    if not module_name:
        raise ValueError(f"controller {name!r} does not load: no module before the ':'")
    try:
        module = _import(module_name)
    except Exception as error:  # a plugin's import may raise anything: report it in one line
        raise ValueError(f"controller {name!r} does not load: {type(error).__name__}: {_line(str(error))}") from None
    source: Any = module
    for part in filter(None, attribute.split(".")):
        if not hasattr(source, part):
            raise ValueError(f"controller {name!r} does not load: {module_name} has no attribute {attribute!r}")
        source = getattr(source, part)
    return source, [module]


def _import(module_name: str) -> types.ModuleType:
    """Import `module_name`, with the current directory searched after everything else (as robot processes and
    sweep workers start in the same directory, they find the same module)."""
    here = os.getcwd()
    if here not in sys.path and "" not in sys.path:
        sys.path.append(here)
    return importlib.import_module(module_name)


def _line(text: str) -> str:
    return " ".join(text.split()) or "(no message)"
