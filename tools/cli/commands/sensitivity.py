"""Run each controller under the field profile with one group of its errors scaled by each multiplier (0 to 3 x
its field value), every other error at its field value, over the same seeds at one n, in one pool of worker
processes; print a markdown table: a row per group and multiplier, per controller the success k/N and the median
convergence time (with its ratio to the physical bound).

Groups: drive (speed_scale, turn_scale, speed_slip, turn_slip), odometry (odom_error_x, odom_error_y,
odom_error_heading, odom_noise_linear, odom_noise_angular), laser (laser_sigma, laser_bias, laser_dropout),
fiducials (fiducial_miss), clocks (clock_offset, clock_drift), and gps (localization gps against the field's odom).
Delivery (obs_latency, obs_jitter, obs_drop) acts only on the realtime clock, so this in-process study leaves it
out. `--out` keeps every run as `fallin sweep --out` does (each with the `fallin sweep` command that reruns it).

  fallin sensitivity --robots 8 --seeds 10 --max-time 300 --out sens.json --plot sens.png --table sens.md
  fallin sensitivity --controller ladder --groups drive laser --multipliers 0 1 2
"""

from __future__ import annotations

import argparse
import os
import sys

from fallin.tools.cli.errors import Failed
from fallin.tools.cli.outputs import add_force_argument, check_outputs, removed_on_failure, write_json
from fallin.tools.cli.progress import Bar
from fallin.tools.experiments import sensitivity, sensitivity_report, sweep, sweep_report


def _words(values: list[str] | None) -> list[str]:
    """`--groups drive laser` and `--groups drive,laser` alike."""
    return [word for value in values or [] for word in value.split(",") if word]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="random", help="built-in name or a .toml path (default random)")
    parser.add_argument("--robots", type=int, default=8, help="the number of robots (default 8)")
    parser.add_argument("--seeds", type=int, default=10, help="seeds per cell (default 10)")
    parser.add_argument("--seed-base", type=int, default=1, help="the first seed; seeds are K..K+N-1 (default 1)")
    parser.add_argument("--max-time", type=float, help="simulated seconds per run before giving up (default 900)")
    parser.add_argument(
        "--controller",
        nargs="+",
        metavar="NAME",
        help=f"controllers (default {' '.join(sensitivity.DEFAULT_CONTROLLERS)})",
    )
    parser.add_argument(
        "--groups", nargs="+", metavar="GROUP", help=f"error groups (default {' '.join(sensitivity.DEFAULT_GROUPS)})"
    )
    parser.add_argument(
        "--multipliers",
        nargs="+",
        metavar="X",
        help=f"multiples of each field value (default {' '.join(f'{m:g}' for m in sensitivity.DEFAULT_MULTIPLIERS)})",
    )
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: cores)")
    parser.add_argument("--out", metavar="RESULTS.json", help="write every run, and how to rerun it, as JSON")
    parser.add_argument("--plot", metavar="OUT.png", help="plot success and time/bound against the multiplier")
    parser.add_argument("--table", metavar="OUT.md", help="write the markdown table (what stdout shows)")
    add_force_argument(parser, "--out, --plot and --table files")


def study_from_args(args: argparse.Namespace) -> sensitivity.Study:
    """The study the arguments ask for; SweepError for a bad count, group, multiplier or scaled setting."""
    if args.robots < 1 or args.seeds < 1 or args.seed_base < 0:
        raise sweep.SweepError(
            f"--robots and --seeds must be >= 1 and --seed-base >= 0, got {args.robots}, {args.seeds}, {args.seed_base}"
        )
    if args.jobs < 1:
        raise sweep.SweepError(f"--jobs must be >= 1, got {args.jobs}")
    multipliers = []
    for word in _words(args.multipliers) if args.multipliers else sensitivity.DEFAULT_MULTIPLIERS:
        try:
            multipliers.append(float(word))
        except ValueError:
            raise sweep.SweepError(f"--multipliers: {word!r} is not a number") from None
    return sensitivity.plan(
        scenario=args.scenario,
        robots=args.robots,
        seeds=args.seeds,
        seed_base=args.seed_base,
        max_time=args.max_time,
        controllers=tuple(args.controller or sensitivity.DEFAULT_CONTROLLERS),
        groups=tuple(_words(args.groups) if args.groups else sensitivity.DEFAULT_GROUPS),
        multipliers=tuple(multipliers),
    )


def run(args: argparse.Namespace) -> int:
    study = study_from_args(args)
    check_outputs(args.out, args.plot, args.table, force=args.force)
    sweep.check(study)  # every condition's scenario built once: a bad controller is one line before any run
    jobs = study.jobs()
    bar = Bar(len(jobs))
    if bar.tty:
        bar.show(0)
    try:
        results = sweep.run_local(jobs, min(args.jobs, len(jobs)), bar)
    finally:
        bar.close()
    document = sweep_report.with_stats(sensitivity.document(study, jobs, results, sys.argv))
    text = sensitivity_report.markdown(document)
    try:
        if args.out:
            write_json(args.out, document)
        if args.plot:
            with removed_on_failure(args.plot):
                sensitivity_report.plot(document, args.plot)
        if args.table:
            with removed_on_failure(args.table), open(args.table, "w") as out:
                out.write(text)
    except OSError as error:
        raise Failed(f"cannot write {error.filename}: {error.strerror}") from None
    print(text, end="")
    return 0
