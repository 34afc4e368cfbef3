"""What a sensitivity study's runs say: its markdown table (a row per group and multiplier, per controller the
success k/N and the median time against the physical bound) and its plot (a panel per group).

Both read the results document of `fallin.tools.experiments.sensitivity.document` alone, so a file made months ago gives
the same table and plot as a fresh study.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from typing import Any

from fallin.tools.experiments.sensitivity import BASELINE, GPS, multiple
from fallin.tools.experiments.sweep import format_value
from fallin.tools.experiments.sweep_report import Stats

Key = tuple[str, str, float | None]  # (controller, group, multiplier)


def cell_conditions(document: Mapping[str, Any]) -> dict[Key, Mapping[str, Any]]:
    """Every cell's condition (with its runs), by (controller, group, multiplier); x1 cells share the baseline."""
    found = {}
    for condition in document["conditions"]:
        for group, multiplier in condition["cells"]:
            found[(condition["controller"], group, multiplier)] = condition
    return found


def cell_stats(document: Mapping[str, Any]) -> dict[Key, Stats]:
    """Every cell's statistics, by (controller, group, multiplier)."""
    return {key: Stats.of_condition(condition) for key, condition in cell_conditions(document).items()}


def _success(stats: Stats) -> str:
    return f"{stats.successes}/{stats.runs}"


def _time(stats: Stats) -> str:
    if stats.time_median is None:
        return "-"
    ratio = stats.time_over_bound
    return f"{stats.time_median:.1f} s" + ("" if ratio is None else f" ({ratio:.1f}x)")


def _how(condition: Mapping[str, Any], stats: Stats) -> str:
    """How the runs ended, to say why a cell fails: median contacts and final-set error over all runs, then how
    many failed unsorted and how many sorted but still moving."""
    summaries = [run["summary"] for run in condition["runs"]]
    unsorted = sum(not s["sorted"] for s in summaries)
    moving = sum(s["sorted"] and not s["converged"] for s in summaries)
    text = f"{stats.collisions_median:g} contacts, {stats.set_error_median:.3f} m"
    failures = [f"{count} {what}" for count, what in ((unsorted, "unsorted"), (moving, "moving")) if count]
    return text + ("; " + ", ".join(failures) if failures else "")


def rows(document: Mapping[str, Any]) -> list[list[str]]:
    """The table's rows: the baseline, each group at each multiplier, then the gps row."""
    study = document["sensitivity"]
    conditions = cell_conditions(document)
    keys: list[tuple[str, str, float | None]] = [(BASELINE, "x1 (every group)", 1.0)]
    for group in study["groups"]:
        if group == GPS:
            continue
        keys += [(group, f"x{multiple(m)}", m) for m in study["multipliers"]]
    if GPS in study["groups"]:
        keys.append((GPS, "gps, not odom", None))
    found = []
    for group, label, multiplier in keys:
        row = [group, label]
        for controller in study["controllers"]:
            condition = conditions[(controller, group, multiplier)]
            stats = Stats.of_condition(condition)
            row += [_success(stats), _time(stats), _how(condition, stats)]
        found.append(row)
    return found


def _line(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def markdown(document: Mapping[str, Any]) -> str:
    """The study as markdown: what ran, what each group scales (with its field values), what is left out and
    why, then the table."""
    study = document["sensitivity"]
    field = study["field"]
    n, seeds = study["robots"], document["seeds"]
    max_time = document.get("max_time")
    lines = [
        f"`{study['command']}`",
        "",
        f"Profile field, scenario {document['scenario']}, n = {n}, seeds {seeds[0]}-{seeds[-1]}"
        + ("" if max_time is None else f", max time {format_value(max_time)} s")
        + ". Each group is scaled by each multiplier of its field value, every other error at its field value:",
        "",
    ]
    for group, keys in study["groups"].items():
        if group == GPS:
            lines.append('- gps: `errors.localization = "gps"` (the true y and heading), against the field\'s "odom"')
        else:
            lines.append(f"- {group}: " + ", ".join(f"`{key}` {format_value(field[key])}" for key in keys))
    for group, why in study["left_out"].items():
        lines.append(f"- left out: {group}, because {why}")
    lines += [
        "",
        "A run succeeds when it ends sorted and converged; the time is the median convergence time of the",
        "successful runs, and in brackets that median over the median physical bound. How the runs ended: the",
        "median contacts and final-set error over all runs, then the failures that ended unsorted, and those that",
        "ended sorted but still moving.",
        "",
    ]
    headers = ["group", "multiplier"]
    for controller in study["controllers"]:
        headers += [f"{controller} success", f"{controller} t med", f"{controller} runs ended"]
    lines += [_line(headers), _line(["---"] * 2 + ["---:"] * (len(headers) - 2))]
    lines += [_line(row) for row in rows(document)]
    return "\n".join(lines) + "\n"


def plot(document: Mapping[str, Any], out: str) -> None:
    """One panel per group: success rate (top) and median time over the bound (bottom) against the multiplier,
    a line per controller; the gps panel puts odom (the field's) at 0 and gps at 1."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    study = document["sensitivity"]
    stats = cell_stats(document)
    groups = list(study["groups"])
    size = (3.2 * len(groups), 6.2)
    figure, axes = plt.subplots(2, len(groups), figsize=size, squeeze=False, sharex="col", sharey="row")
    for column, group in enumerate(groups):
        top, bottom = axes[0][column], axes[1][column]
        for controller, marker in zip(study["controllers"], itertools.cycle("os^Dv"), strict=False):
            if group == GPS:
                points = [(0.0, stats[(controller, BASELINE, 1.0)]), (1.0, stats[(controller, GPS, None)])]
            else:
                points = [(m, stats[(controller, group, m)]) for m in study["multipliers"]]
            top.plot([x for x, _ in points], [100 * s.rate for _, s in points], marker=marker, label=controller)
            timed = [(x, s.time_over_bound) for x, s in points if s.time_over_bound is not None]
            bottom.plot([x for x, _ in timed], [r for _, r in timed], marker=marker, label=controller)
        top.set_title(group)
        top.set_ylim(-5, 105)
        for axis in (top, bottom):
            axis.grid(True, alpha=0.3)
            if group == GPS:
                axis.set_xticks([0.0, 1.0], ["odom", "gps"])
                axis.set_xlim(-0.4, 1.4)
            else:
                axis.set_xticks(study["multipliers"], [multiple(m) for m in study["multipliers"]])
        bottom.set_xlabel("x field value" if group != GPS else "localization")
        if column == 0:
            top.set_ylabel("success (%)")
            bottom.set_ylabel("median time / bound")
            top.legend(fontsize=8)
    axes[1][0].set_ylim(bottom=0)  # the row shares its y axis: set once all its lines are drawn
    figure.tight_layout()
    figure.savefig(out, dpi=110)
    plt.close(figure)
