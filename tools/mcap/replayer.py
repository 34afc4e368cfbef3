"""Republishing a recording over zenoh: which keys go out under which names (`Plan`), and the paced publisher
(`Replayer`) behind `fallin replay` (see tools/cli/commands/replay.py)."""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass

import zenoh

from fallin.agents.wire import Keys
from fallin.tools.cli.terminal import StatusLine
from fallin.tools.mcap.parts import SplitRecording
from fallin.tools.mcap.reader import Recording
from fallin.tools.mcap.writer import alive_topic, scene_topic


@dataclass(frozen=True)
class Plan:
    """Which recorded keys are replayed, and under which keys."""

    recorded_run: str
    run: str
    remaps: tuple[tuple[str, str], ...]
    keys: zenoh.KeyExpr | None

    def selected(self, key: str) -> bool:
        if self.keys is None:
            return True
        try:
            return self.keys.intersects(zenoh.KeyExpr(key))
        except zenoh.ZError:
            return False

    def target(self, key: str) -> str:
        for old, new in self.remaps:
            if key == old or key.startswith(old + "/"):
                return new + key[len(old) :]
        relative = Keys(self.recorded_run).relative(key)
        return key if relative is None else Keys(self.run).absolute(relative)


class Replayer:
    """Publishes the selected messages of one recording on `session`, paced, and counts them."""

    def __init__(
        self, session: zenoh.Session, recording: Recording | SplitRecording, plan: Plan, stop: threading.Event
    ) -> None:
        self.session = session
        self.recording = recording
        self.plan = plan
        self.stop = stop
        self.skip = {scene_topic(plan.recorded_run)} if plan.recorded_run != "unknown" else set()
        self.alive = alive_topic(plan.recorded_run) if plan.recorded_run != "unknown" else None
        self.publishers: dict[str, zenoh.Publisher] = {}
        self.tokens: dict[str, zenoh.LivelinessToken] = {}
        self.counts: dict[str, int] = {}

    def publisher(self, key: str) -> zenoh.Publisher:
        publisher = self.publishers.get(key)
        if publisher is None:
            publisher = self.publishers[key] = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK
            )
        return publisher

    def wait_for_subscribers(self, topics: list[str], timeout: float) -> list[str]:
        """Declare the publishers of `topics` and wait until each has a matching subscriber; the keys without
        one after `timeout` seconds."""
        deadline = time.monotonic() + timeout
        missing = []
        for topic in topics:
            publisher = self.publisher(self.plan.target(topic))
            matched = threading.Event()
            listener = publisher.declare_matching_listener(lambda status, m=matched: status.matching and m.set())
            try:
                while not publisher.matching_status.matching and not self.stop.is_set():
                    remaining = deadline - time.monotonic()
                    if remaining <= 0 or matched.wait(min(remaining, 0.1)):
                        break
                if not publisher.matching_status.matching:
                    missing.append(publisher.key_expr)
            finally:
                listener.undeclare()
        return [str(k) for k in missing]

    def _liveliness(self, payload: bytes) -> None:
        try:
            change = json.loads(payload)
            key, kind = str(change["key"]), change["kind"]
        except (ValueError, KeyError, TypeError):
            return
        if not self.plan.selected(key):
            return
        target = self.plan.target(key)
        if kind == "put" and target not in self.tokens:
            self.tokens[target] = self.session.liveliness().declare_token(target)
        elif kind == "delete" and target in self.tokens:
            self.tokens.pop(target).undeclare()
        else:
            return
        self.counts[f"{target} (liveliness)"] = self.counts.get(f"{target} (liveliness)", 0) + 1

    def play(self, rate: float, start_offset: float, total_s: float) -> bool:
        """One pass over the file; False if interrupted."""
        progress = StatusLine()
        total = total_s / rate
        origin: int | None = None
        start = time.monotonic()
        sent = 0
        try:
            for channel, message in self.recording.messages():
                if origin is None:
                    origin = message.log_time + round(start_offset * 1e9)
                if message.log_time < origin or channel.topic in self.skip:
                    continue
                is_alive = channel.topic == self.alive
                if not is_alive and not self.plan.selected(channel.topic):
                    continue
                delay = start + (message.log_time - origin) / 1e9 / rate - time.monotonic()
                if delay > 0 and self.stop.wait(delay):
                    return False
                if self.stop.is_set():
                    return False
                if is_alive:
                    self._liveliness(message.data)
                    continue
                target = self.plan.target(channel.topic)
                self.publisher(target).put(message.data, timestamp=self.session.new_timestamp())
                self.counts[target] = self.counts.get(target, 0) + 1
                sent += 1
                if progress.due():
                    progress.show(
                        f"replay {(message.log_time - origin) / 1e9 / rate:8.2f} / {total:.2f} s  {sent} messages"
                    )
            return True
        finally:
            progress.close()

    def clear_tokens(self) -> None:
        for token in self.tokens.values():
            token.undeclare()
        self.tokens.clear()
