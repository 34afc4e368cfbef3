"""The error models of the `field` profile (world/errors.py, world/field.py, world/delivery.py): each one's measured
statistics against its configured ones, over many keyed draws, with tolerances a wrong model (a span taken for a
half-width, a per-tick draw taken for a per-robot one, a wrong rate) fails; the loader's refusals; `lifelike`'s
floats pinned to summaries taken before the errors existed; and a sweep's --set reaching the world."""

from __future__ import annotations

import itertools
import json
import math
import re
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from zenoh_helpers import fallin

from fallin.agents.wire import Command, Fiducial, LaserScan, Observation
from fallin.world import delivery, errors
from fallin.world import scenario as sc
from fallin.world.errors import ErrorParams
from fallin.world.field import FieldErrors
from fallin.world.world import World

GOLDEN = Path(__file__).parent / "golden"
N = 4000  # robots for the statistics: the spread of a std estimate is about 1 / sqrt(2 N) = 1.1%
IDS = tuple(range(1, N + 1))


def field(seed: int = 7, **settings: object) -> FieldErrors:
    pose = np.zeros((N, 3))
    return FieldErrors(ErrorParams(**settings), IDS, seed, pose)  # type: ignore[arg-type]


def uniform_std(half_width: float) -> float:
    return half_width / math.sqrt(3.0)


# ------------------------------------------------------------------------------------------------ actuation


def test_speed_and_turn_scale_are_fixed_per_robot_and_uniform_in_the_half_width() -> None:
    model = field(speed_scale=0.02, turn_scale=0.04)
    command = np.stack([np.ones(N), np.zeros(N), np.ones(N)])
    first, later = model.actuate(command, 0), model.actuate(command, 57)
    assert np.array_equal(first, later)  # drawn once per robot, not per tick
    linear, angular = first[0] - 1.0, first[2] - 1.0
    assert np.abs(linear).max() <= 0.02 and np.abs(linear).max() > 0.0199
    assert linear.std() == pytest.approx(uniform_std(0.02), rel=0.05)
    assert angular.std() == pytest.approx(uniform_std(0.04), rel=0.05)
    assert abs(linear.mean()) < 0.002 and abs(np.corrcoef(linear, angular)[0, 1]) < 0.06


def test_slip_is_gaussian_per_tick() -> None:
    model = field(speed_slip=0.05, turn_slip=0.1)
    command = np.stack([np.full(N, 2.0), np.zeros(N), np.full(N, -1.0)])
    one, two = model.actuate(command, 3), model.actuate(command, 4)
    slip = one[0] / 2.0 - 1.0
    assert slip.std() == pytest.approx(0.05, rel=0.05) and abs(slip.mean()) < 0.003
    assert (one[2] / -1.0 - 1.0).std() == pytest.approx(0.1, rel=0.05)
    assert abs(np.corrcoef(slip, two[0] / 2.0 - 1.0)[0, 1]) < 0.06  # a fresh draw every tick
    assert np.mean(np.abs(slip) > 2 * 0.05) == pytest.approx(0.0455, abs=0.01)  # Gaussian tails, not uniform


def test_the_same_robot_gets_the_same_draws_whatever_the_team() -> None:
    alone = FieldErrors(ErrorParams(speed_scale=0.02, clock_drift=1e-4), (17,), 3, np.zeros((1, 3)))
    team = FieldErrors(ErrorParams(speed_scale=0.02, clock_drift=1e-4), (2, 17, 40), 3, np.zeros((3, 3)))
    assert alone.speed_scale[0] == team.speed_scale[1] and alone.clock_drift[0] == team.clock_drift[1]


# ------------------------------------------------------------------------------------------------ odometry


def arc(ticks: int, speed: float, turn: float) -> list[np.ndarray]:
    """The true poses of every robot driving the same arc from the origin, heading 0 (exact unicycle steps)."""
    poses = [np.zeros((N, 3))]
    for _ in range(ticks):
        x, y, h = poses[-1].T
        if turn:
            nx, ny = (
                x + speed / turn * (np.sin(h + turn) - np.sin(h)),
                y - speed / turn * (np.cos(h + turn) - np.cos(h)),
            )
        else:
            nx, ny = x + speed * np.cos(h), y + speed * np.sin(h)
        poses.append(np.stack([nx, ny, h + turn], axis=1))
    return poses


def dead_reckon(model: FieldErrors, poses: list[np.ndarray]) -> None:
    for tick, (before, after) in enumerate(itertools.pairwise(poses), start=1):
        model.count(before, after, tick)


def test_odometry_with_no_error_is_the_truth_on_an_arc() -> None:
    model, poses = field(), arc(40, 0.1, 0.05)
    dead_reckon(model, poses)
    assert np.allclose(model.estimate.T, poses[-1], atol=1e-12, rtol=0)


def test_odometry_scale_errors_are_stage_spans_fixed_per_robot() -> None:
    model, poses = field(odom_error_x=0.03), arc(10, 0.5, 0.0)
    dead_reckon(model, poses)
    e_x = model.estimate[0] / 5.0 - 1.0  # 10 ticks of 0.5 m, straight along x
    assert np.allclose(e_x, model.odom_scale[0], atol=1e-12)  # the same scale every tick: the error grows with distance
    assert np.abs(e_x).max() <= 0.015 and e_x.std() == pytest.approx(uniform_std(0.015), rel=0.05)
    turning = field(odom_error_heading=0.05)
    dead_reckon(turning, arc(20, 0.0, 0.1))  # turn in place, 2 rad in all
    e_a = turning.estimate[2] / 2.0 - 1.0
    assert np.abs(e_a).max() <= 0.025 and e_a.std() == pytest.approx(uniform_std(0.025), rel=0.05)


def test_odometry_noise_is_per_tick_and_gaussian() -> None:
    model, poses = field(odom_noise_linear=0.02), arc(1, 1.0, 0.0)
    dead_reckon(model, poses)
    assert (model.estimate[0] - 1.0).std() == pytest.approx(0.02, rel=0.05)
    many = field(odom_noise_linear=0.02)
    dead_reckon(many, arc(25, 1.0, 0.0))  # independent per tick: the error of 25 ticks has 5 x the spread
    assert (many.estimate[0] - 25.0).std() == pytest.approx(0.02 * 5.0, rel=0.06)


def test_odom_localization_reports_the_estimate_and_its_error_grows_with_the_turn() -> None:
    scenario = sc.load("paper-a", profile="field", seed=3)
    scenario = replace(
        scenario, profile=replace(scenario.profile, errors=ErrorParams(localization="odom", odom_error_heading=0.05))
    )
    world = World(scenario)
    for _ in range(30):  # every robot turns in place at 1 rad/s for 3 s
        world.step({rid: Command(rid, world.tick, 0.0, 0.0, 1.0) for rid in world.robot_ids})
    drawn = dict(
        zip(
            world.robot_ids,
            FieldErrors(scenario.profile.errors, world.robot_ids, 3, np.zeros((4, 3))).odom_scale[2],
            strict=True,
        )
    )
    for obs, truth in zip(world.observe().values(), world.state().robots, strict=True):
        assert obs.odometry is not None and obs.y == obs.odometry.y
        assert obs.heading == pytest.approx(math.remainder(obs.odometry.heading, 2 * math.pi), abs=1e-12)
        turned = obs.odometry.heading - math.pi / 2
        assert turned == pytest.approx(3.0 * (1.0 + drawn[obs.robot]), rel=1e-9)
        assert obs.heading != truth.heading


# ------------------------------------------------------------------------------------------------ sensors


def test_laser_noise_bias_and_dropouts_have_their_configured_statistics() -> None:
    samples = 60
    scan = LaserScan(-1.5, 3.0 / (samples - 1), 8.0, (3.0,) * (samples - 1) + (math.inf,))
    model = field(laser_sigma=0.01, laser_dropout=0.05)
    out = np.array([s.ranges for s in model._lasers([scan] * N, 9)])
    assert np.isinf(out[:, -1]).all()  # no return stays no return
    hits = out[:, :-1]
    assert np.isinf(hits).mean() == pytest.approx(0.05, abs=0.003)  # 236,000 beams: sd 0.00045
    error = hits[np.isfinite(hits)] - 3.0
    assert error.std() == pytest.approx(0.01, rel=0.02) and abs(error.mean()) < 1e-3
    biased = field(laser_bias=0.015)
    offsets = np.array([s.ranges[0] for s in biased._lasers([scan] * N, 9)]) - 3.0
    assert np.allclose(offsets, biased.laser_bias, atol=1e-12)  # one offset per robot
    assert np.abs(offsets).max() <= 0.015 and offsets.std() == pytest.approx(uniform_std(0.015), rel=0.05)


def test_fiducials_are_missed_at_the_configured_rate_per_reading() -> None:
    seen = tuple(Fiducial(rid, 2.0, 0.1) for rid in range(1, 41))
    model = field(fiducial_miss=0.1)
    kept = model._fiducials([seen] * N, 4)
    rate = 1.0 - sum(map(len, kept)) / (40 * N)
    assert rate == pytest.approx(0.1, abs=0.004)  # 160,000 readings: sd 0.00075
    again = model._fiducials([seen] * N, 5)
    assert kept != again  # a fresh draw every tick
    assert all(set(k) <= set(seen) for k in kept[:10])


def test_clock_offset_and_drift_are_per_robot() -> None:
    model = field(clock_offset=0.0005, clock_drift=2e-5)
    assert model.clock_offset.std() == pytest.approx(0.0005, rel=0.05)
    assert np.abs(model.clock_offset).max() <= 4 * 0.0005
    assert model.clock_drift.std() == pytest.approx(uniform_std(2e-5), rel=0.05)
    obs = {rid: Observation(rid, 100, 10.0, 0.0, 0.0) for rid in IDS}
    seen = model.observe(obs, 100, 10.0)
    t = np.array([seen[rid].t for rid in IDS])
    assert np.allclose(t, 10.0 * (1 + model.clock_drift) + model.clock_offset, atol=1e-12, rtol=0)


def test_realtime_delays_are_lognormal_and_drops_keep_their_rate() -> None:
    params = ErrorParams(obs_latency=0.0015, obs_jitter=1.48, obs_drop=0.02)
    robots = list(range(1, 201))
    planned = [d for tick in range(100) for d in delivery.plan(params, 5, tick, robots)]
    dropped = sum(d is None for d in planned) / len(planned)
    assert dropped == pytest.approx(0.02, abs=0.004)  # 20,000 observations: sd 0.001
    logs = np.log([d for d in planned if d is not None])
    assert math.exp(float(np.median(logs))) == pytest.approx(0.0015, rel=0.05)
    assert logs.std() == pytest.approx(1.48, rel=0.03)
    assert delivery.plan(params, 5, 3, robots) == delivery.plan(params, 5, 3, robots)
    assert delivery.plan(ErrorParams(), 5, 3, [1, 2]) == [0.0, 0.0]


def test_the_courier_sends_in_order_of_due_time() -> None:
    sent: list[int] = []
    done = threading.Event()

    def send(robot: int, payload: bytes) -> None:
        sent.append(robot)
        if len(sent) == 3:
            done.set()

    courier = delivery.Courier(send)
    try:
        courier.post(1, b"a", 0.2)
        courier.post(2, b"b", 0.0)
        courier.post(3, b"c", 0.1)
        assert done.wait(5.0)
    finally:
        courier.close()
    assert sent == [2, 3, 1]


# ------------------------------------------------------------------------------------------------ loading


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"laser_dropout": 1.0}, "errors.laser_dropout must be a finite number in [0, 1), got 1.0"),
        ({"speed_slip": -0.1}, "errors.speed_slip must be a finite number >= 0"),
        ({"localization": "slam"}, "errors.localization must be 'gps' or 'odom', got 'slam'"),
        ({"localization": "odom", "odometry": False}, "needs errors.odometry = true"),
        ({"laser_noise": 0.1}, "unknown key errors.laser_noise"),
        ({"fiducial_miss": "often"}, "errors.fiducial_miss must be a finite number in [0, 1), got 'often'"),
    ],
)
def test_the_loader_refuses_bad_errors_by_name(settings: dict, message: str) -> None:
    data = {**sc.read("paper-a"), "errors": settings}
    with pytest.raises(sc.ScenarioError, match=re.escape(message)):
        sc.from_dict(data)


def test_a_bad_error_setting_is_one_line_and_exit_2(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[random]\ncount = 3\n[errors]\nclock_drift = 2.0\n")
    result = fallin("sim", "--scenario", str(path))
    assert result.returncode == 2 and "errors.clock_drift must be a finite number in [0, 1), got 2.0" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr


def test_profiles_other_than_field_have_no_errors() -> None:
    assert not sc.load("paper-a", profile="lifelike").profile.errors.any
    assert sc.load("paper-a", profile="ideal").profile.errors == ErrorParams(odometry=False)
    assert sc.load("paper-a", profile="field").profile.errors == errors.field_errors()


# ------------------------------------------------------------------------------------------------ whole runs


@pytest.mark.parametrize(
    ("golden", "args"),
    [
        ("lifelike-paper-a.json", ["--scenario", "paper-a"]),
        ("lifelike-random16-paper.json", ["--scenario", "random", "--robots", "16", "--seed", "5001"]),
        (
            "lifelike-random16-ladder.json",
            ["--scenario", "random", "--robots", "16", "--seed", "5001", "--controller", "ladder"],
        ),
    ],
)
def test_lifelike_keeps_its_floats(golden: str, args: list[str]) -> None:
    """The summaries were written by `fallin sim ... --profile lifelike --json` before the errors existed (the
    ladder's again when the controller changed, with main's world: its paper summaries held)."""
    result = fallin("sim", *args, "--profile", "lifelike", "--json")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout) == json.loads((GOLDEN / golden).read_text())


def test_sweep_set_reaches_the_error_magnitudes(tmp_path: Path) -> None:
    out = tmp_path / "sweep.json"
    args = [
        "--scenario",
        "paper-a",
        "--robots",
        "4",
        "--seeds",
        "1",
        "--max-time",
        "4",
        "--jobs",
        "1",
        "--profile",
        "field",
    ]
    result = fallin("sweep", *args, "--set", "errors.speed_scale=0.01,0.3", "--out", str(out))
    assert result.returncode in (0, 1), result.stderr
    conditions = json.loads(out.read_text())["conditions"]
    assert [c["label"] for c in conditions] == ["errors.speed_scale=0.01", "errors.speed_scale=0.3"]
    finals = [[r["x"] for r in c["runs"][0]["summary"]["robots"]] for c in conditions]
    assert finals[0] != finals[1]
    alone = fallin("sim", *args[:2], "--profile", "field", "--max-time", "4", "--json")
    assert [r["x"] for r in json.loads(alone.stdout)["robots"]] == finals[0]  # 0.01 is the field value


def test_a_realtime_run_drops_exactly_the_planned_observations(tmp_path: Path) -> None:
    scenario = tmp_path / "lossy.toml"
    robots = "".join(f"[[robots]]\nid = {rid}\nx = {x}\n" for rid, x in ((1, 2.0), (2, 6.0), (3, 1.0), (4, 3.0)))
    scenario.write_text(f'profile = "field"\nseed = 9\n[errors]\nobs_drop = 0.2\nobs_latency = 0.003\n{robots}')
    stats = tmp_path / "stats.json"
    args = ("--scenario", str(scenario), "--clock", "realtime", "--rate", "2", "--max-time", "4")
    result = fallin("run", *args, "--stats", str(stats), "--json", timeout=60.0)
    assert result.returncode in (0, 1), result.stderr[-2000:]
    ticks = json.loads(result.stdout)["ticks"]
    params = sc.load(str(scenario)).profile.errors
    planned: dict[str, int] = {}
    for tick in range(ticks):
        for rid, delay in zip((1, 2, 3, 4), delivery.plan(params, 9, tick, [1, 2, 3, 4]), strict=True):
            if delay is None:
                planned[str(rid)] = planned.get(str(rid), 0) + 1
    assert sum(planned.values()) > 0.1 * 4 * ticks
    assert json.loads(stats.read_text())["dropped_observations"] == planned
