"""The robot controllers, by name: `ControllerParams.name` (scenario key `[controller] name`) picks one.

Each controller is a module with the same three pure functions as `fallin.agents.controllers.paper` (the paper's):
`initial_memory(robot, seed)`, `step(observation, memory, params) -> (command, memory)` and `status(memory, tick)`;
one that cannot run from every start also has `line_problems(xs, headings, laser[, params])`, which the scenario
loader asks. The in-process simulator and the robot process look the controller up here, so a name works wherever
parameters travel (scenario files, `fallin sim --controller`, the claim reply). A name that is not built in is a
plugin (agents/controllers/plugins.py): an installed package's entry point, or `module:NAME`."""

from __future__ import annotations

from fallin.agents.controllers import exchange, ladder, plugins
from fallin.agents.controllers import paper as controller
from fallin.agents.controllers.contract import Controller, controller_of

__all__ = ["CONTROLLERS", "Controller", "get"]

CONTROLLERS: dict[str, Controller] = {
    "paper": controller_of(controller),
    "exchange": controller_of(exchange),
    "ladder": controller_of(ladder),
}
"""The built-in controllers; a plugin cannot take one of these names."""


def get(name: str) -> Controller:
    """The controller called `name`: built in, else a plugin, loaded and held to the contract; ValueError in one
    line naming it and saying why otherwise."""
    if not isinstance(name, str):
        raise ValueError(f"controller.name must be a string, got {name!r}")
    if name in CONTROLLERS:
        return CONTROLLERS[name]
    return plugins.load(name, tuple(CONTROLLERS))
