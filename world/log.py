"""Log lines of a long-running process: whole lines in one write each (a run's processes often share one stderr),
and a rate limit per kind, so that a flood of bad traffic costs a line a second, not a line a message."""

from __future__ import annotations

import math
import threading
import time
from typing import Protocol

LOG_INTERVAL = 1.0
"""At most one log line per second per kind."""


class Stream(Protocol):
    """Where log lines go: a text stream, or anything that writes text (a progress line)."""

    def write(self, text: str, /) -> object: ...

    def flush(self) -> object: ...


class Log:
    """Lines on a stream, each prefixed "`prefix`: ", some rate-limited by kind (at most one a LOG_INTERVAL)."""

    def __init__(self, prefix: str, stream: Stream) -> None:
        self.prefix = prefix
        self.stream = stream
        self._last: dict[str, float] = {}
        self._lock = threading.Lock()

    def __call__(self, text: str) -> None:
        with self._lock:
            self.stream.write(f"{self.prefix}: {text}\n")
            self.stream.flush()

    def limited(self, kind: str, text: str) -> None:
        now = time.monotonic()
        with self._lock:
            if now - self._last.get(kind, -math.inf) < LOG_INTERVAL:
                return
            self._last[kind] = now
        self(text)
