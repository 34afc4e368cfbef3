"""Run a scenario in one process: the world and every robot's controller, tick by tick, until the robots are
sorted and still (or --max-time). Prints a summary; exit status 0 when converged sorted, 1 when not, 2 on bad
input."""

from __future__ import annotations

import argparse
import json

from fallin.tools.cli.errors import BadInput
from fallin.tools.cli.options import add_scenario_arguments, scenario_from_args
from fallin.tools.cli.outputs import add_force_argument, check_outputs
from fallin.tools.cli.terminal import Progress, print_summary
from fallin.tools.experiments.inprocess import simulate
from fallin.world.monitor import exit_status


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser)
    parser.add_argument(
        "--record",
        metavar="OUT.mcap",
        help="also write the run into an MCAP file, as `fallin record` would (read it with fallin info/analyze/replay)",
    )
    parser.add_argument("--run", default="sim", help="run name of the recorded keys, fallin/RUN/... (default sim)")
    add_force_argument(parser, "the --record file")


def run(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    recording = None
    if getattr(args, "record", None):
        from fallin.tools.mcap.sim import SimRecording  # only a recording sim needs mcap

        force = getattr(args, "force", False)
        check_outputs(args.record, force=force)
        try:
            recording = SimRecording(args.record, args.run, scenario, overwrite=force)
        except ValueError as exc:  # WireError for a bad --run
            raise BadInput(f"cannot record into {args.record}: {exc}") from None
    report = None
    progress = Progress(scenario)
    try:
        observers, on_start = ((recording.observe,), (recording.start,)) if recording else ((), ())
        report = simulate(scenario, observers, on_start, hooks=(progress,))
    finally:
        progress.close()
        if recording is not None:
            recording.finish(report)
    if args.json:
        print(json.dumps(report.to_dict()))
    else:
        print_summary(report)
    return exit_status(report)
