"""Which robots of a run are alive, by their liveliness tokens, and which ids claims have handed out.

The world server feeds it from zenoh's threads (`token`, `claim`) and its tick thread takes the changes in the
order they came (`drain`). One Condition guards it all; it knows nothing of zenoh.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable

from fallin.agents.claims import ALIVE, FINISHING, FULL, UNKNOWN_ROBOT

CLAIM_HOLD = 5.0
"""Seconds an id handed out by a claim stays reserved for the claimant before its token shows up."""


def ids_text(ids: Iterable[int]) -> str:
    return ", ".join(str(i) for i in sorted(ids))


class ClaimRefused(Exception):
    """A claim that cannot be granted: `reason` is one of fallin.agents.claims.REFUSALS, the message says why."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class Roster:
    """The robots `ids` of run `run` (see the module docstring)."""

    def __init__(self, ids: tuple[int, ...], run: str) -> None:
        self.ids = ids
        self.run = run
        self._idset = frozenset(ids)
        self._cond = threading.Condition()
        self._alive: set[int] = set()
        self._transitions: deque[tuple[int, bool]] = deque()
        self._claimed_at: dict[int, float] = {}
        self._closing = False

    def __contains__(self, robot: object) -> bool:
        return robot in self._idset

    @property
    def closing(self) -> bool:
        return self._closing

    def close(self) -> None:
        """From now on tokens and claims are ignored (the run is finishing)."""
        with self._cond:
            self._closing = True

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    def alive(self) -> tuple[int, ...]:
        """The robots that hold their tokens now, in id order."""
        with self._cond:
            return tuple(rid for rid in self.ids if rid in self._alive)

    def token(self, robot: int, alive: bool) -> bool:
        """Robot `robot` (one of ids) holds its token or lost it; True if that changed anything."""
        with self._cond:
            if self._closing or alive == (robot in self._alive):
                return False
            if alive:
                self._alive.add(robot)
                self._claimed_at.pop(robot, None)  # the claim is taken up
            else:
                self._alive.discard(robot)
            self._transitions.append((robot, alive))
            self._cond.notify_all()
            return True

    def claim(self, wanted: int | None) -> int:
        """The id granted to a claim for `wanted` (None: any free id); ClaimRefused if there is none."""
        now = time.monotonic()
        with self._cond:
            if self._closing:
                raise ClaimRefused(FINISHING, f"run {self.run} is finishing")
            if wanted is not None and wanted not in self._idset:
                message = f"run {self.run} has no robot {wanted}; its robots are {ids_text(self.ids)}"
                raise ClaimRefused(UNKNOWN_ROBOT, message)
            if wanted in self._alive:  # two processes on one body's key; a lost robot's id is free to take over
                message = (
                    f"robot {wanted} of run {self.run} is alive (its token is held): its id can be taken over "
                    "only once that robot is lost; ask for another id, or for any free one"
                )
                raise ClaimRefused(ALIVE, message)
            if wanted is None:
                free = [
                    rid
                    for rid in self.ids
                    if rid not in self._alive and now - self._claimed_at.get(rid, -math.inf) > CLAIM_HOLD
                ]
                if not free:
                    raise ClaimRefused(
                        FULL,
                        f"run {self.run} has no free robot id: robots {ids_text(self.ids)} are all alive "
                        f"or were claimed in the last {CLAIM_HOLD:g} s",
                    )
                wanted = free[0]
            self._claimed_at[wanted] = now
            return wanted

    def drain(self) -> list[tuple[int, bool]]:
        """The (robot, alive) changes since the last drain, in the order they came."""
        with self._cond:
            pending = list(self._transitions)
            self._transitions.clear()
            return pending

    def wait_all(
        self, deadline: float, stopped: Callable[[], bool], waiting: Callable[[set[int], float], None]
    ) -> set[int]:
        """Wait until every robot is alive, a stop, or `deadline` (monotonic): the robots still missing (empty
        when all came). `waiting(missing, seconds left)` is called whenever the missing set changes."""
        shown: set[int] | None = None
        with self._cond:
            while True:
                missing = set(self._idset - self._alive)
                if not missing:
                    self._transitions.clear()  # all alive, as the world's bodies are: nothing to replay
                    return missing
                remaining = deadline - time.monotonic()
                if stopped() or remaining <= 0:
                    return missing
                if missing != shown:
                    shown = missing
                    waiting(missing, remaining)
                self._cond.wait(remaining)

    def wait_change(self, timeout: float, stopped: Callable[[], bool]) -> bool:
        """Wait up to `timeout` s for a robot to come or go; True if one did (and no stop came)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while not self._transitions and not stopped() and time.monotonic() < deadline:
                self._cond.wait(deadline - time.monotonic())
            return bool(self._transitions) and not stopped()

    def wait_gone(self, timeout: float) -> None:
        """Wait up to `timeout` s until no robot is alive."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._alive and (remaining := deadline - time.monotonic()) > 0:
                self._cond.wait(remaining)
