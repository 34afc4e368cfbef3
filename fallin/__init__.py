"""fallin's Python API: run, sweep and read runs from a script or a notebook, and write controllers of your own.

    import fallin
    summary = fallin.run_sim("paper-a", profile="ideal")

Everything documented lives here (and the PettingZoo environment in `fallin.env`); the packages behind it,
`fallin.agents`, `fallin.world` and `fallin.tools` (the repository's folders agents/, world/, tools/), are fallin's
internals.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from fallin.agents.controllers.contract import Check, Controller
    from fallin.agents.params import ControllerParams
    from fallin.agents.wire import Command, Fiducial, LaserScan, Observation, Odometry, Status
    from fallin.api import (
        Recording,
        check_controller,
        controller,
        load_scenario,
        read_recording,
        run_sim,
        sweep,
        sweep_table,
    )
    from fallin.world.monitor import RunSummary
    from fallin.world.scenario import Scenario, ScenarioError

# Every name is imported on first use (PEP 562). Every fallin module is under this package, so each process (a
# router, a recorder) runs this file first: it imports nothing itself. A controller's `from fallin import Command`
# costs a robot process the controller types, not the world, the sweeps and the recordings behind the functions.
_API = ("Recording", "check_controller", "controller", "load_scenario", "read_recording", "run_sim", "sweep")
_LAZY = {
    "Check": "fallin.agents.controllers.contract",
    "Controller": "fallin.agents.controllers.contract",
    "ControllerParams": "fallin.agents.params",
    **dict.fromkeys(("Command", "Fiducial", "LaserScan", "Observation", "Odometry", "Status"), "fallin.agents.wire"),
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
