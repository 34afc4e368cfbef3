"""Whole runs in one process: the ideal profile is the sorter's flow, the lifelike one still sorts."""

from __future__ import annotations

import io
import json
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from zenoh_helpers import fallin

from fallin.agents import wire
from fallin.tools.experiments import sorter
from fallin.tools.experiments.inprocess import simulate
from fallin.world import scenario as sc
from fallin.world.monitor import RunSummary

ROOT = Path(__file__).resolve().parents[1]


def run_with_trajectory(scenario: sc.Scenario) -> tuple[RunSummary, np.ndarray, np.ndarray]:
    """The summary, and x and y of every robot (by rank) after every tick."""
    xs, ys = [], []

    def record(observations, commands, memories, state) -> None:
        xs.append([r.x for r in state.robots])
        ys.append([r.y for r in state.robots])

    report = simulate(scenario, observers=(record,))
    return report, np.asarray(xs), np.asarray(ys)


def flow(scenario: sc.Scenario, steps: int, integrator: str, *, gain: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The sorter's flow (Eq. 5-9 in rank order) from the scenario's start, one row per tick after the start, at
    the controller's gain (or, gain=False, at gain 1)."""
    x0 = [r.x for r in scenario.robots]
    yp0 = np.full(scenario.n, scenario.initial_offset + scenario.epsilon)
    controller = scenario.profile.controller
    schedule = {"gain_min": controller.flow_gain_min, "gain_rate": controller.flow_gain_rate} if gain else {}
    _, x, yp = sorter.robot_flow_trajectory(
        x0, yp0, dt=scenario.profile.world.tick, steps=steps, integrator=integrator, **schedule
    )
    return x[1:], yp[1:]


def check_ideal(report: RunSummary, scenario: sc.Scenario, set_tolerance: float) -> None:
    assert report.succeeded(), report
    finals = [r.x for r in report.robots]
    assert finals == sorted(finals)
    assert report.position_set_error <= set_tolerance
    assert report.collisions == 0


@settings(max_examples=10)
@given(n=st.integers(2, 12), seed=st.integers(0, 10**6))
def test_ideal_sorts_any_permutation_and_is_the_flow(n: int, seed: int) -> None:
    scenario = sc.load("random", robots=n, seed=seed, profile="ideal")
    report, xs, ys = run_with_trajectory(scenario)
    check_ideal(report, scenario, set_tolerance=0.01)
    # The robots' motion is the sorter's flow, discretised as the robots do (Adams-Bashforth of the
    # profile's order on zero-order-hold ticks), to well within 1 cm; the rank-1 robot's y is not part of it.
    assert scenario.profile.controller.integration == "ab4"
    x_flow, yp_flow = flow(scenario, len(xs), scenario.profile.controller.integration)
    assert np.max(np.abs(xs - x_flow)) < 0.01
    assert np.max(np.abs(ys[:, 1:] - scenario.y0 - yp_flow[:, 1:])) < 0.01


def test_ideal_robots_run_the_flow_at_the_gain_they_are_given() -> None:
    # The gain the robots multiply their velocities by is the sorter's, tick for tick: a world run at a ramped
    # gain is the sorter's AB4 flow at that gain, not the flow at gain 1.
    data = {**sc.read("random"), "controller": {"flow_gain_min": 0.5}}
    scenario = sc.from_dict(data, profile="ideal", robots=6, seed=5, max_time=8.0)
    controller = scenario.profile.controller
    assert (controller.flow_gain_min, controller.flow_gain_rate) == (0.5, 0.005)
    _, xs, ys = run_with_trajectory(scenario)
    x_flow, yp_flow = flow(scenario, len(xs), controller.integration)
    assert np.max(np.abs(xs - x_flow)) < 1e-9
    assert np.max(np.abs(ys[:, 1:] - scenario.y0 - yp_flow[:, 1:])) < 1e-9
    x_fast, _ = flow(scenario, len(xs), controller.integration, gain=False)
    assert np.max(np.abs(xs - x_fast)) > 1.0


def test_ideal_sorts_sixteen_robots_at_the_default_tick() -> None:
    scenario = sc.load("random", robots=16, seed=1, profile="ideal")
    check_ideal(simulate(scenario), scenario, set_tolerance=0.002)  # AB4: 0.1 mm measured (AB2: 8 mm)


def test_ideal_keeps_the_set_of_twenty_robots_to_a_millimetre_at_the_default_tick() -> None:
    # The AB4 error grows with n (24 robots: 1-3 mm, 32: 1.4 cm, 48: 21-25 cm in the sorter at this tick),
    # AB2's far faster (24: 3-5 cm, 32: 13 cm, 48: 1.3 m).
    scenario = sc.load("random", robots=20, seed=7, profile="ideal")
    check_ideal(simulate(scenario), scenario, set_tolerance=0.003)


@pytest.mark.parametrize("name", ["paper-a", "paper-i"])
def test_ideal_paper_rows_follow_the_exact_flow_to_a_centimetre(name: str) -> None:
    scenario = sc.load(name, profile="ideal")
    report, xs, ys = run_with_trajectory(scenario)
    check_ideal(report, scenario, set_tolerance=0.01)
    x_exact, yp_exact = flow(scenario, len(xs), "qr")
    assert np.max(np.abs(xs - x_exact)) < 0.011
    assert np.max(np.abs(ys[:, 1:] - scenario.y0 - yp_exact[:, 1:])) < 0.011


def test_ideal_paper_a_ends_on_the_eigenvalues_of_fig_2() -> None:
    report = simulate(sc.load("paper-a", profile="ideal"))
    assert [r.x for r in report.robots] == pytest.approx([1.0, 2.0, 3.0, 6.0], abs=0.01)
    assert all(abs(r.y) < 0.01 for r in report.robots)


def _lifelike(args: tuple[str, int | None, int]) -> tuple[bool, float | None]:
    name, robots, seed = args
    report = simulate(sc.load(name, robots=robots, seed=seed, profile="lifelike"))
    return report.succeeded(), report.convergence_time


@pytest.mark.parametrize(("name", "robots"), [("paper-a", None), ("paper-i", None), ("random", 6), ("random", 8)])
def test_lifelike_converges_sorted_for_nine_seeds_in_ten(name: str, robots: int | None) -> None:
    seeds = range(1, 11)
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        results = list(pool.map(_lifelike, [(name, robots, seed) for seed in seeds]))
    converged = [seed for seed, (ok, _) in zip(seeds, results, strict=True) if ok]
    assert len(converged) >= 9, f"{name}: converged for seeds {converged} only"
    assert all(time is not None and time <= 900 for ok, time in results if ok)


def test_same_seed_same_run_different_seed_different_run() -> None:
    first = simulate(sc.load("paper-a", seed=3))
    assert simulate(sc.load("paper-a", seed=3)) == first
    assert simulate(sc.load("paper-a", seed=4)).robots != first.robots


def test_lifelike_bodies_never_overlap_beyond_contact() -> None:
    report = simulate(sc.load("random", robots=8, seed=2))
    assert report.closest_approach > 0.38 - 0.02  # two bodies side by side: their width apart


def test_sim_cli_json_and_exit_status() -> None:
    proc = fallin("sim", "--scenario", "paper-a", "--profile", "ideal", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert {"sorted", "converged", "convergence_time", "sim_time", "collisions", "robots"} <= set(report)
    assert set(report["robots"][0]) >= {"id", "x0", "y0", "x", "y"}
    unconverged = fallin("sim", "--scenario", "paper-a", "--max-time", "1")
    assert unconverged.returncode == 1
    assert "sorted no" in unconverged.stdout and "converged no" in unconverged.stdout


def test_summary_dict_is_the_json_and_reads_back() -> None:
    report = simulate(sc.load("paper-a", profile="ideal", max_time=0.5))
    data = json.loads(json.dumps(wire.json_safe(report.to_dict())))  # as the "finished" event carries it
    assert list(data) == [
        *("scenario", "profile", "seed", "n", "sorted", "converged", "convergence_time", "sim_time", "ticks"),
        *("collisions", "position_set_error", "robots", "closest_approach"),
    ]
    assert RunSummary.from_dict(data) == report
    assert RunSummary.from_dict(data).to_dict() == report.to_dict()
    for broken, field in (({**data, "ticks": "5"}, "ticks"), ({k: v for k, v in data.items() if k != "seed"}, "seed")):
        with pytest.raises(ValueError, match=field):
            RunSummary.from_dict(broken)


def test_a_non_finite_command_is_dropped_and_logged_not_a_crash():
    # 100 ideal robots overflow the AB4 step at 5 ms at gain 1 (docs/model.md, "Profiles"): at tick 61 a controller
    # sends inf. (The gain the scenario would start them at, 0.1, keeps them finite.)
    log = io.StringIO()
    data = {**sc.read("random"), "controller": {"flow_gain_min": 1.0}}
    scenario = sc.from_dict(data, robots=100, profile="ideal", seed=1, max_time=0.4)
    report = simulate(scenario, log=log)
    assert report.ticks == 80 and not report.converged
    assert "fallin sim: dropped a non-finite command (1 so far)" in log.getvalue()
