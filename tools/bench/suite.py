"""`fallin bench`: every benchmark of fallin in one table, each figure beside a baseline measured in the same run.

    fallin bench [--quick] [--json] [--only world,codec,...]

Sections (`--only` takes their names):

* `world`: the in-process loop (world + controllers, lifelike, `random`) at n = 10, 100, 1000: simulated seconds
  per wall second, the tick's split and peak RSS, one process per n. Baseline: real time at n = 10; beyond,
  n = 10's cost per robot (a loop that grows linearly in n keeps ratio 1).
* `sensors`: the sensor phase, spatial index against the dense oracle (fallin.tools.bench.sensors), where it exists.
* `kernels`: each compiled kernel of the world (range query, occlusion, laser) against the numpy code it replaces,
  on the same poses (fallin.tools.bench.kernels), and the kernels' compile (or cache load) time.
* `codec`: the wire codec against the standard library's json (fallin.tools.bench.codec).
* `lockstep`: lockstep ticks/s across processes against in-process `simulate`, and the observation-to-command
  round trip against a raw zenoh ping-pong (fallin.tools.bench.lockstep, which runs fallin.tools.bench.pingpong).
* `record`: the recorder's message rate against a bare zenoh subscriber of the same stream, flat out.
* `memory`: VmRSS of each `fallin robot` of a small lockstep run against a bare `import zenoh, numpy` process
  with one open session.
* `server`: the world server at n = 1000, lockstep, answered by one load-generator process
  (fallin.tools.bench.probes loadgen), against the in-process loop at n = 1000.

Each benchmark runs as a child process (the distributed ones start their own router), so a missing or failing
one gives a row "not available" with the reason instead of stopping the others. `--quick` (CI's smoke test)
runs a few ticks of each, in under a minute on 2 cores.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fallin.tools import bench
from fallin.tools.bench import suite_zenoh
from fallin.tools.bench.suite_zenoh import Context, SectionError, python_json
from fallin.tools.cli.errors import BadInput
from fallin.tools.cli.terminal import table
from fallin.tools.zenoh.signals import stop_on_signals

Row = dict[str, Any]


@dataclass(frozen=True)
class Plan:
    """How much of each benchmark one run does."""

    loop_ticks: dict[int, int]
    sensors_sizes: tuple[int, ...]
    sensors_repeat: int
    codec_samples: int
    lockstep_robots: tuple[int, ...]
    lockstep_ticks: int
    pings: int
    record_robots: int
    record_ticks: int
    memory_robots: int
    server_robots: int
    server_ticks: int


QUICK = Plan(
    loop_ticks={10: 30, 100: 6, 1000: 2}, sensors_sizes=(100,), sensors_repeat=2, codec_samples=15,
    lockstep_robots=(4,), lockstep_ticks=40, pings=300, record_robots=16, record_ticks=300, memory_robots=2,
    server_robots=1000, server_ticks=3,
)  # fmt: skip
FULL = Plan(
    loop_ticks={10: 300, 100: 60, 1000: 6}, sensors_sizes=(100, 1000), sensors_repeat=5, codec_samples=200,
    lockstep_robots=(4, 16, 64), lockstep_ticks=200, pings=2000, record_robots=64, record_ticks=400, memory_robots=4,
    server_robots=1000, server_ticks=12,
)  # fmt: skip
BOUNDS = {
    "world": "CPU: one thread; the sensors' work grows with n x neighbours (dense: n^2)",
    "sensors": "CPU: one thread, numpy",
    "kernels": "CPU: one thread; occlusion walks a grid per pair, the range query pays libm's hypot per pair",
    "codec": "serialisation: CPU, one thread (msgspec against the C json of the standard library)",
    "lockstep": "CPU and context switches: n robots + world + router share 2 cores; each hop wakes a zenoh "
    "thread, which takes the process's GIL",
    "record": "GIL: the zenoh callback and the MCAP writer thread share one interpreter; the Python publisher "
    "may bound both sides",
    "memory": "imports: what a robot loads beyond zenoh + numpy",
    "server": "CPU + GIL: the world's one thread senses, encodes and publishes every observation; the load "
    "generator shares the 2 cores",
}


def figure(section: str, what: str, value: float, unit: str, baseline: float, baseline_is: str, **extra: Any) -> Row:
    """One measured row: `value` beside `baseline`, their ratio value / baseline."""
    ratio = value / baseline if baseline > 0 and math.isfinite(baseline) else None
    return {
        "section": section,
        "figure": what,
        "available": True,
        "value": value,
        "unit": unit,
        "baseline": baseline,
        "baseline_is": baseline_is,
        "ratio": ratio,
        **extra,
    }


def unavailable(section: str, what: str, reason: str) -> Row:
    return {"section": section, "figure": what, "available": False, "reason": reason}


# --- the sections ---------------------------------------------------------------------------------------------


def world_rows(plan: Plan, ctx: Context) -> list[Row]:
    """The smallest n against real time; each larger n against the smallest's cost per robot, scaled to n."""
    rows: list[Row] = []
    for n, ticks in sorted(plan.loop_ticks.items()):
        got = python_json(
            ["fallin.tools.bench.probes", "loop", "--robots", str(n), "--ticks", str(ticks)], 600, ctx.stop
        )
        ctx.loops[n] = got
        split = f"world {got['world_ms']:.1f} ms + controllers {got['controllers_ms']:.1f} ms a tick"
        detail = f"{ticks} ticks; {split}; peak RSS {got['peak_rss_mb']:.0f} MB"
        smallest = min(ctx.loops)
        baseline, label = 1.0, "real time"
        if n != smallest:
            baseline, label = ctx.loops[smallest]["rtf"] * smallest / n, f"n={smallest}'s cost per robot"
        rows.append(figure("world", f"real-time factor, n={n}", got["rtf"], "x", baseline, label, detail=detail))
    return rows


def sensors_rows(plan: Plan, ctx: Context) -> list[Row]:
    argv = ["fallin.tools.bench.sensors", "--json", "--layouts", "spread", "--repeat", str(plan.sensors_repeat)]
    got = python_json([*argv, "--sizes", ",".join(map(str, plan.sensors_sizes))], 600, ctx.stop)
    return [
        figure(
            "sensors",
            f"sensor phase, n={row['n']} ({row['layout']})",
            row["indexed_ms"],
            "ms",
            row["dense_ms"],
            "dense oracle",
            detail=f"same readings: {row['same']}",
        )
        for row in got["sensors"]
    ]


def kernels_rows(plan: Plan, ctx: Context) -> list[Row]:
    argv = ["fallin.tools.bench.kernels", "--json", "--layouts", "line,spread", "--repeat", str(plan.sensors_repeat)]
    got = python_json([*argv, "--sizes", ",".join(map(str, plan.sensors_sizes))], 600, ctx.stop)
    detail = f"the same result: {{}}; compile or cache load {got['compile_s']:.2f} s"
    return [
        figure(
            "kernels",
            f"{row['kernel']} kernel, n={row['n']} ({row['layout']})",
            row["kernel_ms"],
            "ms",
            row["numpy_ms"],
            "numpy code it replaces",
            detail=detail.format(row["same"]),
        )
        for row in got["rows"]
    ]


def codec_rows(plan: Plan, ctx: Context) -> list[Row]:
    got = python_json(
        ["fallin.tools.bench.codec", "--json", "--ticks", "2", "--samples", str(plan.codec_samples)], 300, ctx.stop
    )
    return [
        figure(
            "codec",
            f"{row['message']} {row['op']} ({row['bytes']} B)",
            row["wire_us"],
            "µs",
            row["json_us"],
            "stdlib json",
        )
        for row in got
    ]


def lockstep_rows(plan: Plan, ctx: Context) -> list[Row]:
    argv = ["fallin.tools.bench.lockstep", "--json", "--robots", ",".join(map(str, plan.lockstep_robots))]
    got = python_json([*argv, "--ticks", str(plan.lockstep_ticks), "--pings", str(plan.pings)], 1800, ctx.stop)
    pings = {int(size): ping for size, ping in got["pingpong"].items()}
    rows = []
    for row in got["rows"]:
        n, late = row["n"], f"{row['late']} late or missed commands"
        rows.append(
            figure(
                "lockstep",
                f"lockstep ticks/s, n={n} (processes)",
                row["distributed_rate"],
                "ticks/s",
                row["sim_rate"],
                "in-process simulate",
                detail=f"{row['ticks']} ticks; {late}",
            )
        )
        ping = pings.get(row["obs_bytes"])
        what = f"obs -> cmd median, n={n}"
        if ping is None:
            rows.append(unavailable("lockstep", what, "the raw ping-pong of that payload failed"))
            continue
        detail = f"p99 {row['rtt_p99_us']:.0f} µs vs {ping['p99_us']:.0f} µs; payload {row['obs_bytes']} B"
        rows.append(
            figure(
                "lockstep", what, row["rtt_median_us"], "µs", ping["median_us"], "raw zenoh ping-pong", detail=detail
            )
        )
    return rows


def server_rows(plan: Plan, ctx: Context) -> list[Row]:
    n = plan.server_robots
    loop = ctx.loops.get(n)
    if loop is None:
        loop = python_json(
            ["fallin.tools.bench.probes", "loop", "--robots", str(n), "--ticks", str(plan.server_ticks)], 600, ctx.stop
        )
    served = suite_zenoh.world_server(ctx, n, plan.server_ticks)
    what = f"world server ticks/s, n={n}, lockstep, load generator"
    detail = f"{served['ticks']} ticks of stop commands (no controllers); {served['late']} late or missed commands"
    return [
        figure("server", what, served["ticks_per_s"], "ticks/s", loop["ticks_per_s"], "in-process loop", detail=detail)
    ]


def record_rows(plan: Plan, ctx: Context) -> list[Row]:
    got = suite_zenoh.recorder_against_bare(ctx, plan.record_robots, plan.record_ticks)
    rec, bare = got["recorder"], got["bare"]
    detail = f"{plan.record_robots}-robot traffic, {rec['mean_bytes']:.0f} B a message; lost {rec['lost']}, "
    detail += f"missed {rec['missed']}; bare subscriber lost {bare['lost']}"
    return [
        figure(
            "record",
            "recorder msg/s, flat out",
            rec["rate"],
            "msg/s",
            bare["rate"],
            "bare zenoh subscriber",
            detail=detail,
        )
    ]


def memory_rows(plan: Plan, ctx: Context) -> list[Row]:
    got = suite_zenoh.robot_memory(ctx, plan.memory_robots)
    robots = got["robots_mb"]
    detail = f"{len(robots)} robots: {', '.join(f'{mb:.0f}' for mb in robots)} MB (peak of samples over 1 s running)"
    return [
        figure(
            "memory",
            "VmRSS per robot process",
            max(robots),
            "MB",
            got["bare_mb"],
            "bare zenoh + numpy session",
            detail=detail,
        )
    ]


SECTIONS: dict[str, Callable[[Plan, Context], list[Row]]] = {
    "world": world_rows,
    "sensors": sensors_rows,
    "kernels": kernels_rows,
    "codec": codec_rows,
    "lockstep": lockstep_rows,
    "record": record_rows,
    "memory": memory_rows,
    "server": server_rows,
}


# --- running and printing -------------------------------------------------------------------------------------


def measure(names: Sequence[str], plan: Plan, ctx: Context) -> list[Row]:
    """The rows of each section in `names`; a section that cannot run gives one row saying why."""
    rows: list[Row] = []
    for name in names:
        if ctx.stop.is_set():
            rows.append(unavailable(name, name, "interrupted"))
            continue
        print(f"fallin bench: {name} ...", file=sys.stderr, flush=True)
        try:
            rows += SECTIONS[name](plan, ctx)
        except (SectionError, OSError, KeyError, TypeError, ValueError) as error:  # a bad child's output too
            rows.append(unavailable(name, name, str(error) or type(error).__name__))
    return rows


def _number(value: float, unit: str) -> str:
    text = f"{value:.3g}" if abs(value) < 100 else f"{value:,.0f}"
    return f"{text} {unit}"


def format_table(rows: Sequence[Row]) -> str:
    headers = ("section", "figure", "value", "baseline", "baseline is", "ratio", "detail")
    body = []
    for row in rows:
        if not row["available"]:
            body.append((row["section"], row["figure"], "not available", "", "", "", row["reason"]))
            continue
        ratio = f"{row['ratio']:.2f}x" if row["ratio"] is not None else "-"
        body.append(
            (
                row["section"],
                row["figure"],
                _number(row["value"], row["unit"]),
                _number(row["baseline"], row["unit"]),
                row["baseline_is"],
                ratio,
                row.get("detail", ""),
            )
        )
    for column in (4, 6):  # text: flush left too (terminal.table aligns only leading columns left)
        width = max(len(line[column]) for line in body) if body else 0
        body = [(*line[:column], line[column].ljust(width), *line[column + 1 :]) for line in body]
    return table(headers, body, left=2)


def report(rows: Sequence[Row], quick: bool) -> dict[str, Any]:
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    sections = sorted({row["section"] for row in rows}, key=list(SECTIONS).index)
    return {
        "date": now,
        "quick": quick,
        "cpus": os.cpu_count(),
        "load": list(os.getloadavg()),
        "rows": list(rows),
        "bounds": {name: BOUNDS[name] for name in sections},
    }


def print_report(document: dict[str, Any]) -> None:
    load = ", ".join(f"{x:.1f}" for x in document["load"])
    mode = "--quick" if document["quick"] else "full"
    print(f"fallin bench ({mode}), {document['date']}, {document['cpus']} CPUs, load average {load}")
    print("ratio = value / baseline; both measured in this run, so compare ratios on a shared machine")
    print(format_table(document["rows"]))
    print("\nwhat bounds each figure:")
    for name, text in document["bounds"].items():
        print(f"  {name}: {text}")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="a few ticks of each (under a minute; CI's smoke test)")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("--only", help=f"comma-separated sections: {','.join(SECTIONS)} (default all)")


def chosen(only: str | None) -> list[str]:
    if only is None:
        return list(SECTIONS)
    names = [name.strip() for name in only.split(",") if name.strip()]
    unknown = [name for name in names if name not in SECTIONS]
    if unknown or not names:
        raise BadInput(f"--only: unknown section {', '.join(unknown) or '(none)'}; choose from {', '.join(SECTIONS)}")
    return names


def run(args: argparse.Namespace) -> int:
    names = chosen(args.only)
    plan = QUICK if args.quick else FULL
    with (
        stop_on_signals() as stop,
        tempfile.TemporaryDirectory(prefix="fallin-bench-") as tmp,
        Context(Path(tmp), stop) as ctx,
    ):
        rows = measure(names, plan, ctx)
    document = report(rows, args.quick)
    if args.json:
        print(json.dumps(document))
    else:
        print_report(document)
    return 1 if stop.is_set() else 0


def main(argv: list[str] | None = None) -> int:
    parser = bench.parser("suite", __doc__)
    add_arguments(parser)
    try:
        return run(parser.parse_args(argv))
    except BadInput as error:
        print(f"fallin bench: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
