"""A sensitivity study: each controller under the `field` profile with one group of its errors scaled by each
multiplier, every other error at its field value, over the same seeds at one n.

A study is a sweep (`fallin.tools.experiments.sweep`) whose conditions are not a product of settings but one per cell
(controller, group, multiplier): the same Spec, Job, `run_local` pool and results document, so every run carries
the `fallin sweep` command that runs it alone again. Every group at x1 is the field profile itself, so those cells
share one condition (the baseline), run once per controller.

The field values are the scenario's own under `field` (a scenario file's `[errors]` table counts), and a
multiplier that drives a setting out of its declared range is refused before any run starts.
"""

from __future__ import annotations

import dataclasses
import shlex
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from fallin.tools.experiments.sweep import Condition, Job, Spec, SweepError, format_value, results_document
from fallin.world import scenario as scenarios
from fallin.world.errors import ErrorParams


@dataclass(frozen=True)
class Group:
    """Settings of `[errors]` scaled together; `left_out` says why the in-process study cannot run them."""

    name: str
    keys: tuple[str, ...]
    left_out: str = ""


GROUPS = {
    group.name: group
    for group in (
        Group("drive", ("speed_scale", "turn_scale", "speed_slip", "turn_slip")),
        Group(
            "odometry",
            ("odom_error_x", "odom_error_y", "odom_error_heading", "odom_noise_linear", "odom_noise_angular"),
        ),
        Group("laser", ("laser_sigma", "laser_bias", "laser_dropout")),
        Group("fiducials", ("fiducial_miss",)),
        Group("clocks", ("clock_offset", "clock_drift")),
        Group(
            "delivery",
            ("obs_latency", "obs_jitter", "obs_drop"),
            left_out="it acts only on the realtime clock's sends (world/delivery.py), and the study runs in process",
        ),
    )
}
GPS = "gps"
"""The row of `errors.localization = "gps"` (the truth's y and heading) against the field's "odom"."""
BASELINE = "field"
"""The group name of the baseline cell: every error at its field value."""
DEFAULT_GROUPS = (*(name for name, group in GROUPS.items() if not group.left_out), GPS)
DEFAULT_CONTROLLERS = ("paper", "exchange", "ladder")
DEFAULT_MULTIPLIERS = (0.0, 0.5, 1.0, 2.0, 3.0)


def scaled(value: float, multiplier: float) -> float:
    """`value` x `multiplier`, rounded to 12 significant digits: 0.01 x 3 is 0.03, not 0.030000000000000002."""
    return float(f"{value * multiplier:.12g}")


def multiple(multiplier: float) -> str:
    """A multiplier as the command line and the table write it: 0, 0.5, 2 (and what `float` reads back)."""
    return str(int(multiplier)) if multiplier.is_integer() else repr(multiplier)


@dataclass(frozen=True)
class Cell:
    """One cell of the table: a controller, a group (or GPS, or BASELINE) and a multiplier (None for GPS)."""

    controller: str
    group: str
    multiplier: float | None
    condition: Condition


@dataclass(frozen=True)
class Study(Spec):
    """A sweep of cells; `field` holds the field value of every setting its groups scale (the scenario's, by `plan`)."""

    profile: str | None = "field"
    controllers: tuple[str, ...] = DEFAULT_CONTROLLERS
    groups: tuple[str, ...] = DEFAULT_GROUPS
    multipliers: tuple[float, ...] = DEFAULT_MULTIPLIERS
    field: tuple[tuple[str, float], ...] = ()

    def changes(self, group: str, multiplier: float | None) -> tuple[tuple[str, Any], ...]:
        """The settings a cell changes from the field profile (none for the baseline or at x1)."""
        if group == GPS:
            return (("errors.localization", GPS),)
        if group == BASELINE:
            return ()
        assert multiplier is not None
        values = dict(self.field)
        return tuple(
            (f"errors.{key}", scaled(values[key], multiplier))
            for key in GROUPS[group].keys
            if scaled(values[key], multiplier) != values[key]
        )

    def cells(self) -> list[Cell]:
        """Per controller: the baseline, every group at every multiplier, then the GPS row (if asked for)."""
        found = []
        for controller in self.controllers:
            pairs: list[tuple[str, float | None]] = [(BASELINE, 1.0)]
            pairs += [(g, m) for g in self.groups if g != GPS for m in self.multipliers]
            pairs += [(GPS, None)] if GPS in self.groups else []
            for group, multiplier in pairs:
                settings = (("controller.name", controller), *self.changes(group, multiplier))
                found.append(Cell(controller, group, multiplier, Condition(self.robots[0], settings)))
        return found

    def conditions(self) -> list[Condition]:
        """Each cell's condition once (every x1 cell is its controller's baseline), in the cells' order."""
        return list(dict.fromkeys(cell.condition for cell in self.cells()))

    def command(self) -> list[str]:
        """`fallin sensitivity ...` with every option that changes a run."""
        argv = ["fallin", "sensitivity", "--scenario", self.scenario, "--robots", str(self.robots[0])]
        argv += ["--seeds", str(self.seeds), "--seed-base", str(self.seed_base)]
        if self.max_time is not None:
            argv += ["--max-time", repr(self.max_time)]
        argv += ["--controller", *self.controllers, "--groups", *self.groups]
        return [*argv, "--multipliers", *map(multiple, self.multipliers)]


def field_values(scenario: str, robots: int) -> dict[str, Any]:
    """The scenario's `[errors]` under the field profile (its file's table counts), by setting name."""
    try:
        loaded = scenarios.from_dict(scenarios.read(scenario), profile="field", robots=robots)
    except scenarios.ScenarioError as error:
        raise SweepError(str(error)) from None
    return dataclasses.asdict(loaded.profile.errors)


def plan(
    *,
    scenario: str = "random",
    robots: int = 8,
    seeds: int = 10,
    seed_base: int = 1,
    max_time: float | None = None,
    controllers: Sequence[str] = DEFAULT_CONTROLLERS,
    groups: Sequence[str] = DEFAULT_GROUPS,
    multipliers: Sequence[float] = DEFAULT_MULTIPLIERS,
) -> Study:
    """The study asked for, or SweepError naming the first bad group, multiplier or scaled setting."""
    _distinct("--controller", controllers)
    _distinct("--groups", groups)
    _distinct("--multipliers", multipliers)
    for name in groups:
        if name == GPS:
            continue
        if name not in GROUPS:
            raise SweepError(f"--groups: unknown group {name!r}: choose from {', '.join([*GROUPS, GPS])}")
        if GROUPS[name].left_out:
            raise SweepError(f"--groups {name}: cannot be studied: {GROUPS[name].left_out}")
    for multiplier in multipliers:
        if not multiplier >= 0 or multiplier == float("inf"):
            raise SweepError(f"--multipliers: each must be a finite number >= 0, got {multiple(multiplier)}")
    errors = field_values(scenario, robots)
    for name in groups:
        _check_group(name, errors, multipliers)
    field = tuple((key, errors[key]) for name in groups if name != GPS for key in GROUPS[name].keys)
    return Study(
        scenario=scenario,
        robots=(robots,),
        seeds=seeds,
        seed_base=seed_base,
        max_time=max_time,
        controllers=tuple(controllers),
        groups=tuple(groups),
        multipliers=tuple(float(m) for m in multipliers),
        field=field,
    )


def _distinct(option: str, values: Sequence[Any]) -> None:
    if not values:
        raise SweepError(f"{option} wants at least one value")
    twice = sorted({format_value(v) for v in values if list(values).count(v) > 1})
    if twice:
        raise SweepError(f"{option}: given twice: {', '.join(twice)}")


def _check_group(name: str, errors: dict[str, Any], multipliers: Iterable[float]) -> None:
    """SweepError when the group has nothing to scale, or a multiplier takes a setting out of its range."""
    if name == GPS:
        if errors["localization"] == GPS:
            raise SweepError("--groups gps: the scenario's field profile localizes by gps already")
        return
    keys = GROUPS[name].keys
    if not any(errors[key] for key in keys):
        raise SweepError(f"--groups {name}: every setting of it is 0 in this scenario's field profile")
    for multiplier in multipliers:
        changed = {key: scaled(errors[key], multiplier) for key in keys}
        try:
            ErrorParams(**{**errors, **changed})
        except ValueError as error:  # its __post_init__ names each setting out of its declared range
            raise SweepError(f"--multipliers {multiple(multiplier)} takes group {name} out of range: {error}") from None


def document(study: Study, jobs: Sequence[Job], results: Sequence[dict[str, Any]], argv: list[str]) -> dict:
    """A sweep results document (`fallin sweep --compare` reads it) with, per condition, the cells it stands for,
    and the study's own description under "sensitivity"."""
    doc = results_document(study, jobs, results, argv)
    cells: dict[Condition, list[list[Any]]] = {}
    for cell in study.cells():
        cells.setdefault(cell.condition, []).append([cell.group, cell.multiplier])
    for condition, entry in zip(study.conditions(), doc["conditions"], strict=True):
        entry["controller"] = dict(condition.settings)["controller.name"]
        entry["cells"] = cells[condition]
    doc["sensitivity"] = {
        "command": shlex.join(study.command()),
        "robots": study.robots[0],
        "controllers": list(study.controllers),
        "groups": {name: list(GROUPS[name].keys) if name in GROUPS else ["localization"] for name in study.groups},
        "multipliers": list(study.multipliers),
        "field": dict(study.field),
        "left_out": {name: group.left_out for name, group in GROUPS.items() if group.left_out},
    }
    return doc
