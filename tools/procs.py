"""Child processes of the benchmarks: start one in its own process group, await a line it prints (no sleeps),
and stop its whole group."""

from __future__ import annotations

import contextlib
import os
import queue
import signal
import subprocess
import sys
import threading
import time


def spawn(argv: list[str], *, merge_stderr: bool = False) -> subprocess.Popen:
    """`python argv` in its own process group (a signal reaches it, and only it, as a whole); its stdout (and its
    stderr too with `merge_stderr`, for commands whose ready line is on stderr) on a text pipe."""
    return subprocess.Popen(
        [sys.executable, *argv],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT if merge_stderr else None,
        text=True,
        start_new_session=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def _read_lines(proc: subprocess.Popen, lines: queue.Queue) -> None:
    assert proc.stdout is not None
    with proc.stdout:
        for line in proc.stdout:
            lines.put(line.rstrip("\n"))
    lines.put(None)


def expect(proc: subprocess.Popen, prefix: str, timeout: float) -> tuple[str | None, queue.Queue]:
    """Start reading `proc`'s stdout; return its first line starting with `prefix` (None: ended or timed out)."""
    lines: queue.Queue[str | None] = queue.Queue()
    threading.Thread(target=_read_lines, args=(proc, lines), daemon=True).start()
    deadline = time.monotonic() + timeout
    while (remaining := deadline - time.monotonic()) > 0:
        try:
            line = lines.get(timeout=remaining)
        except queue.Empty:
            break
        if line is None:
            return None, lines
        if line.startswith(prefix):
            return line, lines
    return None, lines


def stop_group(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT the process group, wait; SIGKILL it if it lingers. Returns the exit status."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGINT)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return -signal.SIGKILL




def drain(lines: queue.Queue, timeout: float) -> list[str]:
    """The lines still to come from a queue that `expect` returned, until the process ends or `timeout` passes."""
    out = []
    deadline = time.monotonic() + timeout
    while (remaining := deadline - time.monotonic()) > 0:
        try:
            line = lines.get(timeout=remaining)
        except queue.Empty:
            break
        if line is None:
            break
        out.append(line)
    return out
