"""Many robot processes on one machine: `fallin run` of a lifelike lockstep swarm completes with every command on
time, ends on `fallin sim`'s floats, and each robot process stays leaner than a bare zenoh session with numpy.

24 processes in the default suite; 100 and 300 marked slow: `pytest -m slow tests/test_swarm.py` (300 robots take
minutes only to start on 2 cores, so that run is reduced to 20 ticks: enough for every robot to answer every tick
of a lockstep run on time, and to end on `fallin sim`'s floats).
The command timeout is the default one (2 s), so a late command or a missed tick is a real failure of the loop.
"""

from __future__ import annotations

import os

import pytest
from test_distributed import final_positions, processes  # noqa: F401 - processes: a fixture

from fallin.tools.bench.robot_process import Watcher, bare_session
from fallin.tools.experiments.inprocess import simulate
from fallin.world import scenario as scenarios

SEED = 2


@pytest.mark.parametrize(
    ("n", "ticks"),
    [
        (24, 30),
        pytest.param(100, 50, marks=pytest.mark.slow),
        pytest.param(300, 20, marks=pytest.mark.slow),
    ],
    ids=lambda value: str(value),
)
def test_a_swarm_of_robot_processes_keeps_lockstep(processes, n, ticks):  # noqa: F811
    max_time = ticks * scenarios.load("random", robots=n, seed=SEED).profile.world.tick
    scenario = scenarios.load("random", profile="lifelike", robots=n, seed=SEED, max_time=max_time)
    expected = simulate(scenario).to_dict()
    argv = ["run", "--scenario", "random", "--profile", "lifelike", "--robots", str(n), "--seed", str(SEED)]
    start_timeout = 300 if n <= 100 else 900  # about a second of CPU to start each robot process
    argv += ["--max-time", repr(max_time), "--clock", "lockstep", "--start-timeout", str(start_timeout), "--json"]
    run = processes.start(*argv)
    # Not the ready lines after this one: with 100 processes to start, the first robots are ready before it.
    listed = run.expect(
        r"fallin run: run \S+ on (\S+): router pid \d+, world pid \d+, robot pids (.*)$",
        timeout=60 if n <= 100 else 600,
    )
    pids = [int(item.split(":")[1]) for item in listed.group(2).split(", ")]
    assert len(set(pids)) == n
    # The robots yield the CPU to the world (orchestra.ROBOT_NICENESS): 300 starting at once starved its session.
    assert {os.getpriority(os.PRIO_PROCESS, pid) for pid in pids} == {os.getpriority(os.PRIO_PROCESS, 0) + 5}
    watcher = Watcher()  # each robot's peak resident memory, read from /proc while it runs
    watcher.watch(dict.fromkeys(pids, "robot"))
    bare = bare_session(listed.group(1)).rss_kb
    try:
        status = run.finish(timeout=start_timeout + 600)
        # A robot's own failure lines first: with hundreds of robots the last lines are their goodbyes.
        failures = [line for line in run.err if "robot" in line and "finished" not in line][:10]
        assert status in (0, 1), failures + run.err[-20:]
    finally:
        watcher.stop()
    resident = {pid: sample.rss_kb for pid, sample in watcher.peak.items()}
    report = run.summary()
    assert report["ticks"] == expected["ticks"] == ticks
    assert report["late_commands"] == {} and report["missed_ticks"] == {} and report["rejected"] == {}
    assert report["timing"]["obs_to_cmd"]["count"] == n * ticks  # every robot answered every tick
    assert final_positions(report) == final_positions(expected)
    assert len(resident) == n and bare > 0
    assert max(resident.values()) < bare, f"robot VmRSS {sorted(resident.values())} kB, bare session {bare} kB"
    print(
        f"{n} robot processes: {report['timing']['ticks_per_second']:.1f} ticks/s, robot RSS max "
        f"{max(resident.values()) / 1024:.1f} MB, all robots {sum(resident.values()) / 1024**2:.2f} GB "
        f"(bare numpy+zenoh session {bare / 1024:.1f} MB)"
    )
