"""fallin.world.clocks: the lockstep and realtime collection of commands, driven by hand (no zenoh, no world)."""

from __future__ import annotations

import threading
import time

import pytest

from fallin.agents.wire import Command
from fallin.world.clocks import Lockstep, Realtime, make_clock


class Logged:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def __call__(self, kind: str, text: str) -> None:
        self.lines.append((kind, text))


def never() -> bool:
    return False


def test_lockstep_takes_this_ticks_commands_once_and_counts_the_rest_late() -> None:
    clock = Lockstep(Logged(), command_timeout=5.0)
    clock.begin(3, [1, 2])
    clock.sent(1)
    clock.offer(Command(1, 3, linear=0.5), time.perf_counter_ns())
    clock.offer(Command(1, 3, linear=0.9), time.perf_counter_ns())  # a second answer: late
    clock.offer(Command(2, 2, linear=0.9), time.perf_counter_ns())  # the tick before: late
    clock.offer(Command(2, 3, linear=0.1), time.perf_counter_ns())
    started = time.monotonic()
    commands = clock.collect(never, lambda: None)
    assert time.monotonic() - started < 1.0  # everyone answered: no wait for the timeout
    assert commands == {1: Command(1, 3, linear=0.5), 2: Command(2, 3, linear=0.1)}
    rtt, late, missed = clock.counts()
    assert (len(rtt), late, missed) == (1, {"1": 1, "2": 1}, {})  # robot 2's observation was never sent()
    clock.offer(Command(1, 3), time.perf_counter_ns())  # after the collection: late
    assert clock.counts()[1] == {"1": 2, "2": 1}


def test_lockstep_stops_a_silent_robot_for_the_tick_and_a_lost_one_is_not_waited_for() -> None:
    log = Logged()
    clock = Lockstep(log, command_timeout=0.05)
    clock.begin(0, [1, 2])
    clock.offer(Command(1, 0, linear=1.0), time.perf_counter_ns())
    assert clock.collect(never, lambda: None) == {1: Command(1, 0, linear=1.0)}
    assert clock.counts()[2] == {"2": 1} and log.lines[0][0] == "missed"

    clock = Lockstep(Logged(), command_timeout=30.0)
    clock.begin(0, [1, 2])
    clock.offer(Command(1, 0), time.perf_counter_ns())
    threading.Timer(0.05, clock.wake).start()  # robot 2's token goes: the collection applies it and ends
    started = time.monotonic()
    assert clock.collect(never, lambda: clock.forget(2)) == {1: Command(1, 0)}
    assert time.monotonic() - started < 10.0 and clock.counts()[2] == {}


def test_a_stop_ends_a_collection_with_none() -> None:
    stop = threading.Event()
    for clock in (Lockstep(Logged(), command_timeout=30.0), Realtime(Logged(), period=30.0, deadman=1.0)):
        stop.clear()
        clock.begin(0, [1])
        threading.Timer(0.05, lambda c=clock: (stop.set(), c.wake())).start()
        assert clock.collect(stop.is_set, lambda: None) is None


def test_realtime_uses_each_robots_latest_command_until_the_deadman() -> None:
    clock = Realtime(Logged(), period=0.05, deadman=1.0)
    clock.begin(0, [1, 2])
    clock.offer(Command(1, 0, linear=0.1), time.perf_counter_ns())
    clock.offer(Command(1, 1, linear=0.2), time.perf_counter_ns())  # for a tick not yet begun: late
    assert clock.collect(never, lambda: None) == {1: Command(1, 0, linear=0.1)}
    clock.stepped()
    assert clock.counts()[1:] == ({"1": 1}, {"2": 1})
    clock.begin(1, [1, 2])
    assert clock.collect(never, lambda: None) == {1: Command(1, 0, linear=0.1)}  # still the latest
    time.sleep(1.1)  # let the deadman pass: the quantity under test is wall time
    clock.stepped()
    clock.begin(2, [1, 2])
    assert clock.collect(never, lambda: None) == {}
    assert clock.overruns == 1  # 1 s behind a 0.05 s period: it restarts its schedule instead of racing


def test_make_clock_names_the_clocks() -> None:
    kwargs = {"tick": 0.1, "rate": 2.0, "command_timeout": 1.0, "deadman": 1.0, "log": Logged()}
    assert isinstance(make_clock("lockstep", **kwargs), Lockstep)
    realtime = make_clock("realtime", **kwargs)
    assert isinstance(realtime, Realtime) and realtime.period == 0.05
    with pytest.raises(ValueError, match="sundial"):
        make_clock("sundial", **kwargs)
