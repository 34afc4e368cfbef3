"""Controllers side by side: lifelike `random` runs, in process, on the same seeds, in a pool of worker
processes (spawned, niced). Prints a table per robot count with the paper controller as the baseline
measured in the same run: success, median convergence time and its ratio to the paper's, the final set
error, and the physical bound (the largest distance any robot must travel, over the top speed).

    python -m tools.compare_controllers --robots 8,16 --seeds 5001-5010 [--controllers paper,exchange]
        [--set sensors.fiducial_range=8] [--max-time 900] [--jobs 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

BASELINE = "paper"


def _seeds(text: str) -> list[int]:
    seeds: list[int] = []
    for part in text.split(","):
        low, _, high = part.partition("-")
        seeds.extend(range(int(low), int(high or low) + 1))
    return seeds


def _settings(pairs: list[str]) -> dict[str, dict[str, Any]]:
    """`section.key=value` pairs as scenario tables; values are TOML literals (8, 0.5, true, "name")."""
    import tomllib

    tables: dict[str, dict[str, Any]] = {}
    for pair in pairs:
        key, _, value = pair.partition("=")
        section, _, name = key.partition(".")
        if not (section and name and value):
            raise ValueError(f"--set takes section.key=value, got {pair!r}")
        tables.setdefault(section, {})[name] = tomllib.loads(f"v = {value}")["v"]
    return tables


def run_one(job: tuple[str, int, int, float, dict[str, dict[str, Any]]]) -> dict[str, Any]:
    """One run (in a worker process): the summary fields the table needs."""
    name, n, seed, max_time, tables = job
    os.nice(10)
    from tools.sim import simulate
    from world import scenario as sc

    data = {"name": "random", "profile": "lifelike", "random": {"count": n, "spacing": 1.0}, **tables}
    scenario = sc.from_dict(data, robots=n, seed=seed, max_time=max_time, controller=name)
    report = simulate(scenario)
    start = sorted(r.x for r in scenario.robots)
    travel = max(abs(r.x - start[r.id - 1]) for r in scenario.robots)  # robot r ends on the r-th start
    return {
        "controller": name,
        "n": n,
        "seed": seed,
        "ok": report["sorted"] and report["converged"],
        "time": report["convergence_time"],
        "set_error": report["position_set_error"],
        "collisions": report["collisions"],
        "bound": travel / scenario.profile.body.max_speed,
    }


def table(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (n, controller): success count, median time of the successful runs, its ratio to the
    baseline's median on the same n, median final set error, median physical bound."""
    rows = []
    for n in sorted({r["n"] for r in results}):
        medians: dict[str, float | None] = {}
        for name in dict.fromkeys(r["controller"] for r in results):
            runs = [r for r in results if r["n"] == n and r["controller"] == name]
            times = [r["time"] for r in runs if r["ok"]]
            medians[name] = statistics.median(times) if times else None
            base = medians.get(BASELINE)
            rows.append(
                {
                    "n": n,
                    "controller": name,
                    "success": sum(r["ok"] for r in runs),
                    "runs": len(runs),
                    "median_time": medians[name],
                    "ratio": medians[name] / base if medians[name] is not None and base else None,
                    "set_error": statistics.median(r["set_error"] for r in runs),
                    "collisions": statistics.median(r["collisions"] for r in runs),
                    "bound": statistics.median(r["bound"] for r in runs),
                }
            )
    return rows


def _show(value: float | None, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.compare_controllers", description=__doc__.split("\n")[0])
    parser.add_argument("--robots", default="8,16", help="robot counts, comma-separated")
    parser.add_argument("--seeds", default="5001-5005", help="seeds: 5001-5010 or 1,2,3")
    parser.add_argument("--controllers", default=f"{BASELINE},exchange")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    parser.add_argument("--max-time", type=float, default=900.0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", action="store_true", help="print every run and the table as JSON")
    args = parser.parse_args(argv)
    try:
        tables = _settings(args.set)
        jobs = [
            (name, n, seed, args.max_time, tables)
            for n in (int(v) for v in args.robots.split(","))
            for name in args.controllers.split(",")
            for seed in _seeds(args.seeds)
        ]
    except ValueError as exc:
        print(f"compare_controllers: {exc}", file=sys.stderr)
        return 2
    results = []
    with ProcessPoolExecutor(args.jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        for future in as_completed([pool.submit(run_one, job) for job in jobs]):
            results.append(future.result())
            print(json.dumps(results[-1]), file=sys.stderr, flush=True)  # progress, one run per line
    results.sort(key=lambda r: (r["n"], r["controller"] != BASELINE, r["controller"], r["seed"]))
    rows = table(results)
    if args.json:
        print(json.dumps({"argv": sys.argv, "runs": results, "table": rows}))
        return 0
    head = ("n", "controller", "success", "median s", "ratio", "set m", "coll", "bound s")
    print("{:>3} {:<10} {:>8} {:>9} {:>6} {:>6} {:>5} {:>8}".format(*head))
    for row in rows:
        runs = f"{row['success']}/{row['runs']}"
        print(
            f"{row['n']:>3} {row['controller']:<10} {runs:>8} {_show(row['median_time']):>9}"
            f" {_show(row['ratio'], 2):>6} {_show(row['set_error'], 2):>6} {_show(row['collisions'], 0):>5}"
            f" {_show(row['bound']):>8}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
