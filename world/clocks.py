"""How the world server collects the commands of a tick: the two clocks.

* `Lockstep`: the tick waits until every active robot has sent its command for this very tick (or the command
  timeout passes: a robot that is missing stands still for the tick). Deterministic: a distributed run ends on
  the floats of `fallin sim`.
* `Realtime`: tick k is due at k * tick / rate wall-clock seconds after the start (monotonic deadlines); each
  robot's latest command is used, and a robot that has said nothing for `deadman` seconds is stopped.

A clock is fed from zenoh's threads (`offer`, for validated commands) and driven from the server's tick thread:
`begin(tick, active)` before the tick's observations go out, `sent(robot)` as each goes out, `collect(...)` for
the commands, `stepped()` after the world has stepped. It knows nothing of zenoh: its own lock guards its own
state, and `wake()` makes a waiting `collect` look again (a stop, a robot that came or went).
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Iterable

from fallin.agents.wire import Command

MAX_TIMING_SAMPLES = 200_000

Logger = Callable[[str, str], None]
"""log(kind, text): a rate-limited log line."""


class Clock(ABC):
    """Collects the commands of each tick (see the module docstring); counts late commands and missed ticks,
    and the observation-to-command round trips of the commands it takes."""

    name: str
    idle_waits: bool
    """With no robot active: True to wait for one before ticking on (lockstep), False to tick on (realtime)."""

    def __init__(self, log: Logger) -> None:
        self.log = log
        self._cond = threading.Condition()
        self._woken = False
        self._tick = 0
        self._active: list[int] = []  # in id order
        self._sent_ns: dict[int, int] = {}
        self.rtt_us: list[float] = []
        self.late: Counter[int] = Counter()
        self.missed: Counter[int] = Counter()
        self.overruns = 0

    def begin(self, tick: int, active: Iterable[int]) -> None:
        """Tick `tick` starts, driving the robots `active` (in id order)."""
        with self._cond:
            self._tick, self._active = tick, list(active)
            self._opened()

    def sent(self, robot: int) -> None:
        """The observation of this tick went out to `robot` now."""
        self._sent_ns[robot] = time.perf_counter_ns()

    def wake(self) -> None:
        with self._cond:
            self._woken = True
            self._cond.notify_all()

    def forget(self, robot: int) -> None:
        """`robot` was lost: no longer waited for, and its commands so far are void."""
        with self._cond:
            if robot in self._active:
                self._active.remove(robot)
            self._dropped(robot)

    def offer(self, command: Command, arrived_ns: int) -> None:
        """A valid command for a robot of this world, which arrived at perf_counter_ns() `arrived_ns`."""
        with self._cond:
            taken = self._take(command)
            if taken is None:
                self.late[command.robot] += 1
                return
            sent = self._sent_ns.get(command.robot)
            if taken and sent is not None and len(self.rtt_us) < MAX_TIMING_SAMPLES:
                self.rtt_us.append((arrived_ns - sent) / 1e3)

    @abstractmethod
    def stepped(self) -> None:
        """The world has stepped with the commands collected."""

    def counts(self) -> tuple[list[float], dict[str, int], dict[str, int]]:
        """(round trips in us, late commands by robot, missed ticks by robot), the robots as strings."""
        with self._cond:
            late = {str(robot): n for robot, n in sorted(self.late.items())}
            missed = {str(robot): n for robot, n in sorted(self.missed.items())}
            return list(self.rtt_us), late, missed

    def _wait(
        self, done: Callable[[], bool], deadline: float, stopped: Callable[[], bool], between: Callable[[], None]
    ) -> bool:
        """With the lock held: wait until `done()`, a stop, or `deadline` (monotonic), calling `between()` (the
        lock released) whenever woken; False on a stop."""
        while not (done() or stopped()):
            if self._woken:
                self._woken = False
                self._cond.release()
                try:
                    between()
                finally:
                    self._cond.acquire()
                continue
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            self._cond.wait(remaining)
        return not stopped()

    @abstractmethod
    def collect(self, stopped: Callable[[], bool], between: Callable[[], None]) -> dict[int, Command] | None:
        """The commands of the tick begun, by robot id in id order; None on a stop. `between()` is called
        (from this thread, no lock held) whenever `wake()` was called, to apply robots that came or went."""

    @abstractmethod
    def _opened(self) -> None: ...

    @abstractmethod
    def _dropped(self, robot: int) -> None: ...

    @abstractmethod
    def _take(self, command: Command) -> bool | None:
        """Store `command`: None if it is late, else whether it is the first answer to this tick's observation."""


class Lockstep(Clock):
    name = "lockstep"
    idle_waits = True

    def __init__(self, log: Logger, command_timeout: float) -> None:
        super().__init__(log)
        self.command_timeout = command_timeout
        self._collecting: int | None = None  # the tick whose commands are awaited
        self._pending: dict[int, Command] = {}

    def _opened(self) -> None:
        self._collecting, self._pending = self._tick, {}

    def _dropped(self, robot: int) -> None:
        self._pending.pop(robot, None)

    def stepped(self) -> None:
        """Nothing to account: the next tick starts when it begins."""

    def _all_in(self) -> bool:
        return all(robot in self._pending for robot in self._active)

    def _take(self, command: Command) -> bool | None:
        robot = command.robot
        if command.tick != self._collecting or robot not in self._active or robot in self._pending:
            return None
        self._pending[robot] = command
        if self._all_in():
            self._cond.notify_all()
        return True

    def collect(self, stopped: Callable[[], bool], between: Callable[[], None]) -> dict[int, Command] | None:
        deadline = time.monotonic() + self.command_timeout
        with self._cond:
            going = self._wait(self._all_in, deadline, stopped, between)
            self._collecting = None
            if not going:
                return None
            commands = {robot: self._pending[robot] for robot in self._active if robot in self._pending}
            missing = [robot for robot in self._active if robot not in commands]
            for robot in missing:
                self.missed[robot] += 1
        if missing:
            self.log(
                "missed",
                f"tick {self._tick}: no command from robot(s) {', '.join(map(str, missing))} within "
                f"{self.command_timeout:g} s: stopped for this tick",
            )
        return commands


class Realtime(Clock):
    name = "realtime"
    idle_waits = False

    def __init__(self, log: Logger, period: float, deadman: float) -> None:
        super().__init__(log)
        self.period = period
        self.deadman = deadman
        self._start: float | None = None
        self._done = 0  # ticks since `_start`
        self._latest: dict[int, tuple[Command, float]] = {}  # robot -> (command, monotonic arrival)

    def _opened(self) -> None:
        if self._start is None:
            self._start = time.monotonic()

    def _dropped(self, robot: int) -> None:
        self._latest.pop(robot, None)

    def _take(self, command: Command) -> bool | None:
        previous = self._latest.get(command.robot)
        if command.tick > self._tick or (previous is not None and command.tick < previous[0].tick):
            return None
        self._latest[command.robot] = (command, time.monotonic())
        return (previous is None or previous[0].tick != command.tick) and command.tick == self._tick

    def collect(self, stopped: Callable[[], bool], between: Callable[[], None]) -> dict[int, Command] | None:
        with self._cond:
            assert self._start is not None, "collect() before begin()"
            due = self._start + (self._done + 1) * self.period
            if not self._wait(lambda: False, due, stopped, between):
                return None
            now = time.monotonic()
            commands = {}
            for robot in self._active:
                latest = self._latest.get(robot)
                if latest is None or now - latest[1] > self.deadman:
                    self.missed[robot] += 1
                    continue
                commands[robot] = latest[0]
            return commands

    def stepped(self) -> None:
        with self._cond:
            assert self._start is not None, "stepped() before begin()"
            self._done += 1
            if time.monotonic() - (self._start + self._done * self.period) > 10 * self.period:
                self.overruns += 1  # far behind: do not race to catch up
                self._start, self._done = time.monotonic(), 0


CLOCKS = ("lockstep", "realtime")


def make_clock(name: str, *, tick: float, rate: float, command_timeout: float, deadman: float, log: Logger) -> Clock:
    """The clock called `name` (one of CLOCKS) for a world ticking every `tick` simulated seconds."""
    if name == "lockstep":
        return Lockstep(log, command_timeout)
    if name == "realtime":
        return Realtime(log, tick / rate, deadman)
    raise ValueError(f"clock must be one of {CLOCKS}, got {name!r}")
