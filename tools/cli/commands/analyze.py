"""Analyze recorded runs (from `fallin record` or `fallin sim --record`), and draw the paper's Fig. 4 graphs.

    fallin analyze FILE.mcap [FILE2.mcap] [--plot OUT.png] [--json]

From the world-state channel (ground truth) and the robots' status channels it reports: whether the robots
ended sorted; the convergence time (taken from the "finished" event's summary when the file has one, else
recomputed with fallin.world.monitor's ConvergenceMonitor and the scenario's convergence parameters); how far the
final set of x positions is from the initial set (the largest difference after sorting both); collisions;
the closest approach (centre to centre) between two robots; and per robot its path length, the time it spent in
each controller state (from its status messages) and how many observations, commands and statuses it had.

--plot draws Fig. 4's pair of graphs for a run: x against t, and y against x with disks at the ends of the
trajectories. With two files the two runs stand side by side, as Fig. 4 sets the ideal run beside the lifelike
one (FILE on the left, FILE2 on the right). The PNG is fallin.tools.experiments.analysis.PLOT_WIDTH x PLOT_HEIGHT pixels
per run.

A truncated file (its recorder was killed) is analyzed as far as it reads and said to be "incomplete".
The plot is refused if OUT.png exists (unless --force) or is one of the recordings.
Exit status: 0 every run ended sorted and converged, 1 some did not, 2 a bad file or argument.
"""

from __future__ import annotations

import argparse
import json

from fallin.tools.cli.errors import BadInput
from fallin.tools.cli.outputs import add_force_argument, check_outputs, removed_on_failure
from fallin.tools.experiments.analysis import analyze, format_text, load, plot


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE.mcap", help="one recording, or two to set side by side")
    parser.add_argument("--plot", metavar="OUT.png", help="draw Fig. 4's x(t) and y(x) graphs into a PNG file")
    parser.add_argument("--json", action="store_true", help="print the analysis as JSON")
    add_force_argument(parser, "the --plot file")


def run(args: argparse.Namespace) -> int:
    if len(args.files) > 2:
        raise BadInput("give one recording, or two to set side by side")
    check_outputs(args.plot, force=args.force, inputs=args.files)
    runs = [(data, analyze(data)) for data in map(load, args.files)]
    if args.plot:
        try:
            with removed_on_failure(args.plot):
                plot(runs, args.plot)
        except (OSError, ValueError) as exc:
            raise BadInput(f"cannot write the plot {args.plot}: {exc}") from None
    reports = [report for _, report in runs]
    if args.json:
        print(json.dumps({"runs": reports, "plot": args.plot}))
    else:
        print("\n\n".join(format_text(report) for report in reports))
        if args.plot:
            print(f"\nplot      {args.plot}")
    return 0 if all(r["sorted"] and r["converged"] for r in reports) else 1
