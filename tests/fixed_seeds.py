"""Fixed-seed lifelike runs of one controller on the `random` scenario, two at a time in spawned processes: the
regression runs of tests/test_exchange.py and tests/test_ladder.py."""

from __future__ import annotations

import multiprocessing
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from fallin.tools.experiments import sweep
from fallin.tools.experiments.inprocess import simulate
from fallin.world import scenario as sc


def lifelike_reports(controller: str, n: int, seeds: Iterable[int], fiducial_range: float) -> list[dict[str, Any]]:
    """Each seed's run summary (`RunSummary.to_dict()`, 300 s at most) with its physical bound as "bound"."""
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        return list(pool.map(_run, [(controller, n, seed, fiducial_range) for seed in seeds]))


def _run(args: tuple[str, int, int, float]) -> dict[str, Any]:
    controller, n, seed, fiducial_range = args
    data = {"name": "random", "random": {"count": n}, "sensors": {"fiducial_range": fiducial_range}}
    scenario = sc.from_dict(data, robots=n, seed=seed, controller=controller, max_time=300.0)
    return {**simulate(scenario).to_dict(), "bound": sweep.physical_bound(scenario)}
