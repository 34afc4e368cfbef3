"""One validation of every scenario setting: each field's range is declared beside it (agents/settings.py), types
are checked before use, the file is decoded safely and bounded in size and depth, and every error names the key
and the value. Each scenario below once crashed the loader or the physics, or was accepted and run."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
from zenoh_helpers import fallin

from fallin.agents import settings
from fallin.world import scenario as sc

ROBOTS = "robots = [{ id = 1, x = 0.0 }, { id = 2, x = 3.0 }]\n"

CASES = [
    ('profile = ["lifelike"]\n' + ROBOTS, "unknown profile ['lifelike']: choose one of ideal, lifelike"),
    (ROBOTS + "[profile]\nname = 'lifelike'\n", "unknown profile {'name': 'lifelike'}"),
    (ROBOTS + "[body]\nmass = 0\n", "body.mass must be a finite number in (0, 1e+06], got 0"),
    (ROBOTS + "[body]\nmass = inf\n", "body.mass must be a finite number in (0, 1e+06], got inf"),
    (ROBOTS + "[body]\nlength = -0.44\n", "body.length must be a finite number in (0, 100], got -0.44"),
    (ROBOTS + "[body]\nwidth = 0\n", "body.width must be a finite number in (0, 100], got 0"),
    (ROBOTS + "[sensors]\nlaser_range = -8\n", "sensors.laser_range must be a finite number > 0, got -8"),
    (ROBOTS + "[sensors]\nlaser_range = inf\n", "sensors.laser_range must be a finite number > 0, got inf"),
    (ROBOTS + "[convergence]\nhold = -3\n", "convergence.hold must be a finite number >= 0, got -3"),
    (ROBOTS + "[convergence]\nspeed = inf\n", "convergence.speed must be a finite number > 0, got inf"),
    (ROBOTS + "[controller]\nmax_turn_rate = 0\n", "controller.max_turn_rate must be a finite number > 0, got 0"),
    (ROBOTS + "[world]\nsubsteps = 100000000\n", "world.substeps must be an integer in [1, 1000], got 100000000"),
    ("[random]\nspaceing = 2\n", "unknown key(s) random.spaceing; known keys are count, spacing"),
    ("robots = [{ id = 1, x = 0.0 }, { id = 2, x = 1" + "0" * 400 + " }]\n", "robot 2: x and heading must be finite"),
    (ROBOTS + "[body]\nmass = 1" + "0" * 400 + "\n", "body.mass must be a finite number in (0, 1e+06], got 1000"),
]


def _problem(text: str | bytes, tmp_path: Path) -> str:
    path = tmp_path / "s.toml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(sc.ScenarioError) as caught:
        sc.load(str(path))
    return str(caught.value)


@pytest.mark.parametrize(("text", "message"), CASES)
def test_each_mistake_is_refused_naming_the_key_and_the_value(text: str, message: str, tmp_path: Path) -> None:
    assert message in _problem(text, tmp_path)


def test_non_utf8_bytes_are_refused_with_their_place(tmp_path: Path) -> None:
    assert "not UTF-8 text (byte 0xc5 at 9)" in _problem(b'name = "x\xc5"\n' + ROBOTS.encode(), tmp_path)


def test_deep_nesting_and_huge_files_are_refused(tmp_path: Path) -> None:
    deep = "a = " + "[" * 100_000 + "]" * 100_000 + "\n"
    assert f"nested deeper than {sc.MAX_DEPTH} tables and arrays" in _problem(deep, tmp_path)
    shallow_but_too_deep = "a = " + "[" * (sc.MAX_DEPTH + 1) + "]" * (sc.MAX_DEPTH + 1) + "\n"
    assert "nested deeper" in _problem(shallow_but_too_deep, tmp_path)
    huge = ROBOTS + "# " + "x" * sc.MAX_BYTES + "\n"
    assert f"larger than {sc.MAX_BYTES} bytes" in _problem(huge, tmp_path)


def test_every_setting_of_every_section_has_a_declared_range() -> None:
    for section, (_, cls) in sc._SECTIONS.items():
        for spec in dataclasses.fields(cls):
            assert settings.RANGE in spec.metadata, f"{section}.{spec.name} has no declared range"
            assert settings.kind_of(spec) in (bool, int, float, str)
    for cls in (sc.BodyParams, sc.SensorParams, sc.WorldParams, sc.ConvergenceParams, sc.ControllerParams):
        for profile in sc.PROFILES.values():  # the profiles themselves lie in the declared ranges
            section = next(s for s, (_, c) in sc._SECTIONS.items() if c is cls)
            attr = sc._SECTIONS[section][0]
            assert settings.problems(section, getattr(profile(), attr)) == []


def test_a_range_describes_itself_and_refuses_what_it_says() -> None:
    positive = settings.Range(low=0, open_low=True, infinite=True)
    assert positive.describe(float) == "a number > 0 (or inf)"
    assert positive.accepts(float, math.inf) and not positive.accepts(float, -math.inf)
    assert not positive.accepts(float, 0) and not positive.accepts(float, True) and not positive.accepts(float, "1")
    assert settings.Range(low=2, high=4).describe(int) == "an integer in [2, 4]"
    assert not settings.Range(low=2, high=4).accepts(int, 3.0)


@pytest.mark.parametrize(
    "command",
    [
        ["sim"],
        ["world", "--run", "t", "--listen", "tcp/127.0.0.1:9"],
        ["run"],
        ["sweep", "--seeds", "1"],
    ],
)
def test_every_command_refuses_a_bad_scenario_in_one_line(command: list[str], tmp_path: Path) -> None:
    path = tmp_path / "inf.toml"
    path.write_text(ROBOTS + "[body]\nmass = inf\n")
    proc = fallin(*command, "--scenario", str(path), timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "body.mass must be a finite number" in proc.stderr, proc.stderr


def test_the_docs_show_every_setting_as_the_code_declares_it() -> None:
    page = (Path(__file__).parent.parent / "docs" / "scenarios.md").read_text(encoding="utf-8")
    missing = [row for row in sc.settings_table() if row not in page.splitlines()]
    assert not missing, f"docs/scenarios.md lacks or misstates: {missing}"
