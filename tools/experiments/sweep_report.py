"""What a sweep's runs say: per-condition statistics, the table, two result files side by side, and the plots.

Everything here reads the results document of `fallin.tools.experiments.sweep.results_document` (its runs), so a table,
a comparison and a plot of a file made months ago are computed exactly as those of a fresh sweep.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fallin.tools.cli.terminal import table
from fallin.tools.experiments.sweep import SweepError
from fallin.world.monitor import nearest_rank

Z95 = 1.959963984540054  # the 0.975 quantile of the standard normal: a two-sided 95% interval


def wilson(successes: int, runs: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a success rate: it stays inside [0, 1] and is honest at 0 or n successes,
    where the normal approximation collapses to a point. (0, 1) for no runs."""
    if runs == 0:
        return 0.0, 1.0
    p = successes / runs
    denominator = 1 + z * z / runs
    centre = (p + z * z / (2 * runs)) / denominator
    half = z / denominator * math.sqrt(p * (1 - p) / runs + z * z / (4 * runs * runs))
    low = 0.0 if successes == 0 else max(0.0, centre - half)  # exact at the ends: rounding must not exclude p
    high = 1.0 if successes == runs else min(1.0, centre + half)
    return low, high


def _median(values: Sequence[float]) -> float | None:
    return statistics.median(values) if values else None


@dataclass(frozen=True)
class Stats:
    """One condition's runs: success (ended sorted and converged) with its 95% Wilson interval; convergence time
    median and p90 (nearest rank) over the successful runs; medians of collisions, final-set error and the
    physical bound over all runs."""

    runs: int
    successes: int
    ci_low: float
    ci_high: float
    time_median: float | None
    time_p90: float | None
    collisions_median: float | None
    set_error_median: float | None
    bound_median: float | None

    @property
    def rate(self) -> float:
        return self.successes / self.runs if self.runs else math.nan

    @property
    def time_over_bound(self) -> float | None:
        if self.time_median is None or not self.bound_median:
            return None
        return self.time_median / self.bound_median

    def as_dict(self) -> dict[str, Any]:
        """What the table prints of the condition, as numbers (None where it prints '-'): a condition's "stats"
        in the results file, for a reader (pandas) that should not recompute them."""
        return {
            "runs": self.runs,
            "successes": self.successes,
            "rate": None if math.isnan(self.rate) else self.rate,
            "ci95": [self.ci_low, self.ci_high],
            "time_median": self.time_median,
            "time_p90": self.time_p90,
            "collisions_median": self.collisions_median,
            "set_error_median": self.set_error_median,
            "bound_median": self.bound_median,
            "time_over_bound": self.time_over_bound,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Stats:
        low, high = data["ci95"]
        names = ("time_median", "time_p90", "collisions_median", "set_error_median", "bound_median")
        return cls(int(data["runs"]), int(data["successes"]), low, high, *(data[name] for name in names))

    @classmethod
    def of_condition(cls, condition: Mapping[str, Any]) -> Stats:
        """A condition's statistics: those its results file holds, else computed from its runs (older files)."""
        stored = condition.get("stats")
        return cls.from_dict(stored) if stored is not None else cls.of(condition["runs"])

    @classmethod
    def of(cls, runs: Iterable[Mapping[str, Any]]) -> Stats:
        runs = list(runs)
        summaries = [run["summary"] for run in runs]
        times = sorted(s["convergence_time"] for s in summaries if s["sorted"] and s["converged"])
        bounds = [run["bound"] for run in runs if run["bound"] is not None]
        return cls(
            len(runs),
            len(times),
            *wilson(len(times), len(runs)),
            _median(times),
            nearest_rank(times, 0.9) if times else None,
            _median([s["collisions"] for s in summaries]),
            _median([s["position_set_error"] for s in summaries]),
            _median(bounds),
        )


def load(path: str) -> dict[str, Any]:
    """A results file, checked enough that the table and plots can read it."""
    try:
        document = json.loads(Path(path).read_text())
    except (OSError, ValueError) as error:
        raise SweepError(f"cannot read results file {path}: {error}") from None
    try:
        assert document["fallin_sweep"] == 1
        for condition in document["conditions"]:
            assert isinstance(condition["robots"], int) and isinstance(condition["settings"], dict)
            for run in condition["runs"]:
                summary = run["summary"]
                assert {"sorted", "converged", "convergence_time", "collisions", "position_set_error"} <= set(summary)
                assert "bound" in run
            if "stats" in condition:
                Stats.from_dict(condition["stats"])
    except (AssertionError, KeyError, TypeError, ValueError):
        raise SweepError(f"{path} is not a fallin sweep results file") from None
    return document


def _number(value: float | None, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def with_stats(document: dict[str, Any]) -> dict[str, Any]:
    """The results document with each condition's statistics ("stats": `Stats.as_dict`) beside its runs."""
    for condition in document["conditions"]:
        condition["stats"] = Stats.of(condition["runs"]).as_dict()
    return document


def _cells(stats: Stats) -> list[str]:
    ratio = stats.time_over_bound
    return [
        f"{stats.successes}/{stats.runs}",
        f"{100 * stats.ci_low:.0f}-{100 * stats.ci_high:.0f}%",
        _number(stats.time_median),
        _number(stats.time_p90),
        _number(stats.collisions_median, 0),
        _number(stats.set_error_median, 3),
        _number(stats.bound_median),
        _number(ratio),
    ]


HEADERS = ["success", "95% CI", "t med (s)", "t p90 (s)", "collisions", "set err (m)", "bound (s)", "t/bound"]


def report(document: Mapping[str, Any]) -> str:
    """The table of a results document: one row per condition."""
    rows = []
    for condition in document["conditions"]:
        label = condition.get("label") or "default"
        rows.append([f"n={condition['robots']} {label}", *_cells(Stats.of_condition(condition))])
    return table(["condition", *HEADERS], rows, left=1)


def _constants(document: Mapping[str, Any]) -> dict[str, Any]:
    """The settings that have one value across all of a document's conditions."""
    conditions = document["conditions"]
    first = conditions[0]["settings"] if conditions else {}
    return {
        k: v for k, v in first.items() if all(c["settings"].get(k, v) == v and k in c["settings"] for c in conditions)
    }


def _match_key(condition: Mapping[str, Any], ignored: set[str]) -> tuple:
    settings = {k: v for k, v in condition["settings"].items() if k not in ignored}
    return condition["robots"], tuple(sorted((k, json.dumps(v)) for k, v in settings.items()))


def compare(a: Mapping[str, Any], b: Mapping[str, Any], names: tuple[str, str] = ("A", "B")) -> str:
    """Two results side by side, conditions matched on n and the settings the two share. A setting constant in
    each file but different between them (controller.name=paper against exchange) is what is being compared, and
    is left out of the match and named in the header."""
    const_a, const_b = _constants(a), _constants(b)
    compared = {k for k in const_a.keys() | const_b.keys() if const_a.get(k) != const_b.get(k)}
    header = [f"{name}: {doc['command']}" for name, doc in zip(names, (a, b), strict=True)]
    if a.get("seeds") != b.get("seeds"):
        header.append("note: the two files ran different seeds")
    b_by_key = {_match_key(c, compared): c for c in b["conditions"]}
    rows, matched = [], set()
    for condition in a["conditions"]:
        key = _match_key(condition, compared)
        other = b_by_key.get(key)
        matched.add(key)
        sa = Stats.of_condition(condition)
        sb = Stats.of_condition(other) if other else None
        label = " ".join(["n=" + str(condition["robots"]), *(f"{k}={v}" for k, v in key[1])])
        rows.append([label, *_pair(sa, sb)])
    for condition in b["conditions"]:
        if _match_key(condition, compared) not in matched:
            label = " ".join(["n=" + str(condition["robots"]), condition.get("label") or ""]).strip()
            rows.append([label, *_pair(None, Stats.of_condition(condition))])
    headers = ["condition"]
    for column in ("success", "t med (s)", "set err (m)"):
        headers += [f"{names[0]} {column}", f"{names[1]} {column}"]
    headers.append(f"t {names[1]}/{names[0]}")
    return "\n".join([*header, "", table(headers, rows, left=1)])


def _pair(sa: Stats | None, sb: Stats | None) -> list[str]:
    def success(s: Stats | None) -> str:
        return "-" if s is None else f"{s.successes}/{s.runs} ({100 * s.ci_low:.0f}-{100 * s.ci_high:.0f}%)"

    def value(s: Stats | None, name: str, digits: int) -> str:
        return "-" if s is None else _number(getattr(s, name), digits)

    ratio = None
    if sa and sb and sa.time_median and sb.time_median is not None:
        ratio = sb.time_median / sa.time_median
    return [
        success(sa),
        success(sb),
        value(sa, "time_median", 1),
        value(sb, "time_median", 1),
        value(sa, "set_error_median", 3),
        value(sb, "set_error_median", 3),
        _number(ratio, 2),
    ]


def plot(documents: Sequence[Mapping[str, Any]], out: str) -> None:
    """Convergence time (median, bars to p90) and success rate (bars: the 95% interval) against n, one line per
    setting label (prefixed by the file when there are several)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    counts: set[int] = set()
    line = 0
    for index, document in enumerate(documents):
        lines: dict[str, list[tuple[int, Stats]]] = {}
        for condition in document["conditions"]:
            lines.setdefault(condition.get("label") or "default", []).append(
                (condition["robots"], Stats.of_condition(condition))
            )
        for label, points in lines.items():
            points.sort(key=lambda point: point[0])
            counts.update(n for n, _ in points)
            name = label if len(documents) == 1 else f"{index + 1}: {label}"
            dodge = 1.03**line  # lines side by side, so that their bars do not hide each other
            line += 1
            timed = [(n, s) for n, s in points if s.time_median is not None]
            left.errorbar(
                [n * dodge for n, _ in timed],
                [s.time_median for _, s in timed],
                yerr=[[0.0] * len(timed), [s.time_p90 - s.time_median for _, s in timed]],
                marker="o",
                capsize=3,
                label=name,
            )
            right.errorbar(
                [n * dodge for n, _ in points],
                [100 * s.rate for _, s in points],
                yerr=[[100 * (s.rate - s.ci_low) for _, s in points], [100 * (s.ci_high - s.rate) for _, s in points]],
                marker="o",
                capsize=3,
                label=name,
            )
    for axis, ylabel in ((left, "convergence time (s): median, bar to p90"), (right, "success (%), 95% Wilson CI")):
        axis.set_xscale("log", base=2)
        axis.set_xticks(sorted(counts), [str(n) for n in sorted(counts)])
        axis.minorticks_off()
        axis.set_xlabel("robots n")
        axis.set_ylabel(ylabel)
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=8)
    right.set_ylim(-5, 105)
    figure.tight_layout()
    figure.savefig(out, dpi=110)
    plt.close(figure)
