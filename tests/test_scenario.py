"""Scenarios: built-ins, overrides, and validation messages that name what is wrong."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from zenoh_helpers import fallin

from fallin.world import scenario as sc

ROOT = Path(__file__).resolve().parents[1]
BASE = {"name": "t", "robots": [{"id": 1, "x": 0.0}, {"id": 2, "x": 1.0}]}


def problems(data: dict) -> str:
    with pytest.raises(sc.ScenarioError) as excinfo:
        sc.from_dict(data)
    return str(excinfo.value)


@pytest.mark.parametrize("name", sc.builtin_names())
def test_builtins_load_in_both_profiles(name: str) -> None:
    for profile in sc.PROFILES:
        loaded = sc.load(name, profile=profile)
        assert [r.id for r in loaded.robots] == list(range(1, loaded.n + 1))
        assert loaded.profile.name == profile


def test_builtins_are_the_documented_ones() -> None:
    assert set(sc.builtin_names()) == {"paper-a", "paper-e", "paper-i", "random"}
    assert [r.x for r in sc.load("paper-a").robots] == [2.0, 6.0, 1.0, 3.0]
    for name in ("paper-a", "paper-e", "paper-i"):
        assert "reconstruct" in (ROOT / "world" / "scenarios" / f"{name}.toml").read_text().lower()


def test_random_is_a_permutation_of_the_grid_drawn_from_the_seed() -> None:
    first = sc.load("random", robots=12, seed=4)
    assert sorted(r.x for r in first.robots) == [float(i) for i in range(12)]
    assert first == sc.load("random", robots=12, seed=4)
    assert [r.x for r in first.robots] != [r.x for r in sc.load("random", robots=12, seed=5).robots]


def test_robots_override_takes_the_first_ranks_of_a_fixed_layout() -> None:
    assert [r.x for r in sc.load("paper-e", robots=3).robots] == [9.0, 5.0, 13.0]
    with pytest.raises(sc.ScenarioError, match="places 7 robots; --robots 9"):
        sc.load("paper-e", robots=9)


def test_profile_parameters_reach_the_controller() -> None:
    loaded = sc.from_dict({**BASE, "y0": 1.5, "epsilon": 0.02, "sensors": {"bearing_noise": 0.1}})
    controller = loaded.profile.controller
    assert (controller.y0, controller.epsilon) == (1.5, 0.02)
    assert controller.fiducial_bearing_noise == 0.1
    assert controller.fiducial_range_noise == loaded.profile.sensors.range_noise
    ideal = sc.from_dict(BASE, profile="ideal").profile
    assert ideal.controller.drive == "holonomic" and not hasattr(ideal.world, "drive")  # one drive setting
    assert math.isinf(ideal.controller.max_speed) and ideal.controller.fiducial_bearing_noise == 0.0


def test_overrides_apply_on_top_of_the_profile() -> None:
    loaded = sc.from_dict({**BASE, "controller": {"max_speed": 0.5}, "world": {"tick": 0.05}})
    assert loaded.profile.controller.max_speed == 0.5 and loaded.profile.world.tick == 0.05
    assert loaded.profile.controller.occlusion_speed == 0.2  # Table 1 untouched


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({**BASE, "colour": "red"}, "unknown key(s) colour"),
        ({**BASE, "controller": {"max_sped": 1.0}}, "unknown key controller.max_sped"),
        ({**BASE, "controller": {"max_speed": "fast"}}, "max_speed must be a number > 0 (or inf), got 'fast'"),
        ({**BASE, "controller": {"max_speed": math.nan}}, "max_speed must be a number > 0 (or inf), got nan"),
        ({**BASE, "controller": {"max_speed": -1.0}}, "controller.max_speed must be a number > 0 (or inf), got -1.0"),
        ({**BASE, "controller": {"drive": "tank"}}, "controller.drive must be 'unicycle' or 'holonomic'"),
        ({**BASE, "world": {"drive": "holonomic"}}, "world.drive is not a setting of its own: the world drives"),
        ({**BASE, "sensors": {"range_noise": -0.1}}, "sensors.range_noise must be a finite number >= 0, got -0.1"),
        ({**BASE, "sensors": {"occlusion": 1}}, "sensors.occlusion must be true or false, got 1"),
        ({**BASE, "world": {"substeps": 2.5}}, "world.substeps must be an integer in [1, 1000], got 2.5"),
        ({**BASE, "y0": math.nan}, "y0 must be a finite number"),
        ({**BASE, "max_time": 0}, "max_time must be a finite number > 0, got 0"),
        ({**BASE, "profile": "dreamy"}, "unknown profile 'dreamy'"),
        ({**BASE, "robots": [{"id": 1, "x": 0.0}, {"id": 3, "x": 1.0}]}, "robot ids must be the ranks 1..n"),
        ({**BASE, "robots": [{"id": 1, "x": 0.0}, {"id": 2, "x": 0.0}]}, "two robots start at the same x"),
        ({**BASE, "robots": [{"id": 1, "x": math.inf}]}, "x and heading must be finite"),
        ({**BASE, "robots": [{"id": 1}]}, "each robot is {id, x[, heading]}"),
        ({"name": "t"}, "needs either a robots list or a [random] table"),
        ({**BASE, "initial_offset": 0.0}, "every y' starts at 0"),
        ({"random": {"count": 0}}, "random.count must be an integer in [1, 1024]"),
        # The wire's limits, and values that would blow up before the first tick (issue 11, defect 1).
        ({"random": {"count": 1025}}, "random.count must be an integer in [1, 1024]"),
        ({"random": {"count": 4, "spacing": math.inf}}, "random.spacing must be a positive number"),
        ({"random": {"count": 4, "spacing": 1e308}}, "random.spacing must be a positive number"),
        ({**BASE, "seed": 2**64}, "seed must be an integer in [0, 2**64 - 1]"),
        ({**BASE, "world": {"tick": math.inf}}, "world.tick must be a finite number in (0, 10], got inf"),
        ({**BASE, "sensors": {"laser_samples": 10**7}}, "laser_samples must be an integer in [2, 4096], got 10000000"),
        ({**BASE, "max_time": math.nan}, "max_time must be a finite number"),
    ],
)
def test_bad_scenarios_name_the_problem(data: dict, message: str) -> None:
    assert message in problems(data)


def test_all_problems_are_reported_at_once() -> None:
    text = problems({**BASE, "colour": "red", "controller": {"max_sped": 1.0}})
    assert "colour" in text and "max_sped" in text


def test_robot_count_outside_the_wires_ids_is_refused() -> None:
    for count in (0, 1025, 100_000):
        with pytest.raises(sc.ScenarioError, match=r"the number of robots must be in \[1, 1024\]"):
            sc.load("random", robots=count)
    assert sc.load("random", robots=1024).n == 1024


def test_unknown_name_malformed_and_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(sc.ScenarioError, match=r"unknown scenario 'nope'.*paper-a"):
        sc.load("nope")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [unclosed\n")
    with pytest.raises(sc.ScenarioError, match="malformed TOML"):
        sc.load(str(bad))
    with pytest.raises(sc.ScenarioError, match="cannot read scenario file"):
        sc.load(str(tmp_path / "missing.toml"))


@pytest.mark.parametrize(
    "argv",
    [
        ["--scenario", "nope"],
        ["--scenario", "random", "--robots", "0"],
        ["--scenario", "BAD_FILE"],
        ["--scenario", "NAN_FILE"],
        ["--robots", "many"],
    ],
)
def test_sim_refuses_bad_input_with_exit_2(argv: list[str], tmp_path: Path) -> None:
    (tmp_path / "bad.toml").write_text("robots = [ {id = 1, x = 0.0 ")
    (tmp_path / "nan.toml").write_text("robots = [{ id = 1, x = 0.0 }]\n[controller]\nheading_gain = nan\n")
    files = {"BAD_FILE": str(tmp_path / "bad.toml"), "NAN_FILE": str(tmp_path / "nan.toml")}
    argv = [files.get(arg, arg) for arg in argv]
    proc = fallin("sim", *argv, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() and "Traceback" not in proc.stderr


def test_the_ideal_flow_starts_at_a_gain_set_by_the_spread_of_the_start() -> None:
    # Stiffness is tick x gain x spread: 64 robots a metre apart (spread 63 m) start at 0.05 / (0.005 x 63).
    wide = sc.load("random", robots=64, seed=1, profile="ideal").profile.controller
    assert wide.flow_gain_min == pytest.approx(sc.FLOW_STIFFNESS / (0.005 * 63))
    assert wide.flow_gain_rate > 0
    for narrow in (sc.load("paper-a", profile="ideal"), sc.load("random", robots=8, seed=1, profile="ideal")):
        assert narrow.profile.controller.flow_gain_min == 1.0
    assert sc.load("random", robots=64, seed=1, profile="lifelike").profile.controller.flow_gain_min == 1.0
    given = sc.from_dict(
        {**BASE, "robots": [{"id": 1, "x": 0.0}, {"id": 2, "x": 90.0}], "controller": {"flow_gain_min": 0.7}},
        profile="ideal",
    )
    assert given.profile.controller.flow_gain_min == 0.7


@pytest.mark.parametrize("value", [0, 1.5, -0.1])
def test_a_flow_gain_outside_zero_to_one_is_refused(value: float) -> None:
    message = "controller.flow_gain_min must be a finite number in (0, 1]"
    assert message in problems({**BASE, "controller": {"flow_gain_min": value}})


def test_robots_on_one_spot_are_an_error_in_the_ideal_profile_too() -> None:
    same = {**BASE, "robots": [{"id": 1, "x": 0.0}, {"id": 2, "x": 0.0}]}
    with pytest.raises(sc.ScenarioError):
        sc.from_dict(same, profile="ideal")
