"""Run a scenario as a distributed swarm on this machine: a zenoh router, the world, and one OS process per
robot, each with its own zenoh session, all on 127.0.0.1 on a port picked for this run.

    fallin run --scenario paper-a

The world's summary is printed on stdout (JSON with --json) and its progress on stderr; the exit status is the
world's: 0 converged sorted, 1 not (or robots never came), 2 bad input. Ctrl-C or SIGTERM stops the run: the world
first (it publishes the summary so far), then the robots, then the router; anything that lingers past a grace
period is killed, nothing is left behind, and the exit status is 0.

This command opens no zenoh session itself: it only starts and stops processes (`python -m fallin.tools.cli ...`), all
in one new process group, so a Ctrl-C at the terminal reaches this process alone and it stops the others in order.
Several runs at once do not interfere: each has its own port and its own run name.

--record OUT.mcap adds a `fallin record` process and --view a `fallin view` (the live view in Foxglove, on
--view-port), both started and ready before the world; the view's ready line, with the address to open, is
forwarded to stderr.
"""

from __future__ import annotations

import argparse

from fallin.agents.wire import check_run
from fallin.tools.cli.options import add_run_arguments, add_scenario_arguments, scenario_from_args
from fallin.tools.cli.outputs import check_outputs
from fallin.tools.processes.orchestra import Orchestra, say
from fallin.tools.processes.supervisor import fresh_run_name
from fallin.tools.zenoh.signals import stop_on_signals


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser)
    parser.add_argument("--run", help="the run's name (default: a fresh unique one)")
    parser.add_argument(
        "--record", metavar="OUT.mcap", help="also record the run into an MCAP file (a `fallin record` process)"
    )
    parser.add_argument(
        "--view", action="store_true", help="also serve the run live to Foxglove (a `fallin view` process)"
    )
    parser.add_argument(
        "--view-port", type=int, default=8765, metavar="P", help="the live view's WebSocket port (default 8765)"
    )
    add_run_arguments(parser)


def run(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    name = check_run(args.run) if args.run is not None else fresh_run_name("run")
    check_outputs(args.record, args.stats, force=args.force)  # before the router: nothing to stop or remove
    with stop_on_signals() as stop:
        orchestra = Orchestra(args, scenario, name, stop)
        try:
            status = orchestra.play()
        finally:
            orchestra.close()
        interrupted = stop.is_set()
    for rid, proc in orchestra.robots.items():
        if proc.returncode not in (0, None) and not interrupted:
            say(f"robot {rid} exited with status {proc.returncode}")
    return 0 if interrupted else status
