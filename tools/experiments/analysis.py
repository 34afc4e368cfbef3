"""The analysis behind `fallin analyze`: a recording's world states, events and statuses read back into a
report (sorted?, convergence, the x set, contacts, per robot its path and time per controller state), its text,
and the paper's Fig. 4 graphs (see tools/cli/commands/analyze.py)."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fallin.agents import wire
from fallin.agents.wire import Event, Keys, Status, WireError, WorldState
from fallin.tools.mcap.parts import SplitRecording, open_run
from fallin.tools.mcap.reader import Overview, Recording, RecordingError, status_line
from fallin.world.monitor import ConvergenceMonitor, RunSummary, is_sorted, position_set_error
from fallin.world.scenario import ConvergenceParams

PLOT_WIDTH = 1000
"""Pixels per run (two graphs) across."""
PLOT_HEIGHT = 420
PLOT_DPI = 100


@dataclass
class RunData:
    """What a recording holds about one run, decoded."""

    path: Path
    overview: Overview
    recording: Recording | SplitRecording
    states: list[WorldState] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    statuses: dict[int, list[Status]] = field(default_factory=dict)
    messages: dict[int, dict[str, int]] = field(default_factory=dict)
    bad: int = 0
    ids: list[int] = field(default_factory=list)
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 2)))
    """Positions: one row per state, one column per robot of `ids`, NaN where a state lacks a robot."""

    @property
    def incomplete(self) -> bool:
        return self.recording.incomplete


def load(path: str | Path) -> RunData:
    """Read a recording's world states, events, statuses and per-robot counts. RecordingError if unusable."""
    recording = open_run(path)
    overview = recording.overview(verify=False)  # the pass below checks every chunk
    if overview.run is None:
        raise RecordingError(f"{path}: no run name in the metadata or the topics")
    keys = Keys(overview.run)
    data = RunData(Path(path), overview, recording)
    for channel, message in recording.messages():
        topic = channel.topic
        kind = keys.channel_kind(topic)
        robot = keys.robot_of(topic)
        if robot is not None and kind in ("obs", "cmd", "status"):
            counts = data.messages.setdefault(robot, {"obs": 0, "cmd": 0, "status": 0})
            counts[kind] += 1
        try:
            if kind == "world_state":
                data.states.append(wire.decode(message.data, WorldState))
            elif kind == "event":
                data.events.append(wire.decode(message.data, Event))
            elif kind == "status" and robot is not None:
                data.statuses.setdefault(robot, []).append(wire.decode(message.data, Status))
        except WireError:
            data.bad += 1
    if not data.states:
        what = ""
        if recording.incomplete:
            what = f" (the file is {'damaged' if recording.damaged else 'incomplete'}: {recording.problem})"
        raise RecordingError(f"{path}: no world states of run {overview.run} to analyze{what}")
    data.ids = sorted({r.id for state in data.states for r in state.robots})
    column = {robot_id: i for i, robot_id in enumerate(data.ids)}
    data.t = np.array([state.t for state in data.states])
    data.xy = np.full((len(data.states), len(data.ids), 2), np.nan)
    for row, state in enumerate(data.states):
        for r in state.robots:
            data.xy[row, column[r.id]] = (r.x, r.y)
    return data


def closest_approach(xy: np.ndarray, block: int = 256) -> float:
    """The smallest centre-to-centre distance between two robots over all rows of `xy` (inf: fewer than two)."""
    n = xy.shape[1]
    if n < 2:
        return math.inf
    upper = np.triu_indices(n, k=1)
    best = math.inf
    for start in range(0, xy.shape[0], block):
        part = xy[start : start + block]
        dist = np.linalg.norm(part[:, :, None, :] - part[:, None, :, :], axis=3)[:, upper[0], upper[1]]
        if np.isfinite(dist).any():
            best = min(best, float(np.nanmin(dist)))
    return best


def _convergence_params(meta: dict[str, str]) -> ConvergenceParams:
    from fallin.world import scenario as scenarios

    name = meta.get("scenario")
    if name:
        try:
            return scenarios.load(name, profile=meta.get("profile") or None).profile.convergence
        except (scenarios.ScenarioError, OSError, ValueError):
            pass
    profile = meta.get("profile")
    if profile in scenarios.PROFILES:
        return scenarios.PROFILES[profile]().convergence
    return ConvergenceParams()


def _tick_period(states: list[WorldState], meta: dict[str, str]) -> float:
    steps = [(b.t - a.t) / (b.tick - a.tick) for a, b in itertools.pairwise(states) if b.tick > a.tick]
    if steps:
        return float(np.median(steps))
    try:
        return float(meta.get("tick", "0.1"))
    except ValueError:
        return 0.1


def _finished_summary(data: RunData) -> RunSummary | None:
    """The summary the run's "finished" event carries, if there is one and it is whole."""
    finished = next((e for e in reversed(data.events) if e.kind == "finished"), None)
    try:
        return RunSummary.from_dict(finished.detail) if finished is not None else None
    except ValueError:
        return None


def _convergence(data: RunData, summary: RunSummary | None) -> tuple[float | None, bool, str]:
    """(convergence time, converged, where from): the "finished" summary's, else recomputed from the states."""
    if summary is not None:
        return summary.convergence_time, summary.converged, "finished"
    monitor = ConvergenceMonitor(_convergence_params(data.overview.metadata))
    for state in data.states:
        monitor.update(state)
    return monitor.converged_at, monitor.converged_at is not None, "recomputed"


def _starts(data: RunData, summary: RunSummary | None) -> dict[int, tuple[float, float]]:
    """Where each robot started: the finished summary knows exactly (a world server publishes no state before its
    first tick); otherwise where the recording first shows it."""
    start = {r.id: (r.x0, r.y0) for r in summary.robots} if summary is not None else {}
    for state in data.states:
        for r in state.robots:
            start.setdefault(r.id, (r.x, r.y))
    return start


def _robot_rows(data: RunData, start: dict[int, tuple[float, float]]) -> list[dict[str, Any]]:
    """Per robot: start and end, path length, time in each controller state, message counts."""
    steps = np.linalg.norm(np.diff(data.xy, axis=0), axis=2)
    path_length = np.nansum(steps, axis=0) if len(data.states) > 1 else np.zeros(len(data.ids))
    period = _tick_period(data.states, data.overview.metadata)
    end = {r.id: r for r in data.states[-1].robots}
    robots = []
    for i, robot_id in enumerate(data.ids):
        time_in: dict[str, float] = {}
        reports = sorted(data.statuses.get(robot_id, []), key=lambda s: s.tick)
        for k, report in enumerate(reports):
            ticks = reports[k + 1].tick - report.tick if k + 1 < len(reports) else 1
            time_in[report.state] = time_in.get(report.state, 0.0) + ticks * period
        robots.append(
            {
                "id": robot_id,
                "x0": start[robot_id][0],
                "y0": start[robot_id][1],
                "x": end[robot_id].x if robot_id in end else None,
                "y": end[robot_id].y if robot_id in end else None,
                "path_length": float(path_length[i]),
                "time_in_state": {name: round(value, 9) for name, value in sorted(time_in.items())},
                "final_state": reports[-1].state if reports else None,
                "messages": data.messages.get(robot_id, {"obs": 0, "cmd": 0, "status": 0}),
            }
        )
    return robots


def analyze(data: RunData) -> dict[str, Any]:
    """The analysis of one run (what `fallin analyze --json` prints per file)."""
    meta = data.overview.metadata
    final = data.states[-1]
    summary = _finished_summary(data)
    convergence_time, converged, source = _convergence(data, summary)
    closest = closest_approach(data.xy)
    start = _starts(data, summary)
    end = {r.id: r for r in final.robots}
    common = [i for i in data.ids if i in end]
    set_error = position_set_error((start[i][0] for i in common), (end[i].x for i in common))
    return {
        "file": str(data.path),
        "status": status_line(_status_overview(data)),
        "complete": not data.incomplete,
        "run": data.overview.run,
        "scenario": meta.get("scenario") or (summary.scenario if summary else None),
        "profile": meta.get("profile") or (summary.profile if summary else None),
        "seed": meta.get("seed") or (summary.seed if summary else None),
        "n": len(data.ids),
        "sorted": is_sorted(final),
        "converged": converged,
        "convergence_time": convergence_time,
        "convergence_source": source,
        "sim_time": final.t,
        "ticks": final.tick,
        "states": len(data.states),
        "collisions": final.collisions,
        "closest_approach": closest if math.isfinite(closest) else None,
        "position_set_error": set_error,
        "bad_messages": data.bad,
        "robots": _robot_rows(data, start),
    }


def _status_overview(data: RunData) -> Overview:
    """The overview with the counts of the pass just made (a truncated file's readable messages)."""
    overview = data.overview
    if data.recording.incomplete and overview.finalized:
        overview.problem, overview.damaged = data.recording.problem, data.recording.damaged
        overview.summary_problem, overview.stopped = data.recording.summary_problem, data.recording.stopped
    return overview


def format_text(report: dict[str, Any]) -> str:
    when = report["convergence_time"]
    converged = "no"
    if report["converged"] and when is not None:
        converged = f"yes (at {when:.2f} s, {report['convergence_source']})"
    closest = report["closest_approach"]
    lines = [
        f"file      {report['file']}",
        f"status    {report['status']}",
        f"run       {report['run']}   scenario {report['scenario'] or '?'}   profile {report['profile'] or '?'}"
        f"   seed {report['seed'] or '?'}   robots {report['n']}",
        f"sorted    {'yes' if report['sorted'] else 'no'}   converged {converged}",
        f"time      {report['sim_time']:.2f} s ({report['ticks']} ticks, {report['states']} states recorded)",
        f"contacts  {report['collisions']} collisions   closest approach "
        + (f"{closest:.3f} m (centre to centre)" if closest is not None else "-"),
        f"x set     final set of x differs from the initial one by at most {report['position_set_error']:.4f} m",
        "",
        f"{'id':>4} {'x0':>8} {'y0':>8} {'x':>8} {'y':>8} {'path m':>8}  {'obs/cmd/status':>16}  time in state (s)",
    ]
    for robot in report["robots"]:
        counts = robot["messages"]
        states = ", ".join(f"{name} {seconds:.1f}" for name, seconds in robot["time_in_state"].items()) or "-"
        x = f"{robot['x']:8.3f}" if robot["x"] is not None else f"{'-':>8}"
        y = f"{robot['y']:8.3f}" if robot["y"] is not None else f"{'-':>8}"
        lines.append(
            f"{robot['id']:4d} {robot['x0']:8.3f} {robot['y0']:8.3f} {x} {y} {robot['path_length']:8.3f}"
            f"  {counts['obs']:>5d}/{counts['cmd']}/{counts['status']:<5d}  {states}"
        )
    return "\n".join(lines)


def plot(runs: list[tuple[RunData, dict[str, Any]]], out: str | Path) -> None:
    """Fig. 4's pair of graphs per run, runs side by side, into a PNG of len(runs) * PLOT_WIDTH x PLOT_HEIGHT."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    width, height = PLOT_WIDTH * len(runs) / PLOT_DPI, PLOT_HEIGHT / PLOT_DPI
    fig, axes = plt.subplots(1, 2 * len(runs), figsize=(width, height), dpi=PLOT_DPI)
    letters = "abcdefgh"
    try:
        for k, (data, report) in enumerate(runs):
            ax_t, ax_xy = axes[2 * k], axes[2 * k + 1]
            label = f"{report['scenario'] or report['run']} [{report['profile'] or '?'}]"
            if not report["complete"]:
                label += " (incomplete)"
            for i, robot_id in enumerate(data.ids):
                xs, ys = data.xy[:, i, 0], data.xy[:, i, 1]
                (line,) = ax_t.plot(data.t, xs, linewidth=1.2, label=f"{robot_id}")
                ax_xy.plot(xs, ys, linewidth=1.2, color=line.get_color())
                finite = np.flatnonzero(np.isfinite(xs) & np.isfinite(ys))
                if finite.size:
                    last = finite[-1]
                    ax_xy.plot(xs[last], ys[last], "o", markersize=7, color=line.get_color())
            ax_t.set_title(f"({letters[2 * k]}) x(t): {label}", fontsize=9)
            ax_t.set_xlabel("t (s)")
            ax_t.set_ylabel("x (m)")
            ax_t.legend(title="robot", fontsize=7, title_fontsize=7, loc="best")
            ax_xy.set_title(f"({letters[2 * k + 1]}) y(x): {label}", fontsize=9)
            ax_xy.set_xlabel("x (m)")
            ax_xy.set_ylabel("y (m)")
            for ax in (ax_t, ax_xy):
                ax.grid(True, linewidth=0.4, alpha=0.5)
        fig.tight_layout()
        fig.savefig(out, dpi=PLOT_DPI, format="png")
    finally:
        plt.close(fig)
