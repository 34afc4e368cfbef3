"""Outages in a distributed run, with real processes over real sockets: the router killed and restarted on its
port, a robot that dies for good, and a realtime world whose robots are all gone.

A lockstep world is used where the outage must fall mid-run: its ticks wait for the robots, so the run is still
going whatever the machine's speed, and a robot that dies on a given tick (tests/robots/dying_robot.py) dies on
that tick. After a router restart the run is no longer float-identical to `fallin sim` (the robots rejoin on
ticks of their own), but it must still end sorted and converged with every robot alive.
"""

from __future__ import annotations

import signal
import time
from dataclasses import replace

import pytest
import zenoh
from test_distributed import (  # noqa: F401 - processes: a fixture
    REPO_ROOT,
    TIMEOUT,
    converging,
    processes,
    stop,
)
from test_faults import Watcher, port_of, start_realtime_world, start_robots
from zenoh_helpers import client_config

from fallin.agents.wire import Keys

DYING_ROBOT = str(REPO_ROOT / "tests" / "robots" / "dying_robot.py")


@pytest.mark.parametrize("outage", [4.0, 8.0], ids=["4s", "8s"])
def test_robots_and_world_ride_out_a_router_restart(processes, outage):  # noqa: F811
    # After the restart the run is a new one (the robots rejoin where the cut fell, which the machine's speed
    # decides), so it gets time enough to converge from wherever that leaves it, not the 120 s its unbroken
    # run needs: at 120 s a cut at tick 22 left seed 4 unconverged.
    case = replace(converging("lifelike", 4, min_ticks=300), max_time=600.0)
    run = f"outage-{outage:g}"
    router, endpoint = processes.router()
    world = processes.start("world", *case.args(), "--run", run, "--connect", endpoint, "--json")
    robots = start_robots(processes, run, endpoint, case.n)
    with zenoh.open(client_config(port_of(endpoint))) as session:
        watcher = Watcher(session, Keys(run))
        try:
            watcher.event("started")
            cut = watcher.state(after_tick=20)
            router.send_signal(signal.SIGKILL)
        finally:
            watcher.close()  # the test's session would reconnect on a schedule of its own: the world's log tells
    assert router.wait(TIMEOUT) == -signal.SIGKILL
    time.sleep(outage)  # the outage itself, not a wait for anything
    router, _ = processes.router(endpoint)
    back = time.monotonic()
    rejoined = {int(world.expect(r"robot (\d+) joined", timeout=outage + TIMEOUT).group(1)) for _ in range(case.n)}
    assert rejoined == set(robots), world.err[-20:]  # every robot came back, and the world drives it again
    rejoined_after = time.monotonic() - back
    assert world.finish() == 0, world.err[-20:]
    report = world.summary()
    print(
        f"router down {outage:g} s at tick {cut.tick}, all robots back {rejoined_after:.1f} s after its restart: "
        f"{report['ticks']} ticks, lost/joined "
        f"{report['robots_lost']}/{report['robots_joined']}, alive at end {report['robots_alive_at_end']}"
    )
    assert report["sorted"] and report["converged"] and report["all_alive"]
    assert report["robots_alive_at_end"] == list(range(1, case.n + 1))
    assert report["robots_lost"] == report["robots_joined"] >= case.n
    assert [robot.finish(TIMEOUT) for robot in robots.values()] == [0] * case.n
    assert not any("giving up" in line for robot in robots.values() for line in robot.err)
    assert stop(router) == 0


def test_a_run_that_lost_a_robot_for_good_is_no_success(processes):  # noqa: F811
    case = converging("lifelike", 4)
    run, victim = "outage-dead", 4
    die_at = case.report["ticks"] - 5  # in the quiet, sorted stretch just before convergence is declared
    router, endpoint = processes.router()
    world = processes.start("world", *case.args(), "--run", run, "--connect", endpoint, "--json")
    robots = start_robots(processes, run, endpoint, case.n - 1)
    dying = processes.start(
        "--die-at", str(die_at), "--run", run, "--id", str(victim), "--connect", endpoint, script=DYING_ROBOT
    )
    assert dying.finish() == 3, dying.err[-10:]
    assert world.finish() == 1, world.err[-20:]
    report = world.summary()
    assert report["sorted"] and report["converged"]  # its body stands where it is: quiet, and in rank order
    assert not report["all_alive"] and report["robots_alive_at_end"] == [1, 2, 3]
    assert (report["robots_lost"], report["robots_joined"]) == (1, 0)
    assert [robot.finish(TIMEOUT) for robot in robots.values()] == [0] * (case.n - 1)
    assert stop(router) == 0


def test_realtime_world_whose_robots_are_all_gone_ends_after_the_start_timeout(processes):  # noqa: F811
    case = converging("lifelike", 4)
    run, timeout = "outage-empty", 2.0
    router, endpoint = processes.router()
    world = start_realtime_world(processes, case, run, endpoint, rate=4, extra=("--start-timeout", str(timeout)))
    robots = start_robots(processes, run, endpoint, case.n)
    world.expect(r"run \S+ started")
    for robot in robots.values():
        robot.send_signal(signal.SIGKILL)
    for robot in robots.values():
        assert robot.wait(TIMEOUT) == -signal.SIGKILL
    world.expect(r"no robot is alive; ticking on")
    alone = time.monotonic()
    assert world.finish(TIMEOUT) == 1, world.err[-20:]
    assert timeout <= time.monotonic() - alone + 0.5 < timeout + TIMEOUT / 2
    assert any(f"no robot came back within {timeout:g} s" in line for line in world.err), world.err[-10:]
    report = world.summary()
    assert report["robots_alive_at_end"] == [] and not report["all_alive"]
    assert report["robots_lost"] == case.n
    assert stop(router) == 0
