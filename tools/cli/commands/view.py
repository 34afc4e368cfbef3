"""Serve a run live to Foxglove: a zenoh client of the run, and a Foxglove WebSocket server (foxglove-sdk).

    fallin view --run R [--port 8765] [--host 127.0.0.1] [--scene-rate HZ] [zenoh flags]

Open Foxglove, "Open connection", "Foxglove WebSocket", and the address it prints once ready (`fallin view: ready
ws://HOST:PORT run R`, on stdout). Channels, named as in a recording of the run (so one layout serves both):

* `fallin/R/foxglove/scene` (foxglove.SceneUpdate, see tools/foxglove/scene.py): each robot a box of the run's footprint
  with its id, its current fiducial lines of sight and laser returns, and the start line. Drawn from the latest
  world state at most --scene-rate times a second, and always from the last one.
* `fallin/R/world/state`, `fallin/R/world/events`, `fallin/R/robot/<id>/status`: the run's own messages, their
  bytes as they came, with the wire's JSON Schemas. Plot `fallin/R/world/state.robots[:]{id==3}.x` for robot 3's
  x(t), `.y` for y(t); `fallin/R/robot/3/status.state` is its controller state.
* `fallin/R/foxglove/log` (foxglove.Log): a line per event and per change of a robot's controller state.

It follows the run name, not one run: started before the run, it waits for it; the run's end leaves the last
picture up; a new run of that name (or a `fallin replay --run R`) is drawn afresh from its "started" event, which
also gives the body footprint (`fallin.tools.foxglove.scene.layout_from_event`). Joined after that event, it draws the
default footprint and says so. A slow or vanished WebSocket client loses messages (the SDK drops the oldest it has
queued for that client); the zenoh side never waits for it.

Exit status: 0 on SIGINT/SIGTERM, 1 zenoh could not open or the port is taken, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import math

from fallin.agents.wire import WireError, check_run
from fallin.tools.foxglove.liveview import say, serve
from fallin.tools.zenoh.config import ZenohConfigError, add_zenoh_arguments
from fallin.tools.zenoh.session import ZenohOpenError
from fallin.tools.zenoh.signals import stop_on_signals

DEFAULT_PORT = 8765
DEFAULT_SCENE_RATE = 20.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run", required=True, help="the run to show (its keys are fallin/RUN/**)")
    parser.add_argument("--host", default="127.0.0.1", help="address the WebSocket server binds (default 127.0.0.1)")
    parser.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help=f"WebSocket port (default {DEFAULT_PORT}; 0: any free one)"
    )
    parser.add_argument(
        "--scene-rate",
        type=float,
        default=DEFAULT_SCENE_RATE,
        metavar="HZ",
        help=f"most scenes drawn per second (default {DEFAULT_SCENE_RATE:g})",
    )
    add_zenoh_arguments(parser)


def _check(args: argparse.Namespace) -> str | None:
    """What is wrong with the arguments, or None."""
    try:
        check_run(args.run)
    except WireError as error:
        return str(error)
    if not 0 <= args.port <= 65535:
        return f"--port must be in 0..65535, got {args.port}"
    if not (math.isfinite(args.scene_rate) and args.scene_rate > 0):
        return f"--scene-rate must be a positive number, got {args.scene_rate!r}"
    return None


def run(args: argparse.Namespace) -> int:
    problem = _check(args)
    if problem is not None:
        say(problem)
        return 2
    with stop_on_signals() as stop:
        try:
            return serve(args, stop)
        except ZenohConfigError as error:
            say(str(error))
            return 2
        except ZenohOpenError as error:
            say(str(error))
            return 1
