"""Faults in a distributed run, with real processes over real sockets: a robot killed mid-run and replaced, robots
that never come, thousands of malformed commands, and SIGINT/SIGTERM to `fallin run`.

The test's own zenoh session (a client of the run's router, on 127.0.0.1) watches the run's events and ground
truth. Waits are on lines and events with timeouts, never sleeps; the `processes` fixture (test_distributed.py)
fails a test that leaves any process behind.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import time

import pytest
import zenoh
from test_distributed import (  # noqa: F401 - processes: a fixture
    TIMEOUT,
    converging,
    processes,
    robot_pids,
    stop,
    wait_gone,
)
from zenoh_helpers import client_config

from fallin.agents.wire import WIRE_VERSION, Command, Event, Keys, Status, WireError, WorldState, decode, encode
from fallin.world import scenario as scenarios

DETECTION_LIMIT = 1.0  # s, from SIGKILL to the world's robot_lost event


def port_of(endpoint: str) -> int:
    return int(endpoint.rsplit(":", 1)[1])


class Watcher:
    """The run's events and world states, as they arrive in the test's session, with their arrival times."""

    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self.events: queue.Queue[tuple[float, Event]] = queue.Queue()
        self.states: queue.Queue[WorldState] = queue.Queue()
        self._subscribers = [
            session.declare_subscriber(keys.world_events, self._on_event),
            session.declare_subscriber(keys.world_state, self._on_state),
        ]

    def _on_event(self, sample: zenoh.Sample) -> None:
        with contextlib.suppress(WireError):  # junk on the events key (tests/test_fuzz.py) is no event
            self.events.put((time.monotonic(), decode(sample.payload.to_bytes(), Event)))

    def _on_state(self, sample: zenoh.Sample) -> None:
        self.states.put(decode(sample.payload.to_bytes(), WorldState))

    def event(self, kind: str, timeout: float = TIMEOUT) -> tuple[float, Event]:
        """The next event of `kind` (others are skipped) and when it arrived."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                arrived, event = self.events.get(timeout=max(deadline - time.monotonic(), 0.0))
            except queue.Empty:
                raise AssertionError(f"no {kind!r} event within {timeout} s") from None
            if event.kind == kind:
                return arrived, event

    def state(self, after_tick: int, timeout: float = TIMEOUT) -> WorldState:
        """The first world state later than `after_tick`."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                state = self.states.get(timeout=max(deadline - time.monotonic(), 0.0))
            except queue.Empty:
                raise AssertionError(f"no world state after tick {after_tick} within {timeout} s") from None
            if state.tick > after_tick:
                return state

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()


def start_robots(started, run: str, endpoint: str, n: int) -> dict:
    """`fallin robot` processes for ids 1..n, by id."""
    return {
        rid: started.start("robot", "--run", run, "--id", str(rid), "--connect", endpoint) for rid in range(1, n + 1)
    }


def start_realtime_world(started, case, run: str, endpoint: str, rate: float, extra: tuple[str, ...] = ()):
    """`fallin world` of `case` on the wall clock at `rate`, with room (600 s) for a fault to be injected."""
    return started.start(
        "world", *case.args(), "--max-time", "600", "--run", run, "--clock", "realtime", "--rate", str(rate),
        *extra, "--connect", endpoint, "--json",
    )  # fmt: skip


def test_killed_robot_is_held_still_and_a_new_process_takes_its_body_over(processes):  # noqa: F811
    case = converging("lifelike", 4)
    run, victim = "faults-kill", 2
    keys = Keys(run)
    router, endpoint = processes.router()
    with zenoh.open(client_config(port_of(endpoint))) as session:
        watcher = Watcher(session, keys)
        try:
            world = start_realtime_world(processes, case, run, endpoint, rate=4)
            robots = start_robots(processes, run, endpoint, case.n)
            watcher.event("started")
            running = watcher.state(after_tick=20)  # past the dispersal: mid-run
            killed_at = time.monotonic()
            os.kill(robots[victim].pid, signal.SIGKILL)
            lost_at, lost = watcher.event("robot_lost")
            detection = lost_at - killed_at
            print(f"robot_lost {detection * 1e3:.1f} ms after SIGKILL (tick {lost.tick})")
            assert lost.robot == victim and detection < DETECTION_LIMIT
            assert robots[victim].wait(TIMEOUT) == -signal.SIGKILL
            assert running.tick <= lost.tick

            # Its body stands still, where it is, while no process drives it.
            held = [watcher.state(after_tick=lost.tick)]
            held += [watcher.state(after_tick=held[-1].tick) for _ in range(10)]
            bodies = [next(r for r in state.robots if r.id == victim) for state in held]
            assert all(not b.active and (b.vx, b.vy, b.omega) == (0.0, 0.0, 0.0) for b in bodies), bodies
            assert len({(b.x, b.y, b.heading) for b in bodies}) == 1

            # A replica without --id claims the free id and takes the body over.
            replacement = processes.start("robot", "--run", run, "--connect", endpoint)
            assert int(replacement.expect(r"^robot (\d+) ready").group(1)) == victim
            _, joined = watcher.event("robot_joined")
            assert joined.robot == victim and joined.tick > lost.tick
            _, finished = watcher.event("finished", timeout=150)
        finally:
            watcher.close()
    assert world.finish() == 0, world.err[-20:]
    report = world.summary()
    assert finished.detail["ticks"] == report["ticks"]
    assert report["sorted"] and report["converged"]
    assert (report["robots_lost"], report["robots_joined"]) == (1, 1)
    assert replacement.finish(TIMEOUT) == 0
    assert all(robot.finish(TIMEOUT) == 0 for rid, robot in robots.items() if rid != victim)
    assert stop(router) == 0


def test_silent_robot_is_stopped_by_the_deadman_until_it_speaks_again(processes):  # noqa: F811
    case = converging("lifelike", 4)
    run, quiet, deadman = "faults-deadman", 3, 0.5
    keys = Keys(run)
    router, endpoint = processes.router()
    with zenoh.open(client_config(port_of(endpoint))) as session:
        watcher = Watcher(session, keys)
        try:
            world = start_realtime_world(processes, case, run, endpoint, rate=1, extra=("--deadman", str(deadman)))
            robots = start_robots(processes, run, endpoint, case.n)
            watcher.event("started")
            state = watcher.state(after_tick=3)
            while next(r for r in state.robots if r.id == quiet).speed < 0.01:  # wait until it is driving
                state = watcher.state(after_tick=state.tick)
            os.kill(robots[quiet].pid, signal.SIGSTOP)  # alive (its session's lease is 10 s), but silent
            silenced_at, silenced_tick = time.monotonic(), state.tick
            try:
                while True:
                    state = watcher.state(after_tick=state.tick)
                    body = next(r for r in state.robots if r.id == quiet)
                    if body.speed == 0.0:
                        break
                held_after = time.monotonic() - silenced_at
                assert body.active  # stopped, not lost
                assert held_after < deadman + 1.0, held_after
                held_tick = state.tick
                for _ in range(5):
                    state = watcher.state(after_tick=state.tick)
                    assert next(r for r in state.robots if r.id == quiet).speed == 0.0
            finally:
                os.kill(robots[quiet].pid, signal.SIGCONT)
            resumed_tick = state.tick
            state = watcher.state(after_tick=resumed_tick + 20)
        finally:
            watcher.close()
        assert stop(world) == 0
    report = world.summary()
    missed = report["missed_ticks"].get(str(quiet), 0)
    print(f"deadman stopped robot {quiet} {held_after * 1e3:.0f} ms after it fell silent; missed {missed} ticks")
    assert held_tick - silenced_tick <= missed <= resumed_tick - silenced_tick + 3  # not after it spoke again
    assert (report["robots_lost"], report["robots_joined"]) == (0, 0)
    assert report["ticks"] >= resumed_tick + 20
    assert [robot.finish(TIMEOUT) for robot in robots.values()] == [0] * case.n
    assert stop(router) == 0


def test_second_world_for_a_run_refuses_to_start(processes):  # noqa: F811
    router, endpoint = processes.router()
    first = processes.start("world", "--scenario", "paper-a", "--run", "twice", "--connect", endpoint)
    first.expect(r"waiting for robots")
    second = processes.start("world", "--scenario", "paper-a", "--run", "twice", "--connect", endpoint)
    assert second.finish(TIMEOUT) == 2
    assert any("run twice already has a world" in line for line in second.err), second.err
    assert stop(first) == 0
    assert stop(router) == 0


def test_world_whose_robots_never_come_names_them_and_exits_1(processes):  # noqa: F811
    router, endpoint = processes.router()
    world = processes.start(
        "world",
        "--scenario",
        "random",
        "--robots",
        "3",
        "--run",
        "lonely",
        "--start-timeout",
        "2",
        "--connect",
        endpoint,
    )
    world.expect(r"waiting for robots 1, 2, 3")
    robot = processes.start("robot", "--run", "lonely", "--id", "2", "--connect", endpoint)
    robot.expect(r"^robot 2 ready")
    started = time.monotonic()
    assert world.finish(TIMEOUT) == 1
    assert time.monotonic() - started < 2 + TIMEOUT / 2
    assert any("robots 1, 3 never came alive" in line for line in world.err), world.err
    assert world.out == []  # no summary: the run never started
    assert robot.finish(TIMEOUT) == 1  # its world went away
    assert any("is gone" in line for line in robot.err), robot.err
    stray = processes.start("robot", "--run", "nobody-here", "--claim-timeout", "1", "--connect", endpoint)
    assert stray.finish(TIMEOUT) == 1
    assert any("no world of run 'nobody-here' answered" in line for line in stray.err), stray.err
    assert stop(router) == 0


def _bad_commands(keys: Keys, ids: range) -> list[tuple[str, bytes, str]]:
    """(key, payload, reason the world must give) for one round of malformed commands."""
    good = json.loads(encode(Command(robot=1, tick=0)))
    nan = json.dumps(good).replace('"linear": 0.0', '"linear": NaN').encode()
    assert b"NaN" in nan

    def variant(**changes) -> bytes:
        return json.dumps({**good, **changes}).encode()

    bad: list[tuple[str, bytes, str]] = []
    for rid in ids:
        key = keys.cmd(rid)
        bad += [
            (key, bytes(range(256)), "malformed"),  # garbage, not UTF-8
            (key, b"", "malformed"),
            (key, b"{not json", "malformed"),
            (key, b"[1, 2, 3]", "malformed"),
            (key, variant(robot=str(rid)), "malformed"),  # wrong type
            (key, variant(robot=rid, tick="0"), "malformed"),
            (key, variant(robot=rid, linear=[1.0]), "malformed"),
            (key, variant(robot=rid, v=WIRE_VERSION + 1), "malformed"),  # a version this side does not speak
            (key, variant(robot=rid, extra=1), "malformed"),
            (key, nan.replace(b'"robot": 1', f'"robot": {rid}'.encode()), "malformed"),  # NaN
            (key, variant(robot=rid, linear=1e300), "malformed"),  # huge
            (key, variant(robot=rid, angular=-1e999), "malformed"),  # overflows to -inf
            (key, variant(robot=rid, tick=2**70), "malformed"),
            (key, encode(Status(robot=rid, tick=0, role="first", state="flow")), "malformed"),  # another type
            (key, encode(Command(robot=rid % len(ids) + 1, tick=0)), "id_mismatch"),  # wrong id in the key
        ]
    bad += [
        (keys.cmd(99), encode(Command(robot=99, tick=0)), "unknown_robot"),
        (keys.cmd(1024), encode(Command(robot=1024, tick=0)), "unknown_robot"),
        (keys.cmd(99), b"\xff\xfe", "malformed"),
        (f"{keys.prefix}/robot/abc/cmd", encode(Command(robot=1, tick=0)), "bad_key"),
        (f"{keys.prefix}/robot/0/cmd", encode(Command(robot=1, tick=0)), "bad_key"),
        (f"{keys.prefix}/robot/01/cmd", encode(Command(robot=1, tick=0)), "bad_key"),
        (f"{keys.prefix}/robot/5000/cmd", b"junk", "bad_key"),
    ]
    return bad


def _send(session: zenoh.Session, messages: list[tuple[str, bytes, str]]) -> None:
    """Put every message, on publishers that a subscriber is known to match (so nothing is dropped for want of
    one), with congestion control BLOCK (so nothing is dropped on a full queue)."""
    publishers = {}
    for key, _, _ in messages:
        if key not in publishers:
            publishers[key] = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
    for key, publisher in publishers.items():
        deadline = time.monotonic() + TIMEOUT
        while not publisher.matching_status.matching:  # declared a moment ago: the router's answer is on its way
            assert time.monotonic() < deadline, f"no subscriber ever matched {key}"
            matched = queue.Queue()
            listener = publisher.declare_matching_listener(lambda status, q=matched: q.put(status.matching))
            if not publisher.matching_status.matching:
                with contextlib.suppress(queue.Empty):
                    matched.get(timeout=max(deadline - time.monotonic(), 0.0))
            listener.undeclare()
    for key, payload, _ in messages:
        publishers[key].put(payload)
    for publisher in publishers.values():
        publisher.undeclare()


def test_thousands_of_malformed_commands_are_rejected_counted_and_the_run_still_sorts(processes):  # noqa: F811
    case = converging("lifelike", 4, min_ticks=300)
    run = "faults-garbage"
    keys = Keys(run)
    one_round = _bad_commands(keys, range(1, case.n + 1))
    rounds = -(-5000 // len(one_round))
    messages = one_round * rounds
    expected: dict[str, int] = {}
    for _, _, reason in messages:
        expected[reason] = expected.get(reason, 0) + 1
    half = len(messages) // 2
    router, endpoint = processes.router()
    with zenoh.open(client_config(port_of(endpoint))) as session:
        watcher = Watcher(session, keys)
        try:
            world = processes.start("world", *case.args(), "--run", run, "--connect", endpoint, "--json")
            world.expect(r"waiting for robots")
            _send(session, messages[:half])  # while the world waits for its robots
            robots = [
                processes.start("robot", "--run", run, "--id", str(rid), "--connect", endpoint)
                for rid in range(1, case.n + 1)
            ]
            watcher.event("started")
            sent_at = time.monotonic()
            _send(session, messages[half:])  # while it runs
            sending = time.monotonic() - sent_at
            # A few garbage observations for a robot too: counted and logged, never a crash.
            _send(
                session, [(keys.obs(1), payload, "") for payload in (b"junk", b"{}", encode(Command(robot=1, tick=0)))]
            )
            _, finished = watcher.event("finished", timeout=120)
        finally:
            watcher.close()
    assert world.finish() == 0, world.err[-20:]
    report = world.summary()
    print(
        f"{len(messages)} malformed commands, {len(messages) - half} sent in {sending * 1e3:.0f} ms during a run "
        f"of {report['timing']['wall_time']:.1f} s: rejected {report['rejected']}"
    )
    assert report["rejected"] == expected
    assert report["rejected_total"] == len(messages) >= 5000
    assert report["sorted"] and report["converged"]
    assert report["late_commands"] == {} and report["missed_ticks"] == {}
    assert finished.detail["rejected"] == expected
    logged = [line for line in world.err if "rejected a command" in line]
    assert 1 <= len(logged) <= len(expected) * (report["timing"]["wall_time"] + 5), len(logged)  # rate-limited
    assert [robot.finish(TIMEOUT) for robot in robots] == [0] * case.n
    assert any("ignored a bad observation" in line for line in robots[0].err), robots[0].err
    assert stop(router) == 0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_to_fallin_run_ends_every_process_with_0(processes, sig):  # noqa: F811
    run = processes.start(
        "run",
        "--scenario",
        "random",
        "--robots",
        "4",
        "--seed",
        "2",
        "--clock",
        "realtime",
        "--rate",
        "1",
        "--max-time",
        "900",
        "--json",
    )
    pids, world_pid = robot_pids(run, 4)
    listed = [world_pid, *pids.values()]
    run.expect(r"fallin world: run \S+ started", anywhere=True)
    run.signal(sig)
    assert run.finish(TIMEOUT) == 0, run.err[-20:]
    report = run.summary()  # the summary so far: the ticks that ran before the signal, and their time
    tick = scenarios.load("random", robots=4, seed=2).profile.world.tick
    assert isinstance(report["ticks"], int) and report["sim_time"] == pytest.approx(report["ticks"] * tick)
    assert not report["converged"]
    assert any("interrupted" in line for line in run.err), run.err[-10:]
    for pid in listed:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_sigkilled_fallin_run_takes_its_processes_along(processes):  # noqa: F811
    run = processes.start("run", "--scenario", "random", "--robots", "3", "--clock", "realtime", "--rate", "1")
    pids, world_pid = robot_pids(run, 3)
    router_pid = int(run.expect(r"router pid (\d+)", anywhere=True).group(1))
    run.expect(r"fallin world: run \S+ started", anywhere=True)
    os.kill(run.pid, signal.SIGKILL)  # no clean-up of its own: its children get SIGTERM from the kernel
    assert run.finish(TIMEOUT) == -signal.SIGKILL
    assert wait_gone([router_pid, world_pid, *pids.values()], timeout=TIMEOUT)


def test_claim_for_a_live_robots_id_is_refused_and_a_lost_ones_is_granted(processes):  # noqa: F811
    case = converging("lifelike", 4)
    run, twin = "faults-twin", 2
    keys = Keys(run)
    router, endpoint = processes.router()
    with zenoh.open(client_config(port_of(endpoint))) as session:
        watcher = Watcher(session, keys)
        try:
            world = start_realtime_world(processes, case, run, endpoint, rate=4)
            robots = start_robots(processes, run, endpoint, case.n)
            watcher.event("started")
            duplicate = processes.start("robot", "--run", run, "--id", str(twin), "--connect", endpoint)
            assert duplicate.finish(TIMEOUT) == 1
            assert any(f"robot {twin} of run {run} is alive" in line for line in duplicate.err), duplicate.err
            os.kill(robots[twin].pid, signal.SIGKILL)
            _, lost = watcher.event("robot_lost")
            assert lost.robot == twin
            heir = processes.start("robot", "--run", run, "--id", str(twin), "--connect", endpoint)
            heir.expect(rf"^robot {twin} ready")
            _, joined = watcher.event("robot_joined")
            assert joined.robot == twin and joined.tick >= lost.tick
        finally:
            watcher.close()
        assert stop(world) == 0
    report = world.summary()
    assert (report["robots_lost"], report["robots_joined"]) == (1, 1)  # the refused twin never joined
    assert heir.finish(TIMEOUT) == 0
    assert all(robot.finish(TIMEOUT) == 0 for rid, robot in robots.items() if rid != twin)
    assert stop(router) == 0
