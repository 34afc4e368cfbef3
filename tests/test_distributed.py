"""The distributed run with real processes over real sockets: `fallin run` sorts, each robot in its own process;
lockstep equals `fallin sim` float for float; identical robot replicas claim distinct ids.

Everything is on 127.0.0.1 on free ports with multicast scouting off (the fallin commands' defaults). Waits are on
lines and events with timeouts, never sleeps. Every process a test starts carries a tag in its environment (and
passes it on to its children), and the autouse fixture `no_process_left` fails the test if any tagged process
outlives it. The helpers here are shared with test_faults.py.

The scenarios are picked with `fallin sim` in this process (`converging`): the first seed, preferred ones first,
whose run converges sorted within a few hundred (lifelike) or thousand (ideal) ticks, so the tests keep working
when the controller's tuning changes.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import re
import select
import signal
import subprocess
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import pytest
from zenoh_helpers import FALLIN

from fallin.agents.controllers import paper as controller
from fallin.tools.experiments.inprocess import simulate
from fallin.tools.processes import supervisor as procs
from fallin.tools.zenoh.session import free_port
from fallin.world import scenario as scenarios
from fallin.world.monitor import inversions
from fallin.world.world import World

REPO_ROOT = Path(__file__).resolve().parent.parent
TAG_VARIABLE = "FALLIN_TEST_PROCESS_TAG"  # not a setting: only marks the processes a test started
TIMEOUT = 20.0
RUN_TIMEOUT = 120.0


# --- processes ------------------------------------------------------------------------------------------------


class Proc(procs.Child):
    """`python -m fallin.tools.cli *argv` (or `python script *argv`) supervised by tools/processes/supervisor.py (its
    own process group, stdout and stderr each read line by line), tagged in its environment as a process of the current
    test."""

    def __init__(self, argv: list[str], tag: str, script: str | None = None) -> None:
        pythonpath = os.pathsep.join(filter(None, [str(REPO_ROOT), os.environ.get("PYTHONPATH")]))
        env = procs.child_environment(drop_prefix="FALLIN_", PYTHONPATH=pythonpath, **{TAG_VARIABLE: tag})
        super().__init__([*([script] if script else FALLIN), *argv], stderr="pipe", cwd=REPO_ROOT, env=env)

    def expect(self, pattern: str, stream: str = "err", timeout: float = TIMEOUT, anywhere: bool = False) -> re.Match:
        """The first line of `stream` ("out" or "err") after the one the last `expect` matched (with `anywhere`:
        since the start) that matches the regex `pattern`; fails after `timeout` s or if the stream ends first."""
        try:
            return super().expect(pattern, stream, timeout, anywhere)[1]
        except procs.ProcessError as error:
            raise AssertionError(str(error)) from None

    def finish(self, timeout: float = RUN_TIMEOUT) -> int:  # type: ignore[override]
        """Wait for the exit status (and for both streams to be read to the end)."""
        try:
            status = self.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{self.args[3:]} still running after {timeout} s; stderr: {self.err[-20:]}") from None
        self.rest("out", TIMEOUT)
        self.rest("err", TIMEOUT)
        return status

    def summary(self) -> dict:
        """The JSON summary the process printed on stdout (after `finish`)."""
        documents = [line for line in self.out if line.startswith("{")]
        assert documents, f"no JSON summary on stdout of {self.args[3:]}: {self.out[-5:]}; stderr: {self.err[-20:]}"
        return json.loads(documents[-1])

    def signal(self, sig: int) -> None:
        """`sig` to this process alone (not its group)."""
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.pid, sig)


def stop(proc: Proc, sig: int = signal.SIGINT, timeout: float = TIMEOUT) -> int:
    """Send `sig` to `proc` if it is still running and wait for it; SIGKILL its group if it lingers."""
    status, killed = procs.Child.stop(proc, timeout, sig)
    if killed:
        raise AssertionError(f"{proc.args[3:]} ignored signal {sig} for {timeout} s: killed")
    return status


def tagged_processes(tag: str) -> list[tuple[int, str]]:
    """(pid, command line) of every live process whose environment carries `tag`."""
    needle = f"{TAG_VARIABLE}={tag}".encode()
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            environ = (entry / "environ").read_bytes()
            if needle not in environ.split(b"\0"):
                continue
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
            if state == "Z":  # exited, not yet reaped by its parent: nothing runs
                continue
            found.append((int(entry.name), (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()))
        except OSError:  # gone meanwhile, or not ours
            continue
    return found


def wait_gone(pids: list[int], timeout: float) -> bool:
    """Wait until none of `pids` runs (they need not be our children: pidfds, no polling); False on timeout."""
    poller = select.poll()
    fds = []
    try:
        for pid in pids:
            try:
                fd = os.pidfd_open(pid)
            except ProcessLookupError:
                continue
            fds.append(fd)
            poller.register(fd, select.POLLIN)
        deadline = time.monotonic() + timeout
        pending = set(fds)
        while pending:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            for fd, _ in poller.poll(remaining * 1e3):
                pending.discard(fd)
                poller.unregister(fd)
        return True
    finally:
        for fd in fds:
            os.close(fd)


class Processes:
    """The processes of one test: `start(argv)` and, at the end, the check that none of them (nor any child of
    theirs) is left."""

    def __init__(self) -> None:
        self.tag = uuid.uuid4().hex
        self.started: list[Proc] = []

    def start(self, *argv: str, script: str | None = None) -> Proc:
        """`fallin *argv`, or the Python file `script` with `argv`."""
        proc = Proc(list(argv), self.tag, script)
        self.started.append(proc)
        return proc

    def router(self, endpoint: str | None = None) -> tuple[Proc, str]:
        """A fallin router on `endpoint` (default: a free port), once ready, and its endpoint."""
        endpoint = endpoint or f"tcp/127.0.0.1:{free_port()}"
        proc = self.start("router", "--listen", endpoint)
        proc.expect(r"^ready", stream="out")
        return proc, endpoint

    def cleanup(self) -> list[tuple[int, str]]:
        """Stop what is still running (SIGINT, then SIGKILL); return the tagged processes that were left."""
        for proc in reversed(self.started):
            if proc.poll() is None:
                with contextlib.suppress(AssertionError):
                    stop(proc, timeout=10)
        left = tagged_processes(self.tag)
        if left:  # children of a process that just ended may still be on their way out
            wait_gone([pid for pid, _ in left], timeout=10)
            left = tagged_processes(self.tag)
        for pid, _ in left:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        return left


@pytest.fixture
def processes():
    """Start processes for a test; afterwards assert that none of them, nor any process they started, is left."""
    procs = Processes()
    try:
        yield procs
    finally:
        left = procs.cleanup()
    assert not left, f"processes left behind: {left}"


# --- scenarios ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """A scenario for a distributed run, and what `fallin sim` made of it."""

    name: str
    profile: str
    n: int
    seed: int
    max_time: float
    report: dict

    def args(self) -> list[str]:
        """Its options for `fallin run` and `fallin world`, with a command timeout that no busy machine reaches (a
        tick missed for want of CPU would rightly break the comparison with `fallin sim`)."""
        options = {"--scenario": self.name, "--profile": self.profile, "--robots": self.n, "--seed": self.seed}
        options.update({"--max-time": self.max_time, "--command-timeout": 30})
        return [str(item) for option in options.items() for item in option]


PREFERRED_SEEDS = {("lifelike", 4): (2, 3, 10), ("lifelike", 8): (8,), ("ideal", 4): (7, 3), ("ideal", 8): (1, 4)}
MAX_TIME = {"lifelike": 120.0, "ideal": 40.0}  # simulated seconds: 1200 lifelike ticks, 8000 ideal ticks
MAX_TICKS = {"lifelike": 1000, "ideal": 6000}


@functools.cache
def converging(profile: str, n: int, min_ticks: int = 0) -> Case:
    """The random scenario of `n` robots whose first seed (preferred ones first) starts unsorted and converges
    sorted in `fallin sim` within MAX_TICKS[profile] ticks (and not before `min_ticks`)."""
    max_time = MAX_TIME[profile]
    seeds = [*PREFERRED_SEEDS.get((profile, n), ()), *range(1, 41)]
    for seed in dict.fromkeys(seeds):
        scenario = scenarios.load("random", profile=profile, robots=n, seed=seed, max_time=max_time)
        if inversions(World(scenario).state()) == 0:
            continue
        report = simulate(scenario)
        if report.succeeded() and min_ticks <= report.ticks <= MAX_TICKS[profile]:
            return Case("random", profile, n, seed, max_time, report.to_dict())
    pytest.fail(f"no random {profile} scenario of {n} robots converges within {MAX_TICKS[profile]} ticks in fallin sim")


def final_positions(report: dict) -> list[tuple]:
    return [(r["id"], r["x0"], r["y0"], r["x"], r["y"]) for r in report["robots"]]


def robot_pids(run: Proc, n: int) -> tuple[dict[int, int], int]:
    """From `fallin run`'s stderr: each robot's pid as its ready line gives it, and the world's pid."""
    listed = run.expect(r"fallin run: run \S+ on \S+: router pid (\d+), world pid (\d+), robot pids (.*)$")
    world_pid = int(listed.group(2))
    announced = {int(k): int(v) for k, v in (item.split(":") for item in listed.group(3).split(", "))}
    ready = {}
    for _ in range(n):
        match = run.expect(r"^robot (\d+) ready \(run \S+, pid (\d+)\)")
        ready[int(match.group(1))] = int(match.group(2))
    assert ready == announced, (ready, announced)
    return ready, world_pid


# --- tests ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("profile", "n"), [("ideal", 4), ("ideal", 8), ("lifelike", 4), ("lifelike", 8)], ids=lambda v: str(v)
)
def test_fallin_run_sorts_each_robot_in_its_own_process(processes, profile, n):
    case = converging(profile, n)
    run = processes.start("run", *case.args(), "--json")
    pids, world_pid = robot_pids(run, n)
    assert len(set(pids.values())) == n and not {world_pid, run.pid} & set(pids.values())
    assert run.finish() == 0, run.err[-20:]
    report = run.summary()
    assert report["sorted"] and report["converged"]
    assert (report["n"], report["profile"], report["clock"]) == (n, profile, "lockstep")
    assert report["rejected"] == {} and report["late_commands"] == {} and report["missed_ticks"] == {}
    assert report["timing"]["obs_to_cmd"]["count"] == n * report["ticks"]  # every robot answered every tick
    # Lockstep is `fallin sim`, float for float.
    assert final_positions(report) == final_positions(case.report)
    assert (report["ticks"], report["convergence_time"]) == (case.report["ticks"], case.report["convergence_time"])
    print(
        f"{profile} n={n} seed {case.seed}: {report['ticks']} ticks in {report['timing']['wall_time']:.1f} s, "
        f"{report['timing']['ticks_per_second']:.0f} ticks/s, obs->cmd median "
        f"{report['timing']['obs_to_cmd']['median_us']:.0f} us"
    )


def _avoidance_in_play(scenario: scenarios.Scenario) -> tuple[dict, set[str]]:
    states: set[str] = set()

    def watch(observations, commands, memories, state) -> None:
        states.update(memory.state for memory in memories.values())

    return simulate(scenario, observers=(watch,)).to_dict(), states


@pytest.mark.parametrize(
    ("name", "profile", "n", "seed", "max_time"),
    [("paper-e", "lifelike", 7, 3, 40.0), ("random", "ideal", 6, 5, 8.0), ("paper-e", "field", 7, 3, 40.0)],
    ids=["lifelike", "ideal", "field"],
)
def test_lockstep_equals_fallin_sim_float_for_float(processes, name, profile, n, seed, max_time):
    scenario = scenarios.load(name, profile=profile, robots=n, seed=seed, max_time=max_time)
    expected, states = _avoidance_in_play(scenario)
    if profile != "ideal":  # noise, dispersal and collision avoidance all in play
        sensors, params = scenario.profile.sensors, scenario.profile.controller
        assert sensors.range_noise > 0 and sensors.bearing_noise > 0 and params.dispersal_duration > 0
        assert {controller.DISPERSE, controller.AVOID} <= states, f"avoidance never ran: states {states}"
    if profile == "field":  # and every error model the lockstep clock has
        errors = scenario.profile.errors
        assert errors.localization == "odom" and errors.speed_slip and errors.laser_dropout and errors.clock_drift
    case = Case(name, profile, n, seed, max_time, expected)
    run = processes.start("run", *case.args(), "--clock", "lockstep", "--json")
    assert run.finish() in (0, 1), run.err[-20:]
    report = run.summary()
    assert report["late_commands"] == {} and report["missed_ticks"] == {}
    assert final_positions(report) == final_positions(expected)  # ==, not approx
    same = ("ticks", "sim_time", "collisions", "sorted", "converged", "convergence_time", "position_set_error")
    assert {key: report[key] for key in same} == {key: expected[key] for key in same}
    assert report["closest_approach"] == expected["closest_approach"]


@pytest.mark.parametrize("name", ["exchange", "ladder"])
def test_fallin_run_controller_reaches_every_robot_process(processes, name):
    """`fallin run --controller NAME` reaches the robots through the world's claim reply: the lockstep run ends
    on the floats of `fallin sim --controller NAME`, which are not the paper controller's."""
    load = functools.partial(scenarios.load, "random", profile="lifelike", robots=4, seed=1002, max_time=20.0)
    expected = simulate(load(controller=name)).to_dict()
    assert final_positions(expected) != final_positions(simulate(load()).to_dict())
    case = Case("random", "lifelike", 4, 1002, 20.0, expected)
    run = processes.start("run", *case.args(), "--controller", name, "--clock", "lockstep", "--json")
    assert run.finish() in (0, 1), run.err[-20:]
    report = run.summary()
    assert report["late_commands"] == {} and report["missed_ticks"] == {} and report["rejected"] == {}
    assert final_positions(report) == final_positions(expected)  # ==, not approx
    assert report["ticks"] == expected["ticks"]
    if name == "exchange":
        assert expected["ticks"] == 200  # not converged: it ran the whole 20 s
    else:
        assert expected["converged"]  # the ladder sorts 4 robots well within 20 s


def test_identical_replicas_claim_distinct_ids_and_sort(processes, tmp_path):
    """Replicas as compose runs them (--id-file): each claims its own id, one that remembers id 4 from an earlier
    start gets it back, and a surplus replica, refused because the run is full, exits 0 instead of failing."""
    case = converging("lifelike", 4)
    router, endpoint = processes.router()
    world = processes.start("world", *case.args(), "--run", "replicas", "--connect", endpoint, "--json")
    world.expect(r"waiting for robots 1, 2, 3, 4")
    id_files = [tmp_path / f"replica-{index}.id" for index in range(case.n + 1)]
    id_files[0].write_text("replicas 4\n", encoding="utf-8")
    id_files[1].write_text("another-run 1\n", encoding="utf-8")
    argv = ("robot", "--run", "replicas", "--connect", endpoint, "--id-file")
    robots = [processes.start(*argv, str(path)) for path in id_files[: case.n]]
    claimed = [int(robot.expect(r"^robot (\d+) ready").group(1)) for robot in robots]
    assert claimed[0] == 4 and sorted(claimed) == [1, 2, 3, 4]
    assert [path.read_text(encoding="utf-8") for path in id_files[: case.n]] == [f"replicas {i}\n" for i in claimed]
    surplus = processes.start(*argv, str(id_files[-1]))
    assert surplus.finish(TIMEOUT) == 0, surplus.err
    assert "full: run replicas has no free robot id" in "\n".join(surplus.err)
    assert not id_files[-1].exists()
    assert world.finish() == 0, world.err[-20:]
    report = world.summary()
    assert report["sorted"] and report["converged"]
    assert final_positions(report) == final_positions(case.report)
    assert [robot.finish(TIMEOUT) for robot in robots] == [0] * case.n
    assert stop(router) == 0


def test_concurrent_runs_do_not_interfere(processes):
    case = converging("lifelike", 4)
    runs = [processes.start("run", *case.args(), "--json") for _ in range(2)]
    assert [run.finish() for run in runs] == [0, 0], [run.err[-10:] for run in runs]
    reports = [run.summary() for run in runs]
    assert reports[0]["run"] != reports[1]["run"]
    endpoints = {run.expect(r"fallin run: run \S+ on (\S+):", anywhere=True).group(1) for run in runs}
    assert len(endpoints) == 2
    for report in reports:  # any cross-talk would break lockstep's equality with `fallin sim`
        assert final_positions(report) == final_positions(case.report)
        assert report["rejected"] == {} and report["late_commands"] == {}
