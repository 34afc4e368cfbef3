"""The robot process: one robot's controller behind its own zenoh session.

It claims an id from the world of its run (a `ClaimRequest` on the world's claim queryable; the reply carries
the id, the run's seed and the controller parameters), then, in this order so the world never publishes to a robot
that cannot hear it yet: subscribes to its observations and to the run's events, watches the world's liveliness
token, and declares its own token. It prints `robot <id> ready ...` on stderr once live.

Each observation runs the `step` of the controller the parameters name (`fallin.agents.controllers.registry`) exactly
once, in arrival order, starting from its `initial_memory(id, seed)`; the command goes to the world and `status(...)` to
the robot's status key. That happens on zenoh's own receiving thread (a callback with `indirect=False`): handing
the observation to a Python thread and on to the main thread added two thread wake-ups to every round trip. The
other callbacks only push into a queue; the main thread pops from it with a timeout, so it notices a signal, the
end of the run or a vanished world.

It ends with 0 when the world announces "finished" or on SIGINT/SIGTERM, and with 1 when the claim fails or the
world is gone: its token absent for WORLD_GRACE seconds while this robot's own session has a link (to a router
or a peer). While the session has no link (a router restarting), nothing can be known of the world: the robot
keeps waiting, for up to LINK_GRACE seconds, and zenoh reconnects it and declares its subscribers and token
again.
Observations that do not decode (or are for another robot) are counted and logged, never a crash.
"""

from __future__ import annotations

import math
import os
import queue
import sys
import threading
import time
from typing import TextIO

import zenoh

from fallin.agents.claims import parse_refusal
from fallin.agents.controllers import registry as controllers
from fallin.agents.wire import ClaimReply, ClaimRequest, Event, Keys, Observation, WireError, decode, encode

WORLD_GRACE = 6.0
"""Seconds without the world's liveliness token, while this robot's session is linked, before it gives up. Longer
than zenoh's longest wait between reconnection attempts (4 s), so that a world which reconnects to a restarted
router after this robot did is waited for."""
LINK_GRACE = 60.0
"""Seconds without any link (a router that does not come back) before a robot gives up."""
CLAIM_RETRY = 0.5
"""Seconds between claim attempts while no world answers."""
POLL = 0.25
"""How often (s) the main thread looks up from the queue when nothing arrives."""
LOG_INTERVAL = 1.0


class ClaimError(RuntimeError):
    """The claim failed: the world refused it (`reason`, one of `fallin.agents.claims.REFUSALS`, or None for a refusal
    without one), or no world answered in time (`reason` None). The message says which."""

    def __init__(self, message: str, reason: str | None = None) -> None:
        super().__init__(message)
        self.reason = reason


def claim(session: zenoh.Session, keys: Keys, robot: int | None, timeout: float, stop: threading.Event) -> ClaimReply:
    """Ask the world of `keys.run` for id `robot` (None: any free id); retry while no world answers, up to
    `timeout` seconds. Raises ClaimError (InterruptedError when `stop` is set)."""
    payload = encode(ClaimRequest(robot=robot))
    deadline = time.monotonic() + timeout
    querier = session.declare_querier(keys.world_claim, timeout=max(min(timeout, 5.0), 0.5))
    matched = threading.Event()
    listener = querier.declare_matching_listener(lambda status: status.matching and matched.set())
    try:
        while True:
            if stop.is_set():
                raise InterruptedError
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise ClaimError(f"no world of run {keys.run!r} answered the claim within {timeout:g} s")
            if not (querier.matching_status.matching or matched.wait(min(remaining, CLAIM_RETRY))):
                continue
            for reply in querier.get(payload=payload):
                if reply.ok is not None:
                    try:
                        granted = decode(reply.ok.payload.to_bytes(), ClaimReply)
                    except WireError as error:
                        raise ClaimError(f"the world of run {keys.run!r} sent a bad claim reply: {error}") from None
                    if granted.run != keys.run or (robot is not None and granted.robot != robot):
                        raise ClaimError(f"the world of run {keys.run!r} granted {granted}, not what was asked")
                    return granted
                reason, message = parse_refusal(reply.err.payload.to_bytes()) if reply.err else (None, "?")
                raise ClaimError(f"the world refused the claim: {message}", reason)
            stop.wait(min(CLAIM_RETRY, max(deadline - time.monotonic(), 0)))  # matched but no reply yet: retry
    finally:
        listener.undeclare()
        querier.undeclare()


class RobotProcess:
    """One robot of run `keys.run` on `session`, once its claim was granted. `run()` returns the exit status."""

    def __init__(
        self, session: zenoh.Session, keys: Keys, granted: ClaimReply, stop: threading.Event, log: TextIO = sys.stderr
    ) -> None:
        self.session = session
        self.keys = keys
        self.robot = granted.robot
        self.params = granted.controller_params()
        self.brain = controllers.get(self.params.name)
        self.memory = self.brain.initial_memory(granted.robot, granted.seed)
        self.stop = stop
        self.log_stream = log
        self.inbox: queue.Queue[tuple[str, bytes | None]] = queue.Queue()
        self._step_lock = threading.Lock()  # one observation at a time; none once closing
        self._cmd_pub: zenoh.Publisher | None = None
        self._status_pub: zenoh.Publisher | None = None
        self.steps = 0
        self.bad = 0
        self._last_log = -math.inf
        self._world_lock = threading.Lock()
        self._world_gone_since: float | None = time.monotonic()  # until its token is seen
        self._unlinked_since: float | None = None
        self._closing = False

    def log(self, text: str) -> None:
        self.log_stream.write(f"robot {self.robot}: {text}\n")
        self.log_stream.flush()

    # zenoh callbacks: the observation is answered where it arrives; the rest only queue things up

    def _on_obs(self, sample: zenoh.Sample) -> None:
        with self._step_lock:
            if self._closing:
                return
            out = self._handle(sample.payload.to_bytes())
            if out is None:
                return
            self._cmd_pub.put(out[0], timestamp=self.session.new_timestamp())
            self._status_pub.put(out[1], timestamp=self.session.new_timestamp())
            self.steps += 1

    def _on_event(self, sample: zenoh.Sample) -> None:
        if self._closing:
            return
        try:
            event = decode(sample.payload.to_bytes(), Event)
        except WireError:
            return  # not ours to judge; the world's events are the world's
        if event.kind == "finished":
            self.inbox.put(("finished", None))

    def _on_world(self, sample: zenoh.Sample) -> None:
        with self._world_lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._world_gone_since = None
            elif self._world_gone_since is None:
                self._world_gone_since = time.monotonic()

    def _linked(self) -> bool:
        info = self.session.info
        return bool(info.routers_zid() or info.peers_zid())

    def _gone(self) -> str | None:
        """Why to give up on the world (see the module docstring), or None to keep going. The world's absence
        counts only while this session is linked: without a link no token can be seen."""
        with self._world_lock:
            since = self._world_gone_since
        if since is None:
            return None
        now = time.monotonic()
        if not self._linked():
            if self._unlinked_since is None:
                self._unlinked_since = now
                self.log("no link to the router: waiting for zenoh to reconnect")
            with self._world_lock:
                if self._world_gone_since is not None:
                    self._world_gone_since = now
            unlinked = now - self._unlinked_since
            return f"no link for {unlinked:.1f} s" if unlinked > LINK_GRACE else None
        if self._unlinked_since is not None:
            self.log(f"linked again after {now - self._unlinked_since:.1f} s")
            self._unlinked_since = None
        gone = now - since
        return f"no token for {gone:.1f} s" if gone > WORLD_GRACE else None

    def _bad_observation(self, detail: str) -> None:
        self.bad += 1
        now = time.monotonic()
        if now - self._last_log >= LOG_INTERVAL:
            self._last_log = now
            self.log(f"ignored a bad observation ({self.bad} so far): {detail}")

    def _handle(self, payload: bytes) -> tuple[bytes, bytes] | None:
        try:
            obs = decode(payload, Observation)
        except WireError as error:
            self._bad_observation(str(error))
            return None
        if obs.robot != self.robot:
            self._bad_observation(f"observation for robot {obs.robot} on robot {self.robot}'s key")
            return None
        try:
            command, self.memory = self.brain.step(obs, self.memory, self.params)
            status = self.brain.status(self.memory, obs.tick)
            return encode(command), encode(status)
        except Exception as error:  # whatever an observation does to the controller, the robot stays up
            self._bad_observation(f"the controller failed on tick {obs.tick}: {error!r}")
            return None

    def run(self) -> int:
        keys, session = self.keys, self.session
        block = zenoh.CongestionControl.BLOCK
        self._cmd_pub = session.declare_publisher(keys.cmd(self.robot), congestion_control=block)
        self._status_pub = session.declare_publisher(keys.status(self.robot), congestion_control=block)
        declared = [
            session.declare_subscriber(keys.obs(self.robot), zenoh.handlers.Callback(self._on_obs, indirect=False)),
            session.declare_subscriber(keys.world_events, zenoh.handlers.Callback(self._on_event, indirect=False)),
            session.liveliness().declare_subscriber(
                keys.alive_world, zenoh.handlers.Callback(self._on_world), history=True
            ),
        ]
        token = session.liveliness().declare_token(keys.alive_robot(self.robot))
        waker = threading.Thread(target=self._wake_on_stop, name="fallin-robot-stop", daemon=True)
        waker.start()
        # One write per line: the robots of a run often share one stderr pipe.
        self.log_stream.write(f"robot {self.robot} ready (run {keys.run}, pid {os.getpid()})\n")
        self.log_stream.flush()
        try:
            while True:
                try:
                    kind, _ = self.inbox.get(timeout=POLL)
                except queue.Empty:
                    kind = "idle"
                if kind == "stop" or self.stop.is_set():
                    self.log(f"stopped after {self.steps} observations")
                    return 0
                if kind == "finished":
                    self.log(f"run {keys.run} finished; {self.steps} observations")
                    return 0
                if (why := self._gone()) is not None:
                    self.log(f"the world of run {keys.run} is gone ({why}); giving up")
                    return 1
        finally:
            with self._step_lock:  # an observation being answered now is the last
                self._closing = True
            token.undeclare()
            for entity in declared:
                entity.undeclare()
            self._cmd_pub.undeclare()
            self._status_pub.undeclare()
            self.inbox.put(("stop", None))
            self.stop.set()  # ends the waker
            waker.join(timeout=5)

    def _wake_on_stop(self) -> None:
        self.stop.wait()
        self.inbox.put(("stop", None))
