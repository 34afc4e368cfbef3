"""Why a world refused a claim, in a form a robot can act on, and the file a robot remembers its id in.

A refusal is the error reply of the world's claim queryable: UTF-8 text `<reason>: <detail>`, where the reason is
one of REFUSALS and the detail is for people. A robot acts on the reason alone: a run that is `full` or `finishing`
has nothing for it to do (a surplus replica exits 0 rather than being restarted for ever); an `unknown_robot` id
was asked for that the scenario does not have; an `alive` id belongs to a robot that holds its token; and a
`bad_request` is the robot's own bug.
"""

from __future__ import annotations

from pathlib import Path

from fallin.agents.wire import check_robot_id, check_run

BAD_REQUEST = "bad_request"
UNKNOWN_ROBOT = "unknown_robot"
ALIVE = "alive"
FULL = "full"
FINISHING = "finishing"
REFUSALS = (BAD_REQUEST, UNKNOWN_ROBOT, ALIVE, FULL, FINISHING)
NOTHING_TO_DO = frozenset({FULL, FINISHING})
"""Refusals after which a robot without a fixed id ends with success: the run needs no more robots."""


def refusal(reason: str, detail: str) -> bytes:
    """The error reply's payload for a claim refused with `reason` (one of REFUSALS)."""
    if reason not in REFUSALS:
        raise ValueError(f"claim refusal reason must be one of {', '.join(REFUSALS)}, got {reason!r}")
    return f"{reason}: {detail}".encode()


def parse_refusal(payload: bytes) -> tuple[str | None, str]:
    """(reason, text) of an error reply; reason is None when the text starts with none of REFUSALS (an older world,
    or not a world at all)."""
    text = payload.decode("utf-8", "replace")
    head, sep, _ = text.partition(": ")
    return (head if sep and head in REFUSALS else None), text


def read_id_file(path: Path, run: str) -> int | None:
    """The id remembered in `path` for run `run`, or None (no file, another run's, or not a valid id)."""
    try:
        remembered_run, robot = path.read_text(encoding="utf-8").split()
        return check_robot_id(int(robot)) if check_run(remembered_run) == run else None
    except (OSError, ValueError):  # WireError is a ValueError
        return None


def write_id_file(path: Path, run: str, robot: int) -> None:
    """Remember that this robot holds id `robot` in run `run` (atomically: a kill mid-write leaves the old file)."""
    partial = path.with_name(path.name + ".partial")
    partial.write_text(f"{run} {robot}\n", encoding="utf-8")
    partial.replace(path)
