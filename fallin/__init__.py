"""fallin's Python API: run, sweep and read runs from a script or a notebook, and write controllers of your own.

    import fallin
    summary = fallin.run_sim("paper-a", profile="ideal")

Everything documented lives here (and the PettingZoo environment in `fallin.env`); the packages behind it
(`agents`, `world`, `tools`) are fallin's internals. Their top-level names are generic, so `import fallin`
first checks that they are fallin's own and not a package of yours of the same name (`fallin._names`).
"""

from __future__ import annotations

import importlib
from typing import Any

from fallin._names import check_internal_packages

check_internal_packages()

from fallin.agents.controllers.contract import Check, Controller  # noqa: E402 - after the check, by design
from fallin.agents.params import ControllerParams  # noqa: E402
from fallin.agents.wire import Command, Fiducial, LaserScan, Observation, Odometry, Status  # noqa: E402

# Imported on first use (PEP 562), so that a controller's `from fallin import Command, ...` costs a robot process
# no more than the controller types, not the world, the sweeps and the recordings behind the functions.
_API = ("Recording", "check_controller", "controller", "load_scenario", "read_recording", "run_sim", "sweep")
_LAZY = {
    **dict.fromkeys((*_API, "sweep_table"), "fallin.api"),
    "RunSummary": "fallin.world.monitor",
    "Scenario": "fallin.world.scenario",
    "ScenarioError": "fallin.world.scenario",
}


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'fallin' has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


__all__ = [
    "Check",
    "Command",
    "Controller",
    "ControllerParams",
    "Fiducial",
    "LaserScan",
    "Observation",
    "Odometry",
    "Recording",
    "RunSummary",
    "Scenario",
    "ScenarioError",
    "Status",
    "check_controller",
    "controller",
    "load_scenario",
    "read_recording",
    "run_sim",
    "sweep",
    "sweep_table",
]
