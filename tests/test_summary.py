"""The served part of RunSummary: which robots were alive at the end, and what that does to success."""

from __future__ import annotations

import dataclasses
import json

import pytest

from fallin.agents import wire
from fallin.tools.experiments.inprocess import simulate
from fallin.world import scenario as sc
from fallin.world.monitor import Percentiles, RunSummary, ServedRun, Timing, exit_status


@pytest.fixture(scope="module")
def converged() -> RunSummary:
    report = simulate(sc.load("paper-a", profile="ideal"))
    assert report.succeeded()
    return report


def _served(alive: tuple[int, ...] | None) -> ServedRun:
    timing = Timing(wall_time=1.0, ticks_per_second=10.0, obs_to_cmd=Percentiles(), overruns=0)
    return ServedRun(
        "r", "lockstep", {}, {}, {}, robots_lost=1, robots_joined=0, timing=timing, robots_alive_at_end=alive
    )


def _json(report: RunSummary) -> dict:
    return json.loads(json.dumps(wire.json_safe(report.to_dict())))  # as the "finished" event carries it


def test_a_converged_run_with_a_dead_robot_is_no_success(converged: RunSummary) -> None:
    ids = tuple(robot.id for robot in converged.robots)
    whole = dataclasses.replace(converged, served=_served(ids))
    short = dataclasses.replace(converged, served=_served(ids[:-1]))
    assert whole.all_alive and whole.succeeded() and exit_status(whole) == 0
    assert not short.all_alive and not short.succeeded() and exit_status(short) == 1
    data = _json(short)
    assert (data["robots_alive_at_end"], data["all_alive"]) == (list(ids[:-1]), False)
    assert RunSummary.from_dict(data) == short


def test_a_summary_from_before_the_field_reads_back_as_all_alive(converged: RunSummary) -> None:
    data = _json(dataclasses.replace(converged, served=_served(None)))
    del data["robots_alive_at_end"], data["all_alive"]
    assert RunSummary.from_dict(data).succeeded()
    with pytest.raises(ValueError, match="robots_alive_at_end"):
        RunSummary.from_dict({**data, "robots_alive_at_end": ["1"]})
