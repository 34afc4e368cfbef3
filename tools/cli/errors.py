"""The errors a command raises and tools/cli/main.py turns into one line on stderr and an exit status.

A command raises `BadInput` (exit status 2) or `Failed` (1) with a message a user can act on; `reported` also maps
the libraries' own errors (`exit_status`), for cli.py and the benchmarks' own entry points, so that no command
writes that translation again.
"""

from __future__ import annotations

import sys
from collections.abc import Callable


class BadInput(Exception):
    """Bad arguments, files or settings: exit status 2."""


class Failed(Exception):
    """The command could not do its work (zenoh did not open, a write failed, ...): exit status 1."""


def exit_status(error: BaseException) -> int | None:
    """2 for bad input, 1 for a failure, None for an error that is a bug (to be raised, with its traceback)."""
    from fallin.agents.wire import WireError  # imported here: only a failing command pays for them
    from fallin.tools.mcap.overview import RecordingError
    from fallin.tools.zenoh.config import ZenohConfigError
    from fallin.tools.zenoh.session import ZenohOpenError
    from fallin.world.scenario import ScenarioError

    if isinstance(error, BadInput | WireError | ScenarioError | ZenohConfigError | RecordingError):
        return 2
    if isinstance(error, Failed | ZenohOpenError):
        return 1
    return None


def reported(prog: str, body: Callable[[], int]) -> int:
    """`body()`'s exit status; an error that `exit_status` knows becomes the line `PROG: error` on stderr and its
    status instead. Any other is a bug, and is raised."""
    try:
        return body()
    except Exception as error:
        status = exit_status(error)
        if status is None:
            raise
        sys.stderr.write(f"{prog}: {error}\n")
        sys.stderr.flush()
        return status
