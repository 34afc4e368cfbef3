"""The child processes of `fallin bench` (tools/bench/suite.py): one benchmark's JSON, and the three measurements
that run over the suite's own zenoh router (recorder against a bare subscriber, robot memory against a bare
session, the world server at n = 1000 against a load generator)."""

from __future__ import annotations

import contextlib
import json
import sys
import threading
from pathlib import Path
from typing import Any

from fallin.agents.wire import Keys
from fallin.tools.mcap.overview import RecordingError
from fallin.tools.mcap.reader import Recording
from fallin.tools.processes.supervisor import Child
from fallin.tools.zenoh.session import free_port
from fallin.world.monitor import RunSummary

READY_TIMEOUT = 60.0
FLAT_OUT = 100_000.0
"""Ticks/s asked of the record publisher: more than it can send, so it sends as fast as the subscriber lets it."""
MEMORY_WINDOW = 1.0
"""Seconds of a running run over which each process's VmRSS is sampled (the peak is kept)."""
BARE_SESSION = """
import json, signal, sys
signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})  # zenoh's threads inherit the mask
import numpy, zenoh
config = zenoh.Config()
config.insert_json5("mode", '"client"')
config.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
config.insert_json5("scouting/multicast/enabled", "false")
session = zenoh.open(config)
print("ready", flush=True)
signal.sigwait({signal.SIGINT, signal.SIGTERM})
session.close()
"""


class SectionError(RuntimeError):
    """A benchmark could not give its figures; the message is the reason its row shows."""


def _reason(proc: Child, status: int | None) -> str:
    last = next((line for line in reversed(proc.err or proc.out) if line.strip()), "")
    return f"{' '.join(proc.args[1:4])} exited with status {status}" + (f": {last.strip()}" if last else "")


def python_json(argv: list[str], timeout: float, stop: threading.Event) -> Any:
    """Run `python -m ARGV` to its end and return the JSON document it printed last (it may span lines)."""
    proc = Child(["-m", *argv], stderr="pipe")
    status = proc.finish(timeout, stop)
    if stop.is_set():
        raise SectionError("interrupted")
    starts = [i for i, line in enumerate(proc.out) if line.startswith(("{", "["))]
    if status != 0 or not starts:
        raise SectionError(_reason(proc, status))
    try:
        return json.loads("\n".join(proc.out[starts[0] :]))
    except json.JSONDecodeError as error:
        raise SectionError(f"{argv[0]} printed no JSON document: {error}") from error


class Context:
    """What the sections share: a scratch directory, the stop event, the in-process loop figures (by n) and a
    zenoh router on a free port of 127.0.0.1, started when a section first asks for it."""

    def __init__(self, workdir: Path, stop: threading.Event) -> None:
        self.workdir, self.stop = workdir, stop
        self.loops: dict[int, dict[str, float]] = {}
        self._children = contextlib.ExitStack()
        self._endpoint: str | None = None

    def __enter__(self) -> Context:
        return self

    def __exit__(self, *exc: object) -> None:
        self._children.close()

    def start(self, argv: list[str], ready: str | None = None, stream: str = "out") -> Child:
        """A child that is stopped (SIGINT, then SIGKILL) when the suite ends, if not before; `ready`: a regex of
        the line to wait for."""
        proc = Child(argv, stderr="pipe")
        self._children.callback(proc.stop)
        if ready is not None and proc.wait_for(ready, stream, READY_TIMEOUT, self.stop) is None:
            proc.stop()
            raise SectionError("interrupted" if self.stop.is_set() else f"not ready: {_reason(proc, proc.poll())}")
        return proc

    @property
    def endpoint(self) -> str:
        if self._endpoint is None:
            endpoint = f"tcp/127.0.0.1:{free_port()}"
            self.start(["-m", "fallin.tools.cli", "router", "--listen", endpoint], ready=r"^ready\b")
            self._endpoint = endpoint
        return self._endpoint


def _stream(ctx: Context, run: str, robots: int, ticks: int) -> tuple[dict[str, Any], Child]:
    """Send `ticks` ticks of record's generated `robots`-robot traffic of run `run`, flat out, then the "finished"
    event: the publisher's report (counts per key), and the publisher, to be stopped once the sink has it all
    (it stays up until then: closing its session at once could drop the tail of its send queue)."""
    argv = [
        "-m",
        "fallin.tools.bench.record",
        "publish",
        "--run",
        run,
        "--robots",
        str(robots),
        "--tick-rate",
        str(FLAT_OUT),
    ]
    publisher = ctx.start([*argv, "--ticks", str(ticks), "--finish", "--connect", ctx.endpoint])
    sent_line = publisher.wait_for("^sent ", timeout=READY_TIMEOUT + ticks, stop=ctx.stop)
    if sent_line is None:
        raise SectionError(f"the publisher did not finish: {_reason(publisher, publisher.poll())}")
    return json.loads(sent_line.string.removeprefix("sent ")), publisher


def _rate(messages: int, first_ns: int, last_ns: int) -> float:
    if messages < 2 or last_ns <= first_ns:
        raise SectionError(f"too few messages to time ({messages})")
    return (messages - 1) / ((last_ns - first_ns) / 1e9)


def recorder_against_bare(ctx: Context, robots: int, ticks: int) -> dict[str, dict[str, Any]]:
    """The same flat-out stream to a subscriber that only counts, then to `fallin record`: for each, the rate at
    which messages arrived (first to last arrival; the recorder's log times) and how many were lost."""
    run = f"bench-bare-{robots}"
    sub = ctx.start(
        ["-m", "fallin.tools.bench.probes", "subscriber", "--run", run, "--connect", ctx.endpoint], r"^ready"
    )
    sent, publisher = _stream(ctx, run, robots, ticks)
    got_line = sub.wait_for("^received ", timeout=READY_TIMEOUT, stop=ctx.stop)
    publisher.stop()
    if got_line is None:
        raise SectionError(f"the bare subscriber did not finish: {_reason(sub, sub.poll())}")
    got = json.loads(got_line.string.removeprefix("received "))
    sub.stop()
    bare = {"rate": _rate(got["messages"], got["first_ns"], got["last_ns"]), "lost": sent["messages"] - got["messages"]}

    run, path = f"bench-record-{robots}", ctx.workdir / "record.mcap"
    argv = ["-m", "fallin.tools.cli", "record", str(path), "--run", run, "--force", "--connect", ctx.endpoint]
    recorder = ctx.start(argv, ready=r"ready", stream="err")
    sent, publisher = _stream(ctx, run, robots, ticks)
    status = recorder.finish(READY_TIMEOUT, ctx.stop)
    publisher.stop()
    missed = next((int(line.split()[1]) for line in recorder.out if line.startswith("missed ")), None)
    if status != 0 or missed is None:
        raise SectionError(f"the recorder failed: {_reason(recorder, status)}")
    counted = set(sent["counts"]) - {Keys(run).world_events}
    try:
        times = [message.log_time for _, message in Recording(path).messages(counted)]
    except RecordingError as error:
        raise SectionError(f"the recording cannot be read: {error}") from error
    recorded = {"rate": _rate(len(times), min(times, default=0), max(times, default=0)), "missed": missed}
    recorded["lost"] = sum(n for key, n in sent["counts"].items() if key in counted) - len(times)
    recorded["mean_bytes"] = sent["bytes"] / max(sent["messages"], 1)
    return {"recorder": recorded, "bare": bare}


def vm_rss_mb(pid: int) -> float:
    """VmRSS of a running process, from /proc (MB)."""
    with open(f"/proc/{pid}/status", encoding="ascii") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise SectionError(f"no VmRSS for pid {pid}")


def robot_memory(ctx: Context, robots: int) -> dict[str, Any]:
    """VmRSS of each robot process of a running realtime run (a lockstep run of a few robots converges before
    a second is over), and of a bare zenoh + numpy session."""
    run, endpoint = "bench-memory", ctx.endpoint
    bare = ctx.start(["-c", BARE_SESSION, endpoint], ready=r"^ready")
    argv = ["-m", "fallin.tools.cli", "world", "--scenario", "random", "--robots", str(robots), "--run", run]
    argv += ["--clock", "realtime", "--max-time", "1000", "--start-timeout", str(READY_TIMEOUT)]
    world = ctx.start([*argv, "--connect", endpoint])
    procs = [
        ctx.start(["-m", "fallin.tools.cli", "robot", "--run", run, "--id", str(rid), "--connect", endpoint])
        for rid in range(1, robots + 1)
    ]
    if world.wait_for(r"run \S+ started", "err", READY_TIMEOUT, ctx.stop) is None:
        raise SectionError(f"the world did not start: {_reason(world, world.poll())}")
    peaks = [0.0] * (len(procs) + 1)
    for _ in range(10):  # samples of a running process, not a wait for anything
        for k, proc in enumerate([bare, *procs]):
            if proc.poll() is not None:
                raise SectionError(f"a process ended while it was measured: {_reason(proc, proc.poll())}")
            peaks[k] = max(peaks[k], vm_rss_mb(proc.pid))
        if ctx.stop.wait(MEMORY_WINDOW / 10):
            raise SectionError("interrupted")
    if world.poll() is not None:
        raise SectionError(f"the run ended while it was measured: {_reason(world, world.poll())}")
    for proc in (world, *procs, bare):
        proc.stop()
    return {"robots_mb": peaks[1:], "bare_mb": peaks[0]}


def world_server(ctx: Context, robots: int, ticks: int) -> dict[str, Any]:
    """A lockstep world of `robots` robots, every one answered by the load generator: its ticks/s over `ticks`."""
    from fallin.world import scenario as scenarios

    run, endpoint = f"bench-server-{robots}", ctx.endpoint
    tick = scenarios.load("random", profile="lifelike", robots=robots).profile.world.tick
    argv = ["-m", "fallin.tools.cli", "world", "--scenario", "random", "--robots", str(robots), "--run", run, "--json"]
    argv += ["--connect", endpoint, "--max-time", repr(ticks * tick), "--start-timeout", str(READY_TIMEOUT)]
    world = ctx.start([*argv, "--command-timeout", "60"])
    argv = ["-m", "fallin.tools.bench.probes", "loadgen", "--run", run, "--robots", str(robots), "--connect", endpoint]
    loadgen = ctx.start(argv, ready=r"^ready")
    print(
        f"fallin bench: server: the world and the load generator of {robots} robots are up", file=sys.stderr, flush=True
    )
    status = world.finish(READY_TIMEOUT + ticks * 60, ctx.stop)
    loadgen.stop()
    line = next((line for line in reversed(world.out) if line.startswith("{")), None)
    if ctx.stop.is_set():
        raise SectionError("interrupted")
    if line is None:
        raise SectionError(f"the world gave no summary: {_reason(world, status)}")
    summary = RunSummary.from_dict(json.loads(line))
    served = summary.served
    if served is None or served.timing.ticks_per_second is None:
        raise SectionError("the world's summary has no timing")
    late = sum(served.late_commands.values()) + sum(served.missed_ticks.values())
    return {"ticks_per_s": served.timing.ticks_per_second, "ticks": summary.ticks, "late": late}
