"""Check a robot process, written in any language, against the wire contract (docs/wire.md, "A robot in another
language"):

    fallin conformance [--timeout S] [--json] -- COMMAND ARGS...

It starts a zenoh router on a free port of 127.0.0.1 and a stand-in lockstep world of a fresh run, then runs
COMMAND ARGS... as the robot. The robot is told where to go with the environment variables FALLIN_CONNECT (the
router's endpoint) and FALLIN_RUN (the run's name); the placeholders {connect} and {run} in ARGS are replaced
by the same values, e.g. `fallin conformance -- fallin robot --run {run}`. The world grants robot 2 to a claim
for any id (1..4 may be asked for), sends bad observations among the good ones, and publishes "finished" after
--ticks ticks. One line per rule goes to stdout, PASS or FAIL and why (a JSON list with --json); the robot's own
output goes to stderr.

Exit status: 0 when every rule passes, 1 when one fails, 2 for bad usage (no command, one that cannot start).
Ctrl-C or SIGTERM stops the check and the robot; the rules it had not reached then fail.
"""

from __future__ import annotations

import argparse
import json
import sys

from fallin.agents.wire import WireError, check_run
from fallin.tools.conformance.checker import Options, StartError, check, say
from fallin.tools.processes.supervisor import fresh_run_name
from fallin.tools.zenoh.config import ZenohConfigError
from fallin.tools.zenoh.signals import stop_on_signals
from fallin.world import scenario as scenarios


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("robot", nargs=argparse.REMAINDER, metavar="-- COMMAND ARGS...", help="the robot to check")
    parser.add_argument(
        "--timeout", type=float, default=20.0, help="seconds to claim an id, and then to declare the token (20)"
    )
    parser.add_argument("--ticks", type=int, default=40, help="observations to send (40; at least 8)")
    parser.add_argument(
        "--profile", choices=sorted(scenarios.PROFILES), default="lifelike", help="the run's params (lifelike)"
    )
    parser.add_argument(
        "--command-timeout", type=float, default=2.0, help="seconds to wait for each command (2, as the world)"
    )
    parser.add_argument("--exit-timeout", type=float, default=5.0, help="seconds to exit after 'finished' (5)")
    parser.add_argument("--port", type=int, help="the router's port on 127.0.0.1 (default: a free one)")
    parser.add_argument("--run", help="the run's name (default: a fresh one)")
    parser.add_argument("--json", action="store_true", help="print the results as a JSON list")


def _options(args: argparse.Namespace) -> Options:
    for flag in ("timeout", "command_timeout", "exit_timeout"):
        if not getattr(args, flag) > 0:
            raise ValueError(f"--{flag.replace('_', '-')} must be > 0, got {getattr(args, flag)}")
    if args.ticks < 8:
        raise ValueError(f"--ticks must be at least 8, got {args.ticks}")
    if args.port is not None and not 1 <= args.port <= 65535:
        raise ValueError(f"--port must be in [1, 65535], got {args.port}")
    return Options(
        run=check_run(args.run) if args.run is not None else fresh_run_name("conformance"),
        profile=args.profile,
        port=args.port,
        timeout=args.timeout,
        ticks=args.ticks,
        command_timeout=args.command_timeout,
        exit_timeout=args.exit_timeout,
    )


def run(args: argparse.Namespace) -> int:
    command = args.robot[1:] if args.robot[:1] == ["--"] else args.robot
    if not command:
        say("no robot command: give it after --, e.g. fallin conformance -- fallin robot --run {run}")
        return 2
    try:
        options = _options(args)
    except (ValueError, WireError) as error:
        say(str(error))
        return 2
    with stop_on_signals() as stop:
        try:
            results = check(command, options, stop)
        except (StartError, ZenohConfigError) as error:
            say(str(error))
            return 2
    if args.json:
        print(json.dumps([result.to_dict() for result in results], indent=2))
    else:
        for result in results:
            print(result.line())
    sys.stdout.flush()
    return 0 if all(result.passed for result in results) else 1
