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
import math
import sys

from agents.wire import WireError, check_run
from tools.progress import Progress, print_summary
from tools.sim import add_scenario_arguments, scenario_from_args
from tools.zenoh_args import ZenohConfigError, ZenohOpenError, add_zenoh_arguments, open_session, stop_on_signals
from world import scenario as scenarios
from world.server import CLOCKS, ServerOptions, WorldServer, write_stats


def _positive(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The options `fallin world` shares with `fallin run` (besides the scenario's)."""
    parser.add_argument(
        "--clock",
        choices=CLOCKS,
        default="lockstep",
        help="lockstep (default): each tick waits for every robot's command; realtime: ticks on the wall clock",
    )
    parser.add_argument("--rate", type=_positive, default=1.0, help="realtime: simulated seconds per wall second")
    parser.add_argument("--start-timeout", type=_positive, default=30.0, help="seconds to wait for the robots (30)")
    parser.add_argument(
        "--command-timeout", type=_positive, default=2.0, help="lockstep: seconds to wait for a tick's commands (2)"
    )
    parser.add_argument(
        "--deadman", type=_positive, default=1.0, help="realtime: stop a robot silent for this many seconds (1)"
    )
    parser.add_argument("--stats", metavar="FILE", help="write timing samples (JSON) to FILE at the end")


def _say(text: str) -> None:
    """A line on stderr in one write (a run's processes often share the stream)."""
    sys.stderr.write(f"fallin world: {text}\n")
    sys.stderr.flush()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser)
    parser.add_argument("--run", required=True, help="the run's name (robots join with the same --run)")
    add_run_arguments(parser)
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    try:
        check_run(args.run)
        scenario = scenario_from_args(args)
    except (WireError, scenarios.ScenarioError) as error:
        _say(str(error))
        return 2
    options = ServerOptions(
        clock=args.clock,
        rate=args.rate,
        start_timeout=args.start_timeout,
        command_timeout=args.command_timeout,
        deadman=args.deadman,
    )
    progress = Progress(scenario)  # the status line, and the server's log lines between its redraws
    with stop_on_signals() as stop:
        try:
            with open_session(args) as session:
                server = WorldServer(scenario, args.run, session, stop, options, log=progress, hooks=(progress,))
                try:
                    status, report = server.serve()
                finally:
                    progress.close()
        except ZenohConfigError as error:
            _say(str(error))
            return 2
        except ZenohOpenError as error:
            _say(str(error))
            return 1
    if args.stats:
        try:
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
