"""The world server: the simulated world of one run, serving observations to robot processes over zenoh.

One `WorldServer` owns a `World` and a zenoh session. It declares, under the run's keys (`fallin.agents.wire.Keys`):

* the liveliness token `alive_world`, so robots notice when the world goes away;
* the queryable `world_claim`: a `ClaimRequest` gets a `ClaimReply` (an id, the run's seed and the controller
  parameters), or an error reply `<reason>: <detail>` (`fallin.agents.claims`: an id the scenario does not have, the id
  of a robot that is alive, no free id, the run finishing);
* a liveliness subscriber on `alive_robots` (with history): robots come and go;
* a subscriber on `cmd_any`: the robots' commands, each validated (and rejected, counted, logged if bad) on
  zenoh's receiving thread itself (`indirect=False`), which wakes the tick thread once, when the last command of
  a lockstep tick is in. The publishers are not `express`: an express put writes to the socket on the calling
  thread (~80 us each here), a plain one queues for zenoh's sender thread, which batches a tick's observations.

It waits until every robot of the scenario is alive, publishes the event "started", then ticks: publish every
active robot's observation, collect the commands by the run's clock (`fallin.world.clocks`: lockstep or realtime), step
the world, publish the new state (realtime: the profile's late and lost observations, `fallin.world.delivery`). With the
lockstep clock, given the same scenario and seed, the positions equal those of `fallin sim`, float for float: robots
run exactly `controller.step` on every observation in order, and JSON carries floats exactly.

A robot whose token disappears is held still where it is (`World.set_active(id, False)`, event "robot_lost");
when a token for its id reappears it is driven again (event "robot_joined"). The run ends on convergence, at the
scenario's max time, on SIGINT/SIGTERM, or when no robot has been alive for --start-timeout; the event "finished"
carries the summary (`fallin.world.monitor.RunSummary` with its `ServedRun`: the counts of rejected and late commands,
the robots alive at the end, and timing).

The zenoh-free part, the world with its monitor and summary, is `fallin.world.loop.TickLoop`, which the in-process
simulator runs too.
"""

from __future__ import annotations

import contextlib
import json
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

import zenoh

from fallin.agents.claims import BAD_REQUEST, refusal
from fallin.agents.wire import (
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
from fallin.world import delivery
from fallin.world.clocks import CLOCKS, make_clock
from fallin.world.log import Log, Stream
from fallin.world.loop import TickHook, TickLoop
from fallin.world.monitor import Percentiles, RunSummary, ServedRun, Timing, exit_status
from fallin.world.roster import ClaimRefused, Roster, ids_text
from fallin.world.scenario import Scenario, drawing
from fallin.world.tokens import token_appears

__all__ = ["CLOCKS", "ServerOptions", "WorldServer", "write_stats"]
LEAVE_TIMEOUT = 3.0
"""Seconds the world waits, after "finished", for the robots to leave before it closes its session (so the event
is not lost in a send queue that closes with the session)."""
REJECT_REASONS = ("bad_key", "malformed", "id_mismatch", "unknown_robot", "non_finite")
"""Why a payload on a command key is rejected: the key names no robot id; the payload is not a valid command
(decode raised WireError: garbage, wrong types, NaN, out-of-range values, another message type); the command's
robot differs from the key's; the id is not a robot of this scenario; a non-finite value."""


@dataclass(frozen=True)
class ServerOptions:
    clock: str = "lockstep"
    rate: float = 1.0
    start_timeout: float = 30.0
    command_timeout: float = 2.0
    deadman: float = 1.0
    wait_recorder: bool = False
    """Start only once a recorder of the run is subscribed (its token), so that the recording holds the run."""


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
        log: Stream = sys.stderr,
        hooks: tuple[TickHook, ...] = (),
    ) -> None:
        self.scenario = scenario
        self.keys = Keys(run)
        self.session = session
        self.stop = stop
        self.options = options
        self.log = Log("fallin world", log)
        self.loop = TickLoop(scenario, hooks)
        self.ids = self.loop.world.robot_ids
        self._params = params_to_dict(scenario.profile.controller)
        self.clock = make_clock(
            options.clock,
            tick=scenario.profile.world.tick,
            rate=options.rate,
            command_timeout=options.command_timeout,
            deadman=options.deadman,
            log=self.log.limited,
        )

        self.roster = Roster(self.ids, run)  # and the clock: each guards its own state
        self._lock = threading.Lock()  # guards:
        self.rejected: Counter[str] = Counter()
        self._unknown_tokens: set[str] = set()
        # The tick thread's own:
        self.lost_events = 0
        self.joined_events = 0
        self._rtt_samples: list[float] = []
        self._alone_since: float | None = None  # since when no robot is alive (a realtime clock ticks on)
        self._outbox = delivery.Outbox(self._put_obs, scenario.profile.errors, scenario.seed, options.clock)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        rid = self.keys.robot_of(sample.key_expr)
        if rid is None or rid not in self.roster:
            key = str(sample.key_expr)
            with self._lock:
                new = key not in self._unknown_tokens
                self._unknown_tokens.add(key)
            if new:
                self.log(f"ignoring liveliness token {key}: not a robot of this scenario ({ids_text(self.ids)})")
            return
        if self.roster.token(rid, sample.kind == zenoh.SampleKind.PUT):
            self.clock.wake()  # a tick waiting for commands applies it now

    def _on_claim(self, query: zenoh.Query) -> None:
        with query:
            try:
                request = decode(query.payload.to_bytes(), ClaimRequest) if query.payload is not None else None
            except WireError as error:
                query.reply_err(refusal(BAD_REQUEST, f"run {self.keys.run}: bad claim request: {error}"))
                return
            wanted = request.robot if request is not None else None
            try:
                granted = self.roster.claim(wanted)
            except ClaimRefused as refused:
                query.reply_err(refusal(refused.reason, str(refused)))
                return
            reply = ClaimReply(robot=granted, run=self.keys.run, seed=self.scenario.seed, params=self._params)
            query.reply(self.keys.world_claim, encode(reply))
        self.log(f"robot {granted} claimed" + (" (asked for any id)" if wanted is None else ""))

    def _reject(self, reason: str, key: str, detail: str) -> None:
        with self._lock:
            self.rejected[reason] += 1
            count = self.rejected[reason]
        self.log.limited(reason, f"rejected a command on {key} ({reason}, {count} so far): {detail}")

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        arrived = time.perf_counter_ns()
        if self.roster.closing:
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
        if rid not in self.roster:
            self._reject("unknown_robot", key, f"robot {rid} is not in this scenario ({ids_text(self.ids)})")
            return
        if not command.is_finite():
            self._reject("non_finite", key, f"non-finite value in {command}")
            return
        self.clock.offer(command, arrived)

    def _event(self, kind: str, robot: int | None = None, detail: dict[str, Any] | None = None) -> None:
        world = self.loop.world
        event = Event(kind=kind, tick=world.tick, t=world.t, robot=robot, detail=json_safe(detail or {}))
        self._events.put(encode(event), timestamp=self.session.new_timestamp())

    def _apply_transitions(self) -> None:
        """Make the world's active set follow the robots' tokens, in the order they came and went (called on the
        tick thread only: the World is not thread-safe)."""
        world = self.loop.world
        for rid, alive in self.roster.drain():
            if alive == world.is_active(rid):
                continue
            world.set_active(rid, alive)
            if alive:
                self.joined_events += 1
                self.log(f"robot {rid} joined at t={world.t:.2f} s (tick {world.tick})")
                self._event("robot_joined", rid)
            else:
                self.clock.forget(rid)
                self.lost_events += 1
                self.log(f"robot {rid} lost at t={world.t:.2f} s (tick {world.tick}): held still where it is")
                self._event("robot_lost", rid)

    def _wait_for_recorder(self) -> bool:
        """Wait until a recorder's token is alive; False on stop or after --start-timeout."""
        timeout, run = self.options.start_timeout, self.keys.run
        self.log(f"run {run}: waiting for a recorder (up to {timeout:g} s)")
        seen = token_appears(self.session, self.keys.alive_recorder, time.monotonic() + timeout, self.stop.is_set)
        if not seen and not self.stop.is_set():
            self.log(f"no recorder of run {run} came alive (waited {timeout:g} s)")
        return seen

    def _wait_for_robots(self) -> bool:
        """Wait until every robot of the scenario is alive; False on stop or after --start-timeout."""
        timeout = self.options.start_timeout

        def waiting(missing: set[int], remaining: float) -> None:  # at most a line a second: 64 robots come one by one
            plural = "s" if len(missing) > 1 else ""
            text = f"run {self.keys.run}: waiting for robot{plural} {ids_text(missing)} ({remaining:.0f} s left)"
            self.log.limited("waiting", text)

        missing = self.roster.wait_all(time.monotonic() + timeout, self.stop.is_set, waiting)
        if missing and not self.stop.is_set():
            plural = "s" if len(missing) > 1 else ""
            self.log(f"robot{plural} {ids_text(missing)} never came alive (run {self.keys.run}, waited {timeout:g} s)")
        return not missing

    def _publish_observations(self, robots: list[int]) -> None:
        observations = self.loop.world.observe()
        payloads = [(rid, encode(observations[rid])) for rid in robots]  # encode first: then the puts go out together
        self._outbox.send(self.loop.world.tick, payloads)

    def _put_obs(self, robot: int, payload: bytes) -> None:
        self.clock.sent(robot)
        self._obs_pub[robot].put(payload, timestamp=self.session.new_timestamp())

    def _publish_state(self, state: WorldState) -> None:
        self._state_pub.put(encode(state), timestamp=self.session.new_timestamp())

    def _run(self) -> None:
        """Tick until the run ends: converged, max time, stopped, or no robot came back within --start-timeout."""
        world, clock = self.loop.world, self.clock
        while self.loop.running and not self.stop.is_set():
            self._apply_transitions()
            active = [rid for rid in self.ids if world.is_active(rid)]
            if not active and clock.idle_waits:
                if self._wait_for_return():
                    continue
                return
            if self._nobody_came_back(active):
                return
            clock.begin(world.tick, active)
            self._publish_observations(active)
            commands = clock.collect(self.stop.is_set, self._apply_transitions)
            if commands is None:
                return
            self._publish_state(self.loop.step(commands))
            clock.stepped()

    def _nobody_came_back(self, active: list[int]) -> bool:
        """A clock that ticks on with no robot alive (realtime): True once none has been for --start-timeout."""
        if active:
            self._alone_since = None
            return False
        timeout = self.options.start_timeout
        if self._alone_since is None:
            self._alone_since = time.monotonic()
            self.log(f"no robot is alive; ticking on for up to {timeout:g} s for one to come back")
            return False
        if time.monotonic() - self._alone_since <= timeout:
            return False
        self.log(f"no robot came back within {timeout:g} s; ending the run")
        return True

    def _wait_for_return(self) -> bool:
        """With no robot alive: wait up to --start-timeout for one to come back; False if none did (or a stop)."""
        self.log(f"no robot is alive; waiting up to {self.options.start_timeout:g} s for one to come back")
        return self.roster.wait_change(self.options.start_timeout, self.stop.is_set)

    def serve(self) -> tuple[int, RunSummary | None]:
        """Run the world to its end: (exit status, summary); status 2 and no summary if the run has a world already."""
        keys = self.keys
        if any(reply.ok is not None for reply in self.session.liveliness().get(keys.alive_world, timeout=5.0)):
            self.log(f"run {keys.run} already has a world (its token {keys.alive_world} is alive): pick another --run")
            return 2, None
        with contextlib.ExitStack() as undeclare:
            self._declare(undeclare)
            return self._play()

    def _declare(self, undeclare: contextlib.ExitStack) -> None:
        """Declare the run's publishers, token, subscriber, queryable and the stop notifier. On exit `undeclare`
        marks the server closing (the callbacks then do nothing), undeclares them all and ends the notifier."""
        keys, session = self.keys, self.session
        block = zenoh.CongestionControl.BLOCK
        self._events = session.declare_publisher(keys.world_events, congestion_control=block)
        self._state_pub = session.declare_publisher(keys.world_state, congestion_control=block)
        self._obs_pub = {rid: session.declare_publisher(keys.obs(rid), congestion_control=block) for rid in self.ids}
        notifier = threading.Thread(target=self._notify_on_stop, name="fallin-world-stop", daemon=True)
        notifier.start()
        undeclare.callback(notifier.join, timeout=5)
        undeclare.callback(self.stop.set)  # ends the notifier
        for publisher in (self._events, self._state_pub, *self._obs_pub.values()):
            undeclare.callback(publisher.undeclare)
        undeclare.callback(self._outbox.close)  # before the publishers go
        declared = [
            session.liveliness().declare_token(keys.alive_world),
            session.declare_subscriber(keys.cmd_any, zenoh.handlers.Callback(self._on_cmd, indirect=False)),
            session.declare_queryable(keys.world_claim, zenoh.handlers.Callback(self._on_claim)),
            session.liveliness().declare_subscriber(
                keys.alive_robots, zenoh.handlers.Callback(self._on_alive), history=True
            ),
        ]
        for entity in reversed(declared):
            undeclare.callback(entity.undeclare)
        undeclare.callback(self.roster.close)

    def _play(self) -> tuple[int, RunSummary | None]:
        """Wait for the robots, tick to the end, publish "finished": (exit status, summary)."""
        keys, options = self.keys, self.options
        self.log(
            f"run {keys.run}: {self.scenario.name} [{self.scenario.profile.name}], {len(self.ids)} robots, "
            f"seed {self.scenario.seed}, clock {options.clock}"
        )
        recorded = not options.wait_recorder or self._wait_for_recorder()
        started = recorded and self._wait_for_robots()
        if not started and not self.stop.is_set():
            return 1, None
        wall_start = time.monotonic()
        if started:
            detail = {"robots": list(self.ids), "clock": options.clock, **drawing(self.scenario)}
            self._event("started", detail=detail)
            self.log(f"run {keys.run} started: robots {ids_text(self.ids)} alive")
            self._run()
        wall = time.monotonic() - wall_start
        stopped = self.stop.is_set()
        self._apply_transitions()  # a robot lost on the last tick is in the summary's counts
        if self.loop.converged:
            self._event("converged", detail={"convergence_time": self.loop.monitor.converged_at})
        report = self.loop.report(self._served(wall))
        self._event("finished", detail=report.to_dict())
        if stopped:
            self.log(f"run {keys.run} interrupted at t={report.sim_time:.2f} s")
        self._wait_for_leave()
        return (0 if stopped else exit_status(report)), report

    def _notify_on_stop(self) -> None:
        self.stop.wait()
        self.roster.wake()
        self.clock.wake()

    def _wait_for_leave(self) -> None:
        """After "finished": wait (a little) until the robots' tokens are gone, so the event reached them."""
        self.roster.wait_gone(LEAVE_TIMEOUT)

    def _served(self, wall: float) -> ServedRun:
        with self._lock:
            rejected = {reason: self.rejected[reason] for reason in REJECT_REASONS if self.rejected[reason]}
        rtt, late, missed = self.clock.counts()
        ticks = self.loop.state.tick
        self._rtt_samples = rtt
        return ServedRun(
            run=self.keys.run,
            clock=self.options.clock,
            rejected=rejected,
            late_commands=late,
            missed_ticks=missed,
            robots_lost=self.lost_events,
            robots_joined=self.joined_events,
            robots_alive_at_end=self.roster.alive(),
            timing=Timing(
                wall_time=wall,
                ticks_per_second=ticks / wall if wall > 0 else None,
                obs_to_cmd=Percentiles.of(rtt),
                overruns=self.clock.overruns,
            ),
        )

    def stats(self) -> dict[str, Any]:
        """Raw timing samples for --stats (after serve())."""
        dropped = {str(robot): n for robot, n in sorted(self._outbox.dropped.items())}
        return {"obs_to_cmd_us": self._rtt_samples, "dropped_observations": dropped}


def write_stats(path: str, report: RunSummary | None, server: WorldServer) -> None:
    """The run's timing and raw samples, as JSON into `path` (for the benchmarks' --stats)."""
    timing = report.to_dict().get("timing") if report is not None else None
    data = {"timing": timing, **server.stats()}
    with open(path, "w", encoding="utf-8") as stream:
        json.dump(json_safe(data), stream)
