"""The realtime delivery of observations over a Wi-Fi hop: each one late by a lognormal delay, or never.

`plan(errors, seed, tick, robots)` says, for one tick, when each robot's observation goes out (seconds after
the tick's observations are ready) or that it is dropped; its draws are keyed by (seed, robot, tick, purpose)
like every error model's (`fallin.world.field`). `Courier` sends the payloads at those times from one thread of its
own, in the order they fall due, so the server's tick thread never waits for a late one. The lockstep clock
does not use it: it waits for every robot's command, so a dropped observation would only stall the tick.
"""

from __future__ import annotations

import heapq
import itertools
import math
import threading
import time
from collections import Counter
from collections.abc import Callable

import numpy as np

from fallin.world.errors import ErrorParams
from fallin.world.field import OBS_DELAY, OBS_DROP
from fallin.world.keyed_noise import keyed, keyed_normal

MAX_LATE = 2.0
"""The longest delay (s) an observation is held; the lognormal's far tail is cut there."""


def delays(errors: ErrorParams) -> bool:
    """Whether `errors` delays or drops any observation."""
    return bool(errors.obs_latency or errors.obs_drop)


def plan(errors: ErrorParams, seed: int, tick: int, robots: list[int]) -> list[float | None]:
    """For each of `robots` (ids): the delay (s) of its observation of `tick`, or None when it is dropped."""
    ids = np.asarray(robots, dtype=np.int64)
    late = np.zeros(len(robots))
    if errors.obs_latency:
        spread = keyed_normal(seed, tick, ids, OBS_DELAY) * errors.obs_jitter
        late = np.minimum(errors.obs_latency * np.exp(spread), MAX_LATE)
    lost = keyed(seed, tick, ids, OBS_DROP) < errors.obs_drop if errors.obs_drop else np.zeros(len(robots), bool)
    return [None if gone else delay for gone, delay in zip(lost.tolist(), late.tolist(), strict=True)]


class Courier:
    """Calls `send(robot, payload)` for each payload at its due time (monotonic), from its own thread."""

    def __init__(self, send: Callable[[int, bytes], None]) -> None:
        self._send = send
        self._due: list[tuple[float, int, int, bytes]] = []
        self._order = itertools.count()  # ties go out in the order they were given
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="fallin-world-courier", daemon=True)
        self._thread.start()

    def post(self, robot: int, payload: bytes, delay: float) -> None:
        with self._cond:
            heapq.heappush(self._due, (time.monotonic() + delay, next(self._order), robot, payload))
            self._cond.notify()

    def close(self) -> None:
        """Stop: what has not fallen due is not sent (the run is over)."""
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout=5)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._closed:
                    wait = self._due[0][0] - time.monotonic() if self._due else math.inf
                    if wait <= 0:
                        break
                    self._cond.wait(None if wait == math.inf else wait)
                if self._closed:
                    return
                _, _, robot, payload = heapq.heappop(self._due)
            self._send(robot, payload)


class Outbox:
    """Where the server's observations go: straight to `put(robot, payload)`, or, with the realtime clock and
    `errors` that delay or drop them, through a `Courier` (started at the first send) at the times `plan` says,
    counting the dropped ones by robot."""

    def __init__(self, put: Callable[[int, bytes], None], errors: ErrorParams, seed: int, clock: str) -> None:
        self._put, self._errors, self._seed = put, errors, seed
        self._delayed = clock == "realtime" and delays(errors)
        self.dropped: Counter[int] = Counter()
        self._courier: Courier | None = None

    def send(self, tick: int, payloads: list[tuple[int, bytes]]) -> None:
        """The observations of `tick`, as (robot, payload) pairs."""
        if not self._delayed:
            for robot, payload in payloads:
                self._put(robot, payload)
            return
        if self._courier is None:
            self._courier = Courier(self._put)
        late = plan(self._errors, self._seed, tick, [robot for robot, _ in payloads])
        for (robot, payload), delay in zip(payloads, late, strict=True):
            if delay is None:
                self.dropped[robot] += 1
            else:
                self._courier.post(robot, payload, delay)

    def close(self) -> None:
        if self._courier is not None:
            self._courier.close()
