"""Run the world of a distributed run: the simulated world, serving each robot process its observations over zenoh
and stepping with the commands they send back (see world/server.py).

It waits until every robot of the scenario is alive (`fallin robot --run R`), then ticks until the robots are
sorted and still, or --max-time. --clock lockstep waits each tick for every robot's command, so the run equals
`fallin sim` float for float; --clock realtime ticks on the wall clock (--rate 1: real time) with each robot's
latest command. Prints the summary (JSON with --json); exit status 0 when converged sorted, 1 when not (or when
robots never came), 2 on bad input; 0 when stopped by SIGINT/SIGTERM (after publishing the summary so far).
"""

from __future__ import annotations

import argparse
import json
import sys

from fallin.agents.wire import check_run
from fallin.tools.cli.options import add_run_arguments, add_scenario_arguments, scenario_from_args
from fallin.tools.cli.outputs import check_outputs, removed_on_failure
from fallin.tools.cli.terminal import Progress, print_summary
from fallin.tools.processes.supervisor import fewer_gc_pauses
from fallin.tools.zenoh.config import add_zenoh_arguments
from fallin.tools.zenoh.session import open_session
from fallin.tools.zenoh.signals import stop_on_signals
from fallin.world.server import ServerOptions, WorldServer, write_stats


def _say(text: str) -> None:
    """A line on stderr in one write (a run's processes often share the stream)."""
    sys.stderr.write(f"fallin world: {text}\n")
    sys.stderr.flush()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser)
    parser.add_argument("--run", required=True, help="the run's name (robots join with the same --run)")
    parser.add_argument(
        "--wait-recorder",
        action="store_true",
        help="start the run only once a `fallin record` of it is subscribed (up to --start-timeout)",
    )
    add_run_arguments(parser)
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    check_run(args.run)
    scenario = scenario_from_args(args)
    check_outputs(args.stats, force=args.force)
    options = ServerOptions(
        clock=args.clock,
        rate=args.rate,
        start_timeout=args.start_timeout,
        command_timeout=args.command_timeout,
        deadman=args.deadman,
        wait_recorder=args.wait_recorder,
    )
    progress = Progress(scenario)  # the status line, and the server's log lines between its redraws
    with stop_on_signals() as stop, open_session(args) as session, fewer_gc_pauses():
        server = WorldServer(scenario, args.run, session, stop, options, log=progress, hooks=(progress,))
        try:
            status, report = server.serve()
        finally:
            progress.close()
    if args.stats:
        try:
            with removed_on_failure(args.stats):
                write_stats(args.stats, report, server)
        except OSError as error:
            _say(f"cannot write {args.stats}: {error.strerror or error}")
    if report is not None:
        if args.json:
            sys.stdout.write(json.dumps(report.to_dict()) + "\n")
            sys.stdout.flush()
        else:
            print_summary(report)
            sys.stdout.flush()
    return status
