"""The functions of fallin's Python API (imported as `fallin`): each is a thin, documented entry to what a command
does, so a script gets exactly the runs, sweeps and analyses that `fallin sim`, `fallin sweep` and `fallin analyze`
give."""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fallin.agents.controllers import plugins, registry
from fallin.agents.controllers.contract import Check, Controller, checks, controller_of, owners
from fallin.agents.wire import WorldState
from fallin.tools.experiments import analysis, inprocess, sweep_report
from fallin.tools.experiments import sweep as sweeps
from fallin.world import scenario as scenarios
from fallin.world.log import Stream
from fallin.world.monitor import RunSummary


def load_scenario(
    name_or_path: str = "paper-a",
    *,
    profile: str | None = None,
    robots: int | None = None,
    seed: int | None = None,
    max_time: float | None = None,
    controller: str | None = None,
) -> scenarios.Scenario:
    """A built-in scenario by name (`fallin scenarios`) or a TOML file by path, with `fallin sim`'s overrides;
    ScenarioError (a ValueError) naming every bad value."""
    return scenarios.load(
        name_or_path, profile=profile, robots=robots, seed=seed, max_time=max_time, controller=controller
    )


def run_sim(
    scenario: scenarios.Scenario | str = "paper-a",
    *,
    record: str | os.PathLike[str] | None = None,
    run: str = "sim",
    log: Stream = sys.stderr,
    **overrides: Any,
) -> RunSummary:
    """Run a scenario in this process, as `fallin sim` does, and return its summary (`.sorted`, `.converged`,
    `.to_dict()`). A name or path is loaded with `overrides` (those of `load_scenario`); `record` also writes the
    run into an MCAP file (run name `run`) that `read_recording` and `fallin analyze` read."""
    if isinstance(scenario, str | os.PathLike):
        scenario = load_scenario(os.fspath(scenario), **overrides)
    elif overrides:
        raise TypeError(f"run_sim: overrides {sorted(overrides)} apply to a scenario name, not a loaded Scenario")
    if record is None:
        return inprocess.simulate(scenario, log=log)
    from fallin.tools.mcap.sim import SimRecording

    recording = SimRecording(os.fspath(record), run, scenario, overwrite=True)
    summary = None
    try:
        summary = inprocess.simulate(scenario, (recording.observe,), (recording.start,), log=log)
    finally:
        recording.finish(summary)
    return summary


def sweep(
    scenario: str = "random",
    *,
    robots: Sequence[int] = (8,),
    seeds: int = 10,
    seed_base: int = 1,
    profile: str | None = None,
    max_time: float | None = None,
    controllers: Sequence[str] = (),
    settings: Mapping[str, Sequence[Any]] | None = None,
    workers: int = 1,
) -> dict[str, Any]:
    """Run a sweep as `fallin sweep` does and return its results document (what `--out` writes; `sweep_table`
    prints it). `settings` maps a scenario key (`controller.epsilon`) to its values; `controllers` sweeps
    `controller.name`. With `workers` > 1 the runs go to spawned processes, so a script must call this under
    `if __name__ == "__main__":`."""
    swept = [("controller.name", tuple(controllers))] if controllers else []
    swept += [(key, tuple(values)) for key, values in (settings or {}).items()]
    spec = sweeps.Spec(scenario, profile, tuple(robots), seeds, seed_base, max_time, tuple(swept))
    sweeps.check(spec)
    jobs = spec.jobs()
    results = sweeps.run_local(jobs, min(workers, len(jobs)), lambda done, result: None)
    return sweeps.results_document(spec, jobs, results, ["fallin.sweep"])


def sweep_table(document: Mapping[str, Any]) -> str:
    """The table `fallin sweep` prints for a results document: success with its 95% interval, times, the bound."""
    return sweep_report.report(document)


@dataclass(frozen=True)
class Recording:
    """A recorded run, read back: `report` is what `fallin analyze --json` prints for it; `t` (s) and `xy`
    (one row per world state, one column per robot of `ids`, then x, y; NaN where a state lacks a robot) are
    the paths, `states` every world state."""

    report: dict[str, Any]
    ids: list[int]
    t: np.ndarray
    xy: np.ndarray
    states: list[WorldState]


def read_recording(path: str | os.PathLike[str]) -> Recording:
    """Read and analyse an MCAP recording of a run (`fallin run --record`, `fallin sim --record`, `run_sim(...,
    record=...)`); RecordingError (a ValueError) for a file with no run in it."""
    data = analysis.load(path)
    return Recording(analysis.analyze(data), data.ids, data.t, data.xy, data.states)


def controller(name: str) -> Controller:
    """The controller a name selects (built in, an installed plugin or `module:NAME`), held to the contract."""
    return registry.get(name)


def check_controller(source: Any) -> list[Check]:
    """The contract's checks for a controller, by name or as an object with the functions (a module, a class, a
    Controller): what `fallin controller-check` prints, one Check per rule (`.passed`, `.problem`)."""
    modules: list[Any] = []
    if isinstance(source, str):
        if source in registry.CONTROLLERS:
            source = registry.CONTROLLERS[source]
        else:
            source, modules = plugins.resolve(source, tuple(registry.CONTROLLERS))
    elif isinstance(source, type(sys)):
        modules = [source]
    found = controller_of(source)
    return checks(found, owners(found, *modules))
