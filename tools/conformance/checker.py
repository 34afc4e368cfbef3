"""The conformance check of a robot process, whatever its language: a router, a stand-in world, and the robot.

`check(command, options, stop)` opens a zenoh router session on 127.0.0.1 (a free port unless told one) and a
client session for a stand-in world of run `options.run`, as `fallin world` would serve it: the world's liveliness
token, the claim queryable (a `ClaimReply` with the seed and the controller parameters of scenario paper-a in the
chosen profile), the robots' tokens and everything published under the run. Then it starts `command` as a
subprocess, with `{run}` and `{connect}` in its arguments replaced and FALLIN_RUN and FALLIN_CONNECT set, and plays
a lockstep run with it: once its token appears, tick by tick, the robot's observation from a real `World` (the other
robots' bodies held still), waiting up to `command_timeout` for its command, which drives its body. Just before tick
BAD_AT it also sends the bad observations of `rules.bad_observations`. After `ticks` ticks it publishes
"finished" and waits up to `exit_timeout` for the process to exit. What it saw is a `rules.Trace`,
judged rule by rule.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import zenoh

from fallin.agents.claims import BAD_REQUEST, FULL, UNKNOWN_ROBOT, refusal
from fallin.agents.wire import (
    ClaimReply,
    ClaimRequest,
    Command,
    Event,
    Keys,
    Status,
    WireError,
    decode,
    encode,
    params_to_dict,
)
from fallin.tools.conformance.rules import BAD_TICK, RuleResult, Trace, bad_observations, judge
from fallin.tools.processes.supervisor import Child, child_environment, speaker
from fallin.tools.zenoh.config import (
    ENV_CONNECT,
    ENV_LISTEN,
    ENV_MODE,
    ENV_ZENOH_CONFIG,
    ZenohSettings,
    config_from_settings,
)
from fallin.tools.zenoh.session import free_port
from fallin.world import scenario as scenarios
from fallin.world.world import World

ENV_RUN = "FALLIN_RUN"
SCENARIO = "paper-a"
ANY_ID = 2
"""The id granted to a robot that asks for any: an interior robot of paper-a, which sees neighbours both sides."""
BAD_AT = 5
MAX_MISSES = 3
"""Unanswered observations in a row after which the check stops ticking (the robot is not listening)."""
ROUTER_ATTEMPTS = 3
STOP_GRACE = 3.0


class StartError(RuntimeError):
    """The robot command or the router could not be started; the message says why (bad usage: exit 2)."""


@dataclass(frozen=True)
class Options:
    run: str
    profile: str = "lifelike"
    port: int | None = None
    timeout: float = 20.0
    ticks: int = 40
    command_timeout: float = 2.0
    exit_timeout: float = 5.0


say = speaker("conformance")


class StandInWorld:
    """The world side of the check, on `session`; `play(proc)` runs it and fills `trace`."""

    def __init__(self, session: zenoh.Session, options: Options, stop: threading.Event) -> None:
        self.session, self.options, self.stop = session, options, stop
        self.keys = Keys(options.run)
        self.scenario = scenarios.load(SCENARIO, profile=options.profile)
        self.world = World(self.scenario)
        self.trace = Trace(
            params=self.scenario.profile.controller,
            command_timeout=options.command_timeout,
            exit_timeout=options.exit_timeout,
        )
        self.cond = threading.Condition()
        self.current: int | None = None  # the tick whose command is awaited
        self.answers: dict[int, Command] = {}  # tick -> its command, arrived while it was the current tick
        self.replied: set[int] = set()  # ticks during which some command for that tick or a later one arrived
        self._declared: list = []
        self._ended = False

    def declare(self) -> None:
        keys, session, remote = self.keys, self.session, zenoh.Locality.REMOTE
        block = zenoh.CongestionControl.BLOCK
        self.obs_pub = {
            rid: session.declare_publisher(keys.obs(rid), congestion_control=block, allowed_destination=remote)
            for rid in self.world.robot_ids
        }
        self.events = session.declare_publisher(keys.world_events, congestion_control=block, allowed_destination=remote)
        self._declared = [
            *self.obs_pub.values(),
            self.events,
            session.liveliness().declare_token(keys.alive_world),
            session.declare_queryable(keys.world_claim, self._on_claim),
            session.declare_subscriber(keys.all, self._on_sample, allowed_origin=remote),
            session.liveliness().declare_subscriber(keys.alive_all, self._on_alive, history=True),
        ]

    def close(self) -> None:
        for entity in reversed(self._declared):
            entity.undeclare()

    # zenoh callbacks: record under the condition, and wake the main thread

    def _on_claim(self, query: zenoh.Query) -> None:
        with query, self.cond:
            try:
                request = decode(query.payload.to_bytes() if query.payload is not None else b"", ClaimRequest)
            except WireError as error:
                self.trace.bad_claims.append(str(error))
                query.reply_err(refusal(BAD_REQUEST, f"run {self.keys.run}: bad claim request: {error}"))
                return
            wanted = ANY_ID if request.robot is None else request.robot
            ids = self.world.robot_ids
            if wanted not in ids or self.trace.granted not in (None, wanted):
                reason = (
                    f"the stand-in world has robots {ids[0]}..{ids[-1]} only, not {wanted}"
                    if wanted not in ids
                    else f"robot {self.trace.granted} was granted already; one robot per check"
                )
                self.trace.refused.append(reason)
                query.reply_err(refusal(UNKNOWN_ROBOT if wanted not in ids else FULL, f"run {self.keys.run}: {reason}"))
                return
            self.trace.claims.append(request.robot)
            if self.trace.granted is None:
                self.trace.granted, self.trace.claimed_at = wanted, time.monotonic()
                self._note_token(self.keys.alive_robot(wanted))  # it may be there already, before the claim
            reply = ClaimReply(
                robot=wanted, run=self.keys.run, seed=self.scenario.seed, params=params_to_dict(self.trace.params)
            )
            query.reply(self.keys.world_claim, encode(reply))
            self.cond.notify_all()

    def _on_alive(self, sample: zenoh.Sample) -> None:
        key, alive = str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT
        if key == self.keys.alive_world:
            return
        with self.cond:
            self.trace.tokens.append((time.monotonic(), key, alive))
            if self.trace.granted is not None:
                self._note_token(self.keys.alive_robot(self.trace.granted))
            self.cond.notify_all()

    def _note_token(self, own: str) -> None:
        """With the condition held: when the granted robot's token is first seen alive, and whether the world saw
        a subscriber on the robot's obs key then."""
        if self.trace.token_at is not None:
            return
        latest = [(at, alive) for at, key, alive in self.trace.tokens if key == own]
        if latest and latest[-1][1]:
            self.trace.token_at = latest[-1][0]
            self.trace.obs_matched_at_token = self.obs_pub[self.trace.granted].matching_status.matching

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self.cond:
            if self._ended:
                return
            granted = self.trace.granted
            kind = self.keys.channel_kind(key) if self.keys.robot_of(key) == granted else None
            if kind not in ("cmd", "status"):
                self.trace.foreign.append(key)
                return
            try:
                message = decode(sample.payload.to_bytes(), Command if kind == "cmd" else Status)
            except WireError as error:
                self.trace.invalid.append(f"{key}: {error}")
                return
            if message.robot != granted:
                self.trace.invalid.append(f"{key}: the {kind} names robot {message.robot}")
            elif kind == "status":
                self.trace.statuses += 1
            else:
                current = self.current
                self.trace.commands.append((message, current))
                if current is not None and current <= message.tick < BAD_TICK:
                    self.replied.add(current)  # a reply to the current observation, right or wrong
                    if message.tick == current:
                        self.answers.setdefault(current, message)
                self.cond.notify_all()

    # the run

    def _wait(self, done: Callable[[], bool], timeout: float) -> bool:
        """Wait until `done()` (with the condition held), the robot exits, a stop, or `timeout` seconds."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while not done():
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self.stop.is_set() or self.trace.exit_status is not None:
                    return False
                self.cond.wait(remaining)
            return True

    def _watch(self, proc: Child) -> None:
        status = proc.wait()
        with self.cond:
            if self._ended:
                return
            self.trace.exit_status, self.trace.exited_at = status, time.monotonic()
            if self.trace.finished_at is None and self.current is not None:
                self.trace.exit_tick = self.current
            self.cond.notify_all()

    def _wake_on_stop(self) -> None:
        self.stop.wait()
        with self.cond:
            self.cond.notify_all()

    def play(self, proc: Child) -> None:
        threading.Thread(target=self._watch, args=(proc,), name="fallin-conformance-robot", daemon=True).start()
        threading.Thread(target=self._wake_on_stop, name="fallin-conformance-stop", daemon=True).start()
        options, trace = self.options, self.trace
        try:
            if self._wait(lambda: trace.granted is not None, options.timeout):
                say(f"robot {trace.granted} claimed")
                if self._wait(lambda: trace.token_at is not None, options.timeout):
                    self._tick(trace.granted)
            if not self.stop.is_set() and trace.exit_status is None:  # even after a failure: does it leave?
                with self.cond:
                    trace.finished_at = time.monotonic()
                self._event("finished", {"conformance": True, "ticks": len(trace.published)})
                say(f"published 'finished' after {len(trace.published)} ticks")
                self._wait(lambda: False, options.exit_timeout)
        finally:
            with self.cond:
                self.current = None
                self._ended = True  # from here on, its exit is ours (stop_robot)
                trace.stopped = trace.exit_status is None and trace.finished_at is not None
                trace.interrupted = self.stop.is_set()

    def _tick(self, rid: int) -> None:
        options, trace, misses = self.options, self.trace, 0
        other = next(i for i in self.world.robot_ids if i != rid)
        for other_id in self.world.robot_ids:
            self.world.set_active(other_id, other_id == rid)
        self._event("started", {"robots": [rid], "clock": "lockstep"})
        for tick in range(options.ticks):
            observation = self.world.observe()[rid]
            with self.cond:
                self.current = tick
                trace.published.append(tick)
            if tick == BAD_AT:
                trace.bad_after = tick
                for label, payload, bad_tick in bad_observations(observation, other):
                    trace.bad_sent.append((label, bad_tick))
                    self.obs_pub[rid].put(payload)
            self.obs_pub[rid].put(encode(observation), timestamp=self.session.new_timestamp())
            # A wrong reply ends the wait too: the rules judge it, and the check moves on.
            answered = self._wait(lambda t=tick: t in self.replied, options.command_timeout)
            if self.stop.is_set() or trace.exit_status is not None:
                if self.stop.is_set() and not answered:
                    trace.published.pop()  # interrupted while it was waited for: not judged
                return
            misses = 0 if answered else misses + 1
            if misses >= MAX_MISSES:
                trace.gave_up = f"stopped at tick {tick}: {MAX_MISSES} observations in a row went unanswered"
                return
            command = self.answers.get(tick) if answered else None
            self.world.step({rid: command} if command is not None and command.is_finite() else {})

    def _event(self, kind: str, detail: dict) -> None:
        event = Event(kind=kind, tick=self.world.tick, t=self.world.t, detail=detail)
        self.events.put(encode(event), timestamp=self.session.new_timestamp())


@contextlib.contextmanager
def router(port: int | None) -> Iterator[str]:
    """A zenoh router session listening on tcp/127.0.0.1:`port` (a free port, retried, when None): its endpoint."""
    for attempt in range(1 if port is not None else ROUTER_ATTEMPTS):
        endpoint = f"tcp/127.0.0.1:{port if port is not None else free_port()}"
        config = config_from_settings(ZenohSettings("router", None, (endpoint,), None), "router")
        try:
            session = zenoh.open(config)
        except zenoh.ZError as error:
            if port is not None or attempt == ROUTER_ATTEMPTS - 1:
                raise StartError(f"cannot start a zenoh router on {endpoint}: {error}") from None
            continue
        with session:
            yield endpoint
        return


def robot_argv(command: Sequence[str], run: str, endpoint: str) -> list[str]:
    """`command` with the placeholders {run} and {connect} replaced."""
    return [arg.replace("{run}", run).replace("{connect}", endpoint) for arg in command]


def spawn(command: Sequence[str], run: str, endpoint: str) -> Child:
    """The robot process, in a process group of its own; its stdout goes to our stderr (ours is the report)."""
    env = child_environment(drop=(ENV_LISTEN, ENV_MODE, ENV_ZENOH_CONFIG), **{ENV_CONNECT: endpoint, ENV_RUN: run})
    argv = robot_argv(command, run, endpoint)
    try:
        return Child(argv, stdout=sys.stderr.fileno(), env=env, python=False)
    except OSError as error:
        raise StartError(f"cannot start {argv[0]!r}: {error.strerror or error}") from None


def stop_robot(proc: Child) -> None:
    """SIGINT the robot's process group if it still runs, SIGKILL it after STOP_GRACE seconds, and whatever of its
    group is left in any case; reaped."""
    _, killed = proc.stop(STOP_GRACE)
    if killed:
        say(f"robot pid {proc.pid} ignored SIGINT for {STOP_GRACE:g} s: killed")
    proc.kill_group()


def check(command: Sequence[str], options: Options, stop: threading.Event) -> list[RuleResult]:
    """Run `command` against the stand-in world and judge it (see the module docstring). Raises StartError."""
    with router(options.port) as endpoint:
        client = config_from_settings(ZenohSettings("client", (endpoint,), None, None))
        try:
            session = zenoh.open(client)
        except zenoh.ZError as error:
            raise StartError(f"cannot open the stand-in world's zenoh session on {endpoint}: {error}") from None
        with session:
            world = StandInWorld(session, options, stop)
            world.declare()
            try:
                proc = spawn(command, options.run, endpoint)
                say(f"run {options.run} on {endpoint}: robot pid {proc.pid}: {' '.join(proc.args)}")
                try:
                    world.play(proc)
                finally:
                    stop_robot(proc)
            finally:
                world.close()
    return judge(world.trace)
