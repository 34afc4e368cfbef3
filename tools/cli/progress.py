"""A progress bar on stderr for commands that run many jobs (`fallin sweep`, `fallin sensitivity`)."""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO


class Bar:
    """A progress bar on stderr: redrawn in place on a terminal, else a line at every tenth of the runs."""

    def __init__(self, total: int, stream: TextIO | None = None) -> None:
        self.stream = stream or sys.stderr  # looked up now, not at import: a test or a caller may have replaced it
        self.total, self.failed = total, 0
        self.tty = self.stream.isatty()
        self.start = time.monotonic()
        self._shown = 0

    def __call__(self, done: int, result: dict[str, Any]) -> None:
        summary = result["summary"]
        self.failed += not (summary["sorted"] and summary["converged"])
        if self.tty or done * 10 // self.total != self._shown * 10 // self.total or done == self.total:
            self.show(done)

    def show(self, done: int) -> None:
        self._shown = done
        elapsed = time.monotonic() - self.start
        eta = f"eta {elapsed / done * (self.total - done):.0f} s" if done else "eta -"
        filled = 30 * done // self.total
        line = (
            f"[{'#' * filled}{'.' * (30 - filled)}] {done}/{self.total} runs, {self.failed} not sorted and converged, "
            f"{elapsed:.0f} s, {eta}"
        )
        self.stream.write("\r" + line + "\x1b[K" if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
