"""Run a scenario over numbers of robots, settings and seeds, in one process per core (or on a Dask cluster), and
print per condition: the success rate with its 95% Wilson interval, convergence time (median, p90 over the
successful runs), collisions, final-set error and the physical bound (tools/experiments/sweep.py). `--out` keeps every
run with the command, versions and seeds to rerun it, and per condition the table's statistics as numbers
("stats": runs, successes, rate, ci95, time_median, time_p90, collisions_median, set_error_median, bound_median,
time_over_bound; null where the table prints "-"); `--compare A.json B.json` puts two result files side by side,
from those statistics.

  fallin sweep --scenario random --robots 4,8,16 --seeds 50 --profile lifelike --controller paper exchange
  fallin sweep --robots 8 --seeds 20 --set controller.epsilon=0,0.05 --out eps.json --plot eps.png
  fallin sweep --compare paper.json exchange.json
"""

from __future__ import annotations

import argparse
import os
import sys

from fallin.tools.cli.errors import BadInput, Failed
from fallin.tools.cli.outputs import add_force_argument, check_outputs, removed_on_failure, write_json
from fallin.tools.cli.progress import Bar
from fallin.tools.experiments import sweep, sweep_report
from fallin.world import scenario as scenarios


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="random", help="built-in name or a .toml path (default random)")
    parser.add_argument("--profile", choices=sorted(scenarios.PROFILES), help="override the scenario's profile")
    parser.add_argument(
        "--robots", help="numbers of robots, comma-separated (default: the scenario's own count, 8 for random)"
    )
    parser.add_argument("--seeds", type=int, default=10, help="seeds per condition (default 10)")
    parser.add_argument("--seed-base", type=int, default=1, help="the first seed; seeds are K..K+N-1 (default 1)")
    parser.add_argument("--max-time", type=float, help="simulated seconds per run before giving up (default 900)")
    parser.add_argument(
        "--controller", nargs="+", metavar="NAME", help="controllers to sweep: the setting controller.name"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=V[,V...]",
        help="a scenario setting, as in a scenario file's tables; several values sweep over them (repeatable)",
    )
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: cores)")
    parser.add_argument("--dask", metavar="ADDRESS", help="run the jobs on the Dask scheduler at ADDRESS instead")
    parser.add_argument("--out", metavar="RESULTS.json", help="write every run, and how to rerun it, as JSON")
    parser.add_argument("--plot", metavar="OUT.png", help="plot convergence time and success rate against n")
    parser.add_argument("--compare", nargs=2, metavar=("A.json", "B.json"), help="two results side by side")
    add_force_argument(parser, "--out and --plot files")


def spec_from_args(args: argparse.Namespace) -> sweep.Spec:
    """The sweep the arguments ask for; SweepError for a bad list, count or setting."""
    if args.seeds < 1 or args.seed_base < 0:
        raise sweep.SweepError(f"--seeds must be >= 1 and --seed-base >= 0, got {args.seeds} and {args.seed_base}")
    if args.jobs < 1:
        raise sweep.SweepError(f"--jobs must be >= 1, got {args.jobs}")
    settings = [sweep.parse_setting(text) for text in args.set]
    if args.controller:
        settings.insert(0, ("controller.name", tuple(args.controller)))
    keys = [key for key, _ in settings]
    if len(set(keys)) != len(keys):
        raise sweep.SweepError(f"a setting is given twice: {', '.join(sorted(k for k in keys if keys.count(k) > 1))}")
    return sweep.Spec(
        scenario=args.scenario,
        profile=args.profile,
        robots=sweep.parse_robots(args.robots) if args.robots is not None else (_own_count(args.scenario),),
        seeds=args.seeds,
        seed_base=args.seed_base,
        max_time=args.max_time,
        settings=tuple(settings),
    )


def _own_count(scenario: str) -> int:
    """How many robots the scenario places when no --robots is given."""
    try:
        return len(scenarios.load(scenario).robots)
    except (scenarios.ScenarioError, OSError) as error:
        raise sweep.SweepError(str(error)) from error


def _writable(*paths: str | None, force: bool, inputs: tuple[str, ...] = ()) -> None:
    """Fail before the runs, not after them, when a file cannot be written where asked."""
    try:
        check_outputs(*paths, force=force, inputs=inputs)
    except BadInput as error:
        raise sweep.SweepError(str(error)) from None


def _compare(paths: list[str], plot: str | None, force: bool) -> int:
    _writable(plot, force=force, inputs=tuple(paths))
    documents = [sweep_report.load(path) for path in paths]
    if plot:
        with removed_on_failure(plot):
            sweep_report.plot(documents, plot)
    print(sweep_report.compare(*documents, names=("A", "B")))
    return 0


def run(args: argparse.Namespace) -> int:
    try:
        if args.compare:
            return _compare(args.compare, args.plot, args.force)
        spec = spec_from_args(args)
        _writable(args.out, args.plot, force=args.force)
        sweep.check(spec)
        jobs = spec.jobs()
        bar = Bar(len(jobs))
        if bar.tty:  # a line that close() takes back if the sweep cannot start (a log keeps only lines of runs)
            bar.show(0)
        try:
            if args.dask:
                results = sweep.run_dask(jobs, args.dask, bar)
            else:
                results = sweep.run_local(jobs, min(args.jobs, len(jobs)), bar)
        finally:
            bar.close()
    except ConnectionError as error:
        raise Failed(str(error)) from None
    document = sweep_report.with_stats(sweep.results_document(spec, jobs, results, sys.argv))
    try:
        if args.out:
            write_json(args.out, document)
        if args.plot:
            with removed_on_failure(args.plot):
                sweep_report.plot([document], args.plot)
    except OSError as error:
        raise Failed(f"cannot write {error.filename}: {error.strerror}") from None
    print(sweep_report.report(document))
    return 0
