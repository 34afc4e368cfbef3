"""A sweep: conditions x seeds -> jobs -> in-process `simulate` runs, on local worker processes or a Dask cluster.

A condition is a number of robots and one value for each swept setting (`--set section.key=v1,v2`,
`--controller A B`, which is the setting `controller.name`); every condition runs the same seeds, so two
conditions are compared on the same initial layouts. A job is one (condition, seed) and its result is a plain
dict (the run's `RunSummary.to_dict()`, its physical bound, its wall time), so the same function serves a
process pool and a Dask worker, and a run's summary is the same floats on either (`simulate` is deterministic).
"""

from __future__ import annotations

import contextlib
import copy
import itertools
import json
import math
import platform
import shlex
import signal
import threading
import time
import tomllib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from importlib import metadata
from multiprocessing import get_context
from typing import Any

from fallin.tools.cli.errors import BadInput
from fallin.tools.experiments.inprocess import simulate
from fallin.world import scenario as scenarios

# Top-level scenario keys that have flags of their own (a --set of these would fight the flag).
_FLAGGED = {"profile": "--profile", "seed": "--seed-base", "max_time": "--max-time", "random": "--robots"}
Setting = tuple[str, Any]


class SweepError(BadInput, ValueError):
    """Bad sweep input (a list, a setting, a results file), with a message a user can act on."""


def parse_value(text: str) -> Any:
    """A setting's value as TOML reads it (`0.1`, `true`, `"x"`), or the text itself when it is no TOML
    value (`exchange`), as in a scenario file."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def format_value(value: Any) -> str:
    """The text that `parse_value` reads back as `value`."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    text = str(value)
    return text if parse_value(text) == text else json.dumps(text)


def parse_setting(text: str) -> tuple[str, tuple[Any, ...]]:
    """`section.key=v1,v2` (or a top-level `key=v`) -> (key, values)."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not key or not values:
        raise SweepError(f"--set wants section.key=value[,value...], got {text!r}")
    if key.split(".")[0] in _FLAGGED and "." not in key:
        raise SweepError(f"--set {key}: use {_FLAGGED[key]} for that")
    return key, tuple(parse_value(v.strip()) for v in values.split(","))


def parse_robots(text: str) -> tuple[int, ...]:
    """`4,8,16` -> (4, 8, 16): positive integers, each once."""
    try:
        counts = tuple(int(part) for part in text.split(","))
    except ValueError:
        counts = ()
    if not counts or min(counts) < 1 or len(set(counts)) != len(counts):
        raise SweepError(f"--robots wants distinct positive integers separated by commas, got {text!r}")
    return counts


@dataclass(frozen=True)
class Condition:
    """One cell of the sweep: n robots, and a value for each swept setting (in the order given)."""

    robots: int
    settings: tuple[Setting, ...] = ()

    @property
    def label(self) -> str:
        """The settings as `key=value, ...` ("default" for none): one line of a plot, one group of the table."""
        return ", ".join(f"{key}={format_value(value)}" for key, value in self.settings) or "default"


@dataclass(frozen=True)
class Spec:
    """What a sweep runs; `command()` is the command line that runs it again."""

    scenario: str = "random"
    profile: str | None = None
    robots: tuple[int, ...] = (8,)
    seeds: int = 10
    seed_base: int = 1
    max_time: float | None = None
    settings: tuple[tuple[str, tuple[Any, ...]], ...] = ()

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.seed_base, self.seed_base + self.seeds))

    def conditions(self) -> list[Condition]:
        """Every combination of the swept values, then every n: the table's and the plot's order."""
        keys = [key for key, _ in self.settings]
        combos = itertools.product(*(values for _, values in self.settings))
        return [Condition(n, tuple(zip(keys, combo, strict=True))) for combo in combos for n in self.robots]

    def jobs(self) -> list[Job]:
        """Every (condition, seed), condition by condition; each carries the scenario file's contents, read here
        once, so that a worker on another machine needs no copy of the file."""
        data = scenarios.read(self.scenario)
        return [Job(self, condition, seed, data) for condition in self.conditions() for seed in self.seed_list]

    def command(self) -> list[str]:
        """`fallin sweep ...` with every option that changes a run (not --jobs, --out, --plot, --dask)."""
        argv = ["fallin", "sweep", "--scenario", self.scenario, "--robots", ",".join(map(str, self.robots))]
        argv += ["--seeds", str(self.seeds), "--seed-base", str(self.seed_base)]
        if self.profile is not None:
            argv += ["--profile", self.profile]
        if self.max_time is not None:
            argv += ["--max-time", repr(self.max_time)]
        for key, values in self.settings:
            argv += ["--set", f"{key}={','.join(format_value(v) for v in values)}"]
        return argv

    def rerun(self, condition: Condition, seed: int) -> str:
        """The shell command that runs exactly one run of this sweep again, as a sweep of one."""
        one = Spec(
            self.scenario,
            self.profile,
            (condition.robots,),
            1,
            seed,
            self.max_time,
            tuple((key, (value,)) for key, value in condition.settings),
        )
        return shlex.join(one.command())


@dataclass(frozen=True)
class Job:
    spec: Spec
    condition: Condition
    seed: int
    data: dict[str, Any]  # the scenario file, parsed (scenarios.read)

    def scenario(self) -> scenarios.Scenario:
        """The scenario of this run: the file's tables with the condition's settings, then validated."""
        data = copy.deepcopy(self.data)
        for key, value in self.condition.settings:
            section, _, name = key.rpartition(".")
            if not section:
                data[name] = value
                continue
            table = data.setdefault(section, {})
            if not isinstance(table, dict):
                raise scenarios.ScenarioError(f"[{section}] must be a table, got {table!r}")
            table[name] = value
        return scenarios.from_dict(
            data,
            profile=self.spec.profile,
            robots=self.condition.robots,
            seed=self.seed,
            max_time=self.spec.max_time,
        )


def physical_bound(scenario: scenarios.Scenario) -> float | None:
    """The physical bound (s) of a run: the largest distance any robot must travel to its sorted slot,
    divided by the top speed.

    The sorted slots are the initial x positions in ascending order, the k-th smallest being rank k's slot
    (where a set-keeping controller, like the ideal flow, ends). The distance is along x, |x0_k - slot_k|; the top
    speed is the smaller of the body's and the controller's `max_speed`. No controller whose robots end on their
    initial set can converge sooner. None when the top speed is unbounded (the ideal profile)."""
    speed = min(scenario.profile.body.max_speed, scenario.profile.controller.max_speed)
    if not math.isfinite(speed):
        return None
    return largest_travel([spec.x for spec in sorted(scenario.robots, key=lambda spec: spec.id)]) / speed


def largest_travel(x_by_rank: Sequence[float]) -> float:
    """The largest distance along x (m) from a robot's start to its sorted slot, `x_by_rank[k]` being the start
    of rank k + 1 and the k-th smallest start its slot."""
    return max((abs(x - slot) for x, slot in zip(x_by_rank, sorted(x_by_rank), strict=True)), default=0.0)


def run_job(job: Job) -> dict[str, Any]:
    """One run: its summary (JSON-ready: an infinite closest approach is null), physical bound and wall time."""
    start = time.perf_counter()
    scenario = job.scenario()
    summary = simulate(scenario).to_dict()
    if not math.isfinite(summary["closest_approach"]):
        summary["closest_approach"] = None
    return {
        "seed": job.seed,
        "summary": summary,
        "bound": physical_bound(scenario),
        "wall_time": time.perf_counter() - start,
    }


def check(spec: Spec) -> None:
    """Build every condition's scenario once, so that a bad setting is one error before any run starts."""
    try:
        data = scenarios.read(spec.scenario)
        for condition in spec.conditions():
            Job(spec, condition, spec.seed_base, data).scenario()
    except scenarios.ScenarioError as error:
        raise SweepError(str(error)) from None


Progress = Callable[[int, dict[str, Any]], None]


def _ignore_interrupts() -> None:
    # A worker leaves Ctrl-C to the parent, which terminates the pool: one clean exit, no traceback per worker.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _indexed(item: tuple[int, Job]) -> tuple[int, dict[str, Any]]:
    return item[0], run_job(item[1])


def run_local(jobs: Sequence[Job], workers: int, progress: Progress) -> list[dict[str, Any]]:
    """Every job on `workers` spawned processes (none for one worker: in this process); results in job order.
    On any exception here (Ctrl-C included) leaving the pool terminates its workers, so nothing runs on."""
    if workers <= 1:
        return _collect(((i, run_job(job)) for i, job in enumerate(jobs)), len(jobs), progress)
    with _terminate_as_interrupt(), get_context("spawn").Pool(workers, initializer=_ignore_interrupts) as pool:
        return _collect(pool.imap_unordered(_indexed, enumerate(jobs)), len(jobs), progress)


@contextlib.contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM ends the sweep as Ctrl-C does, the pool's workers terminated on the way out: its default action
    would end this process alone and leave the workers running. (Signals are the main thread's to handle.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_dask(jobs: Sequence[Job], address: str, progress: Progress) -> list[dict[str, Any]]:
    """Every job on the Dask cluster whose scheduler is at `address`; results in job order."""
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError:
        raise SweepError("--dask needs dask.distributed: pip install 'fallin[sweep]'") from None
    try:
        client = Client(address, timeout=15)
    except ValueError as error:  # an address Dask cannot parse
        raise SweepError(f"--dask {address}: {error}") from None
    except (OSError, TimeoutError) as error:
        raise ConnectionError(f"cannot reach the Dask scheduler at {address}: {error}") from None
    with client:
        # pure=False: each job is its own task even where two would hash alike.
        futures = client.map(run_job, jobs, pure=False)
        index = {future.key: i for i, future in enumerate(futures)}
        return _collect(((index[f.key], f.result()) for f in dask_completed(futures)), len(jobs), progress)


def _collect(done: Iterator[tuple[int, dict[str, Any]]], count: int, progress: Progress) -> list[dict[str, Any]]:
    results: list[dict[str, Any] | None] = [None] * count
    for finished, (i, result) in enumerate(done, start=1):
        results[i] = result
        progress(finished, result)
    return [result for result in results if result is not None]


def versions() -> dict[str, str]:
    import numpy
    import pymunk

    return {
        "fallin": metadata.version("fallin"),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "pymunk": pymunk.version,
    }


def results_document(spec: Spec, jobs: Sequence[Job], results: Sequence[dict[str, Any]], argv: list[str]) -> dict:
    """The results file: how to run it again (command, versions, seeds) and every run, grouped by condition."""
    groups: dict[Condition, list[dict[str, Any]]] = {condition: [] for condition in spec.conditions()}
    for job, result in zip(jobs, results, strict=True):
        groups[job.condition].append({**result, "rerun": spec.rerun(job.condition, job.seed)})
    return {
        "fallin_sweep": 1,
        "command": shlex.join(spec.command()),
        "argv": argv,
        "versions": versions(),
        "scenario": spec.scenario,
        "scenario_file": jobs[0].data if jobs else None,
        "profile": spec.profile,
        "max_time": spec.max_time,
        "seeds": spec.seed_list,
        "conditions": [
            {"robots": c.robots, "settings": dict(c.settings), "label": c.label, "runs": runs}
            for c, runs in groups.items()
        ],
    }
