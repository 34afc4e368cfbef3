"""The world server: the simulated world of one run, serving observations to robot processes over zenoh.

One `WorldServer` owns a `World` and a zenoh session. It declares, under the run's keys (`agents.wire.Keys`):

* the liveliness token `alive_world`, so robots notice when the world goes away;
* the queryable `world_claim`: a `ClaimRequest` gets a `ClaimReply` (an id, the run's seed and the controller
  parameters), or an error reply `<reason>: <detail>` (`agents.claims`: an id the scenario does not have, no
  free id, the run finishing);
* a liveliness subscriber on `alive_robots` (with history): robots come and go;
* a subscriber on `cmd_any`: the robots' commands, each validated (and rejected, counted, logged if bad).

It waits until every robot of the scenario is alive, publishes the event "started", then ticks:

* lockstep: publish every active robot's observation, wait until each of them has answered with a command for
  this tick (or --command-timeout passed: that robot stops for the tick), step the world. Given the same
  scenario and seed, the positions equal those of `fallin sim`, float for float: robots run exactly
  `controller.step` on every observation in order, and JSON carries floats exactly.
* realtime: tick k is due at k * tick / rate wall-clock seconds after the start (monotonic deadlines); each
  robot's latest command is used, and a robot that has said nothing for --deadman seconds is stopped.

A robot whose token disappears is held still where it is (`World.set_active(id, False)`, event "robot_lost");
when a token for its id reappears it is driven again (event "robot_joined"). The run ends on convergence, at the
scenario's max time, or on SIGINT/SIGTERM; the event "finished" carries the summary (`world.monitor.summary`
plus the counts of rejected and late commands, and timing).

The zenoh-free part, the world with its monitor and summary, is `world.loop.TickLoop`, which the in-process
simulator runs too.
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TextIO

import zenoh

from agents.claims import BAD_REQUEST, FINISHING, FULL, UNKNOWN_ROBOT, refusal
from agents.wire import (
    ClaimReply,
    ClaimRequest,
    Command,
    Event,
    Keys,
    WireError,
    WorldState,
    decode,
    encode,
    json_safe,
    params_to_dict,
)
from world.loop import TickLoop
from world.scenario import Scenario

CLOCKS = ("lockstep", "realtime")
CLAIM_HOLD = 5.0
"""Seconds an id handed out by a claim stays reserved for the claimant before its token shows up."""
LEAVE_TIMEOUT = 3.0
"""Seconds the world waits, after "finished", for the robots to leave before it closes its session (so the event
is not lost in a send queue that closes with the session)."""
LOG_INTERVAL = 1.0
"""At most one log line per second per kind of rejected message."""
MAX_TIMING_SAMPLES = 200_000

REJECT_REASONS = ("bad_key", "malformed", "id_mismatch", "unknown_robot", "non_finite")
"""Why a payload on a command key is rejected: the key names no robot id; the payload is not a valid command
(decode raised WireError: garbage, wrong types, NaN, out-of-range values, another message type); the command's
robot differs from the key's; the id is not a robot of this scenario; a non-finite value."""


def percentiles(samples_us: list[float]) -> dict[str, float | int | None]:
    """count / median / p99 (nearest rank) / max of a list of microsecond samples."""
    if not samples_us:
        return {"count": 0, "median_us": None, "p99_us": None, "max_us": None}
    ordered = sorted(samples_us)
    return {
        "count": len(ordered),
        "median_us": statistics.median(ordered),
        "p99_us": ordered[max(math.ceil(0.99 * len(ordered)) - 1, 0)],
        "max_us": ordered[-1],
    }


class _Log:
    """Lines on stderr prefixed "fallin world:", some rate-limited by kind."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self._last: dict[str, float] = {}
        self._lock = threading.Lock()

    def __call__(self, text: str) -> None:
        with self._lock:
            self.stream.write(f"\r\x1b[Kfallin world: {text}\n" if self.stream.isatty() else f"fallin world: {text}\n")
            self.stream.flush()

    def limited(self, kind: str, text: str) -> None:
        now = time.monotonic()
        with self._lock:
            if now - self._last.get(kind, -math.inf) < LOG_INTERVAL:
                return
            self._last[kind] = now
        self(text)


@dataclass(frozen=True)
class ServerOptions:
    clock: str = "lockstep"
    rate: float = 1.0
    start_timeout: float = 30.0
    command_timeout: float = 2.0
    deadman: float = 1.0


def _ids_text(ids) -> str:
    return ", ".join(str(i) for i in sorted(ids))


class WorldServer:
    """The world of run `run`, served on `session` (see the module docstring). `serve()` runs it to the end and
    returns (exit status, summary or None); `stop` (e.g. from `stop_on_signals`) ends it early with status 0."""

    def __init__(
        self,
        scenario: Scenario,
        run: str,
        session: zenoh.Session,
        stop: threading.Event,
        options: ServerOptions = ServerOptions(),
        log: TextIO = sys.stderr,
    ) -> None:
        if options.clock not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, got {options.clock!r}")
        self.scenario = scenario
        self.keys = Keys(run)
        self.session = session
        self.stop = stop
        self.options = options
        self.log = _Log(log)
        self.loop = TickLoop(scenario)
        self.ids = self.loop.world.robot_ids
        self._idset = frozenset(self.ids)
        self._params = params_to_dict(scenario.profile.controller)

        self._cond = threading.Condition()
        # Guarded by _cond:
        self._alive: set[int] = set()
        self._transitions: deque[tuple[int, bool]] = deque()
        self._claimed_at: dict[int, float] = {}
        self._closing = False
        self._collecting: int | None = None  # lockstep: the tick whose commands are awaited
        self._expected: set[int] = set()
        self._pending: dict[int, Command] = {}
        self._latest: dict[int, tuple[Command, float]] = {}  # realtime: robot -> (command, monotonic arrival)
        self._put_ns: dict[int, int] = {}
        self._rtt_us: list[float] = []
        self.rejected: Counter[str] = Counter()
        self.late: Counter[int] = Counter()
        self.missed: Counter[int] = Counter()
        self.lost_events = 0
        self.joined_events = 0
        self.overruns = 0
        self._rtt_samples: list[float] = []
        self._unknown_tokens: set[str] = set()

    # ------------------------------------------------------------------------------------------ zenoh callbacks

    def _on_alive(self, sample: zenoh.Sample) -> None:
        rid = self.keys.robot_of(sample.key_expr)
        with self._cond:
            if self._closing:
                return
            if rid is None or rid not in self._idset:
                key = str(sample.key_expr)
                if key not in self._unknown_tokens:
                    self._unknown_tokens.add(key)
                    self.log(f"ignoring liveliness token {key}: not a robot of this scenario ({_ids_text(self.ids)})")
                return
            alive = sample.kind == zenoh.SampleKind.PUT
            if alive == (rid in self._alive):
                return
            if alive:
                self._alive.add(rid)
                self._claimed_at.pop(rid, None)  # the claim is taken up
            else:
                self._alive.discard(rid)
            self._transitions.append((rid, alive))
            self._cond.notify_all()

    def _on_claim(self, query: zenoh.Query) -> None:
        with query:
            try:
                request = decode(query.payload.to_bytes(), ClaimRequest) if query.payload is not None else None
            except WireError as error:
                query.reply_err(refusal(BAD_REQUEST, f"run {self.keys.run}: bad claim request: {error}"))
                return
            wanted = request.robot if request is not None else None
            now = time.monotonic()
            with self._cond:
                if self._closing:
                    query.reply_err(refusal(FINISHING, f"run {self.keys.run} is finishing"))
                    return
                if wanted is not None:
                    if wanted not in self._idset:
                        query.reply_err(
                            refusal(
                                UNKNOWN_ROBOT,
                                f"run {self.keys.run} has no robot {wanted}; its robots are {_ids_text(self.ids)}",
                            )
                        )
                        return
                    granted = wanted
                else:
                    free = [
                        rid
                        for rid in self.ids
                        if rid not in self._alive and now - self._claimed_at.get(rid, -math.inf) > CLAIM_HOLD
                    ]
                    if not free:
                        query.reply_err(
                            refusal(
                                FULL,
                                f"run {self.keys.run} has no free robot id: robots {_ids_text(self.ids)} are all alive "
                                f"or were claimed in the last {CLAIM_HOLD:g} s",
                            )
                        )
                        return
                    granted = free[0]
                self._claimed_at[granted] = now
            reply = ClaimReply(robot=granted, run=self.keys.run, seed=self.scenario.seed, params=self._params)
            query.reply(self.keys.world_claim, encode(reply))
        self.log(f"robot {granted} claimed" + (" (asked for any id)" if wanted is None else ""))

    def _reject(self, reason: str, key: str, detail: str) -> None:
        with self._cond:
            self.rejected[reason] += 1
            count = self.rejected[reason]
        self.log.limited(reason, f"rejected a command on {key} ({reason}, {count} so far): {detail}")

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        arrived = time.perf_counter_ns()
        if self._closing:
            return
        key = str(sample.key_expr)
        rid = self.keys.robot_of(key)
        if rid is None:
            self._reject("bad_key", key, "the key names no robot id")
            return
        try:
            command = decode(sample.payload.to_bytes(), Command)
        except WireError as error:
            self._reject("malformed", key, str(error))
            return
        if command.robot != rid:
            self._reject("id_mismatch", key, f"the command is for robot {command.robot}, the key for robot {rid}")
            return
        if rid not in self._idset:
            self._reject("unknown_robot", key, f"robot {rid} is not in this scenario ({_ids_text(self.ids)})")
            return
        if not command.is_finite():
            self._reject("non_finite", key, f"non-finite value in {command}")
            return
        with self._cond:
            if self.options.clock == "lockstep":
                if command.tick != self._collecting or rid not in self._expected or rid in self._pending:
                    self.late[rid] += 1
                    return
                self._pending[rid] = command
                sent = self._put_ns.get(rid)
                if sent is not None and len(self._rtt_us) < MAX_TIMING_SAMPLES:
                    self._rtt_us.append((arrived - sent) / 1e3)
                if self._expected <= self._pending.keys():
                    self._cond.notify_all()
            else:
                previous = self._latest.get(rid)
                if command.tick > self.loop.world.tick or (previous is not None and command.tick < previous[0].tick):
                    self.late[rid] += 1
                    return
                if (previous is None or previous[0].tick != command.tick) and command.tick == self.loop.world.tick:
                    sent = self._put_ns.get(rid)
                    if sent is not None and len(self._rtt_us) < MAX_TIMING_SAMPLES:
                        self._rtt_us.append((arrived - sent) / 1e3)
                self._latest[rid] = (command, time.monotonic())

    # ------------------------------------------------------------------------------------------ the run

    def _event(self, kind: str, robot: int | None = None, detail: dict[str, Any] | None = None) -> None:
        world = self.loop.world
        event = Event(kind=kind, tick=world.tick, t=world.t, robot=robot, detail=json_safe(detail or {}))
        self._events.put(encode(event), timestamp=self.session.new_timestamp())

    def _apply_transitions(self) -> None:
        """Make the world's active set follow the robots' tokens, in the order they came and went (called on the
        tick thread only: the World is not thread-safe)."""
        with self._cond:
            pending = list(self._transitions)
            self._transitions.clear()
        world = self.loop.world
        for rid, alive in pending:
            if alive == world.is_active(rid):
                continue
            world.set_active(rid, alive)
            if alive:
                self.joined_events += 1
                self.log(f"robot {rid} joined at t={world.t:.2f} s (tick {world.tick})")
                self._event("robot_joined", rid)
            else:
                with self._cond:  # lockstep: no longer waited for; realtime: its last command is void
                    self._expected.discard(rid)
                    self._pending.pop(rid, None)
                    self._latest.pop(rid, None)
                self.lost_events += 1
                self.log(f"robot {rid} lost at t={world.t:.2f} s (tick {world.tick}): held still where it is")
                self._event("robot_lost", rid)

    def _wait_for_robots(self, deadline: float, what: str) -> bool:
        """Wait until every robot of the scenario is alive; False on stop or when `deadline` passes."""
        shown: set[int] | None = None
        with self._cond:
            while True:
                missing = self._idset - self._alive
                if not missing:
                    self._transitions.clear()  # all alive, as the world's bodies are: nothing to replay
                    return True
                if self.stop.is_set():
                    return False
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    self.log(
                        f"robot{'s' if len(missing) > 1 else ''} {_ids_text(missing)} never came alive "
                        f"(run {self.keys.run}, {what})"
                    )
                    return False
                if missing != shown:  # at most a line a second: 64 robots come one by one
                    shown = set(missing)
                    self.log.limited(
                        "waiting",
                        f"run {self.keys.run}: waiting for robot{'s' if len(missing) > 1 else ''} "
                        f"{_ids_text(missing)} ({remaining:.0f} s left)",
                    )
                self._cond.wait(remaining)

    def _publish_observations(self, robots) -> None:
        observations = self.loop.world.observe()
        payloads = [(rid, encode(observations[rid])) for rid in robots]  # encode first: then the puts go out together
        for rid, payload in payloads:
            self._put_ns[rid] = time.perf_counter_ns()
            self._obs_pub[rid].put(payload, timestamp=self.session.new_timestamp())

    def _publish_state(self, state: WorldState) -> None:
        self._state_pub.put(encode(state), timestamp=self.session.new_timestamp())

    def _tick_lockstep(self) -> bool:
        """One lockstep tick; False when the run must end (stopped, or no robot came back)."""
        world = self.loop.world
        self._apply_transitions()
        active = [rid for rid in self.ids if world.is_active(rid)]
        if not active:
            self.log(f"no robot is alive; waiting up to {self.options.start_timeout:g} s for one to come back")
            with self._cond:
                deadline = time.monotonic() + self.options.start_timeout
                while not self._transitions and not self.stop.is_set() and time.monotonic() < deadline:
                    self._cond.wait(deadline - time.monotonic())
            return bool(self._transitions) and not self.stop.is_set()
        tick = world.tick
        with self._cond:
            self._collecting = tick
            self._expected = set(active)
            self._pending = {}
        self._publish_observations(active)
        deadline = time.monotonic() + self.options.command_timeout
        with self._cond:
            self._wait_locked(lambda: self._expected <= self._pending.keys(), deadline)
            if self.stop.is_set():
                self._collecting = None
                return False
            self._collecting = None
            commands = dict(self._pending)
            missing = self._expected - commands.keys()
            for rid in missing:
                self.missed[rid] += 1
        if missing:
            self.log.limited(
                "missed",
                f"tick {tick}: no command from robot(s) {_ids_text(missing)} within "
                f"{self.options.command_timeout:g} s: stopped for this tick",
            )
        ordered = {rid: commands[rid] for rid in self.ids if rid in commands}
        self._publish_state(self.loop.step(ordered))
        return True

    def _wait_locked(self, done: Callable[[], bool], deadline: float) -> None:
        """With `_cond` held: wait until `done()`, a stop, or `deadline` (monotonic), applying liveliness changes
        as they come (a robot lost now is no longer waited for; one that joins is driven from the next tick)."""
        while not (done() or self.stop.is_set()):
            if self._transitions:
                self._cond.release()
                try:
                    self._apply_transitions()
                finally:
                    self._cond.acquire()
                continue
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return
            self._cond.wait(remaining)

    def _run_realtime(self) -> None:
        world = self.loop.world
        period = self.scenario.profile.world.tick / self.options.rate
        start = time.monotonic()
        done = 0  # ticks since `start`
        while self.loop.running and not self.stop.is_set():
            self._apply_transitions()
            self._publish_observations([rid for rid in self.ids if world.is_active(rid)])
            due = start + (done + 1) * period
            with self._cond:
                self._wait_locked(lambda: False, due)
                if self.stop.is_set():
                    return
                now = time.monotonic()
                commands = {}
                for rid in self.ids:
                    if not world.is_active(rid):
                        continue
                    latest = self._latest.get(rid)
                    if latest is None or now - latest[1] > self.options.deadman:
                        self.missed[rid] += 1
                        continue
                    commands[rid] = latest[0]
            self._publish_state(self.loop.step(commands))
            done += 1
            if time.monotonic() - (start + done * period) > 10 * period:  # far behind: do not race to catch up
                self.overruns += 1
                start, done = time.monotonic(), 0

    def serve(self) -> tuple[int, dict[str, Any] | None]:
        """Run the world to its end: (exit status, summary); status 2 and no summary if the run has a world already."""
        keys, session, options = self.keys, self.session, self.options
        if any(reply.ok is not None for reply in session.liveliness().get(keys.alive_world, timeout=5.0)):
            self.log(f"run {keys.run} already has a world (its token {keys.alive_world} is alive): pick another --run")
            return 2, None
        block = zenoh.CongestionControl.BLOCK
        self._events = session.declare_publisher(keys.world_events, congestion_control=block)
        self._state_pub = session.declare_publisher(keys.world_state, congestion_control=block)
        self._obs_pub = {rid: session.declare_publisher(keys.obs(rid), congestion_control=block) for rid in self.ids}
        notifier = threading.Thread(target=self._notify_on_stop, name="fallin-world-stop", daemon=True)
        notifier.start()
        token = session.liveliness().declare_token(keys.alive_world)
        declared = [
            session.declare_subscriber(keys.cmd_any, zenoh.handlers.Callback(self._on_cmd)),
            session.declare_queryable(keys.world_claim, zenoh.handlers.Callback(self._on_claim)),
            session.liveliness().declare_subscriber(
                keys.alive_robots, zenoh.handlers.Callback(self._on_alive), history=True
            ),
        ]
        report = None
        try:
            self.log(
                f"run {keys.run}: {self.scenario.name} [{self.scenario.profile.name}], {len(self.ids)} robots, "
                f"seed {self.scenario.seed}, clock {options.clock}"
            )
            started = self._wait_for_robots(
                time.monotonic() + options.start_timeout, f"waited {options.start_timeout:g} s"
            )
            if not started and not self.stop.is_set():
                return 1, None
            wall_start = time.monotonic()
            if started:
                self._event("started", detail={"robots": list(self.ids), "clock": options.clock})
                self.log(f"run {keys.run} started: robots {_ids_text(self.ids)} alive")
                if options.clock == "lockstep":
                    while self.loop.running and self._tick_lockstep():
                        pass
                else:
                    self._run_realtime()
            wall = time.monotonic() - wall_start
            stopped = self.stop.is_set()
            if self.loop.converged:
                self._event("converged", detail={"convergence_time": self.loop.monitor.converged_at})
            report = self.loop.report(**self._extra(wall))
            self._event("finished", detail=report)
            status = 0 if stopped else (0 if report["sorted"] and report["converged"] else 1)
            if stopped:
                self.log(f"run {keys.run} interrupted at t={report['sim_time']:.2f} s")
            self._wait_for_leave()
            return status, report
        finally:
            with self._cond:
                self._closing = True
            self.loop.progress.close()
            token.undeclare()
            for entity in declared:
                entity.undeclare()
            for publisher in (self._events, self._state_pub, *self._obs_pub.values()):
                publisher.undeclare()
            self.stop.set()  # ends the notifier
            notifier.join(timeout=5)

    def _notify_on_stop(self) -> None:
        self.stop.wait()
        with self._cond:
            self._cond.notify_all()

    def _wait_for_leave(self) -> None:
        """After "finished": wait (a little) until the robots' tokens are gone, so the event reached them."""
        deadline = time.monotonic() + LEAVE_TIMEOUT
        with self._cond:
            while self._alive and (remaining := deadline - time.monotonic()) > 0:
                self._cond.wait(remaining)

    def _extra(self, wall: float) -> dict[str, Any]:
        with self._cond:
            rtt = list(self._rtt_us)
            rejected = {reason: self.rejected[reason] for reason in REJECT_REASONS if self.rejected[reason]}
            late = {str(rid): n for rid, n in sorted(self.late.items())}
            missed = {str(rid): n for rid, n in sorted(self.missed.items())}
        ticks = self.loop.state.tick
        self._rtt_samples = rtt
        return {
            "run": self.keys.run,
            "clock": self.options.clock,
            "rejected": rejected,
            "rejected_total": sum(rejected.values()),
            "late_commands": late,
            "missed_ticks": missed,
            "robots_lost": self.lost_events,
            "robots_joined": self.joined_events,
            "timing": {
                "wall_time": wall,
                "ticks_per_second": ticks / wall if wall > 0 else None,
                "obs_to_cmd": percentiles(rtt),
                "overruns": self.overruns,
            },
        }

    def stats(self) -> dict[str, Any]:
        """Raw timing samples for --stats (after serve())."""
        return {"obs_to_cmd_us": self._rtt_samples}


def write_stats(path: str, report: dict[str, Any] | None, server: WorldServer) -> None:
    data = {"timing": (report or {}).get("timing"), **server.stats()}
    with open(path, "w", encoding="utf-8") as stream:
        json.dump(json_safe(data), stream)
