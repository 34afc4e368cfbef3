"""The live view behind `fallin view` (see tools/cli/commands/view.py for what it serves): a zenoh client of one run
name, relaying its messages to a Foxglove WebSocket server (foxglove-sdk) and drawing its scene."""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections import Counter

import foxglove
import zenoh
from foxglove.channels import LogChannel, SceneUpdateChannel
from foxglove.messages import Log, LogLevel, Timestamp

from fallin.agents import wire
from fallin.agents.wire import Event, Keys, Status, WireError, WorldState
from fallin.tools.foxglove.scene import SceneTracker, scene_topic
from fallin.tools.zenoh.session import open_session

RELAYED = ("world_state", "event", "status")
"""Wire types passed on to Foxglove as they came."""


def say(text: str) -> None:
    sys.stderr.write(f"fallin view: {text}\n")
    sys.stderr.flush()


def log_topic(run: str) -> str:
    return Keys(run).foxglove_log


class LiveView:
    """The run's messages (`on_sample` on zenoh's threads, or `on_message`) turned into Foxglove channels of
    `context`; the scene is drawn from the latest world state by `draw_pending`, which `draw` calls on a thread
    of its own. A relayed message that breaks the wire contract is not passed on but counted in `rejected`."""

    def __init__(self, run: str, context: foxglove.Context, scene_rate: float) -> None:
        self.keys = Keys(run)
        self.context = context
        self.period = 1.0 / scene_rate
        self.scene = SceneUpdateChannel(scene_topic(run), context=context)
        self.log = LogChannel(log_topic(run), context=context)
        self.tracker = SceneTracker(run)
        self.relays: dict[str, foxglove.Channel] = {}
        for key in (self.keys.world_state, self.keys.world_events):  # advertised before the run starts
            self._relay(key, self.keys.channel_kind(key))
        self.states: dict[int, str] = {}
        self.rejected: Counter[str] = Counter()
        self.scenes = 0
        self._pending: tuple[WorldState, int] | None = None
        self._cond = threading.Condition()

    def _relay(self, key: str, kind: str) -> foxglove.Channel:
        channel = self.relays.get(key)
        if channel is None:
            channel = self.relays[key] = foxglove.Channel(key, schema=wire.SCHEMAS[kind], context=self.context)
        return channel

    def _line(self, text: str, now: int, level: LogLevel = LogLevel.Info) -> None:
        stamp = Timestamp(sec=now // 1_000_000_000, nsec=now % 1_000_000_000)
        self.log.log(Log(timestamp=stamp, level=level, message=text, name=self.keys.run), log_time=now)

    def on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.on_message(str(sample.key_expr), sample.payload.to_bytes(), time.time_ns())

    def on_message(self, key: str, payload: bytes, now: int) -> None:
        """A message of the run received on `key` at `now` (ns since the epoch)."""
        kind = self.keys.channel_kind(key)
        if kind not in RELAYED:
            if kind == "obs":
                with self._cond:
                    self.tracker.feed(key, payload)
            return
        try:
            message = wire.decode(payload, wire.MESSAGE_TYPES[kind])
        except WireError as error:
            self._reject(kind, key, str(error), now)
            return
        with self._cond:
            channel = self._relay(key, kind)
            if kind == "event":
                self.tracker.feed_event(message)
            elif kind == "world_state":
                self._pending = (message, now)
                self._cond.notify_all()
        channel.log(payload, log_time=now)
        if kind == "event":
            self._on_event(message, now)
        elif kind == "status":
            self._on_status(message, now)

    def _reject(self, kind: str, key: str, why: str, now: int) -> None:
        with self._cond:
            self.rejected[kind] += 1
            first = self.rejected[kind] == 1
        if first:  # one line per kind: a flood of bad messages must not flood the log
            text = f"rejected a {kind} message on {key} (later ones are only counted): {why}"
            say(text)
            self._line(text, now, LogLevel.Warning)

    def _on_event(self, event: Event, now: int) -> None:
        about = f" robot {event.robot}" if event.robot is not None else ""
        self._line(f"{event.kind}{about} at t={event.t:.2f} s (tick {event.tick})", now)
        if event.kind == "started":
            with self._cond:
                self.states.clear()
                known = self.tracker.layout.known
            if not known:
                self._line("the started event carries no body footprint: drawing the default", now, LogLevel.Warning)

    def _on_status(self, status: Status, now: int) -> None:
        with self._cond:
            before = self.states.get(status.robot)
            self.states[status.robot] = status.state
        if before != status.state:
            self._line(f"robot {status.robot}: {before or '-'} -> {status.state} ({status.role})", now)

    def draw_pending(self) -> bool:
        """Draw the latest world state not drawn yet, if any; whether there was one."""
        with self._cond:
            pending, self._pending = self._pending, None
            if pending is None:
                return False
            update = self.tracker.update(*pending)
        self.scene.log(update, log_time=pending[1])
        self.scenes += 1
        return True

    def draw(self, stop: threading.Event) -> None:
        """Until `stop`: draw the latest world state, at most once per period."""
        while not stop.is_set():
            with self._cond:
                self._cond.wait_for(lambda: self._pending is not None or stop.is_set(), timeout=0.5)
            if self.draw_pending():
                stop.wait(self.period)

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()


def serve(args: argparse.Namespace, stop: threading.Event) -> int:
    """Open the zenoh session and the WebSocket server, print the ready line, serve until `stop`."""
    context = foxglove.Context()
    view = LiveView(args.run, context, args.scene_rate)
    with open_session(args) as session:
        try:
            server = foxglove.start_server(name=f"fallin {args.run}", host=args.host, port=args.port, context=context)
        except RuntimeError as error:  # the SDK's FoxgloveError, e.g. the port is taken
            say(f"cannot serve on {args.host}:{args.port}: {error}")
            return 1
        drawer = threading.Thread(target=view.draw, args=(stop,), name="fallin-view-draw", daemon=True)
        subscriber = session.declare_subscriber(view.keys.all, zenoh.handlers.Callback(view.on_sample))
        try:
            drawer.start()
            print(f"fallin view: ready ws://{args.host}:{server.port} run {args.run}", flush=True)
            stop.wait()
        finally:
            subscriber.undeclare()
            view.wake()
            drawer.join(timeout=5)
            server.stop()
    rejected = ", ".join(f"{kind} {n}" for kind, n in sorted(view.rejected.items())) or "none"
    say(f"run {args.run}: {view.scenes} scenes drawn; rejected messages: {rejected}")
    return 0
