"""Run one robot of a distributed run: claim an id from the run's world (--id, or the lowest free one), then
answer every observation with the controller's command until the world says the run is finished.

Prints `robot <id> ready (run R, pid P)` on stderr once it is live. Exit status: 0 when the run finished, on
SIGINT/SIGTERM, or when a robot without --id finds the run full or finishing (a surplus replica: nothing to do);
1 when no world of the run answered within --claim-timeout, the world refused the claim otherwise, or the world
went away for more than a few seconds; 2 on bad arguments or zenoh settings.

--id defaults to the environment's FALLIN_ID when it is set (a Docker Swarm replica gets its task slot there,
`FALLIN_ID={{.Task.Slot}}`, which its replacement task keeps). --id-file makes a restarted replica take its old
id back: the id granted is written there (with the run's name),
and the next start in the same run asks for that id first (any free one if the world has no such robot).
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
from pathlib import Path

import zenoh

from fallin.agents.claims import ALIVE, NOTHING_TO_DO, UNKNOWN_ROBOT, read_id_file, write_id_file
from fallin.agents.robot import ClaimError, RobotProcess, claim
from fallin.agents.wire import ClaimReply, Keys, check_robot_id
from fallin.tools.cli.errors import BadInput, Failed
from fallin.tools.zenoh.config import add_zenoh_arguments
from fallin.tools.zenoh.session import open_session
from fallin.tools.zenoh.signals import stop_on_signals

ENV_ID = "FALLIN_ID"


def _say(text: str) -> None:
    """A line on stderr in one write (a run's processes often share the stream)."""
    sys.stderr.write(f"fallin robot: {text}\n")
    sys.stderr.flush()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run", required=True, help="the run to join (the world's --run)")
    parser.add_argument(
        "--id", type=int, help=f"the robot id (rank) to claim; default: {ENV_ID} if set, else the lowest free one"
    )
    parser.add_argument(
        "--id-file",
        type=Path,
        help="remember the granted id in this file and ask for it first on the next start in the same run",
    )
    parser.add_argument(
        "--claim-timeout", type=float, default=30.0, help="seconds to keep asking for the world's answer (30)"
    )
    add_zenoh_arguments(parser)


def _claim(session: zenoh.Session, keys: Keys, args: argparse.Namespace, stop: threading.Event) -> ClaimReply:
    """The claim of --id, else of the id remembered in --id-file, else of any free id."""
    remembered = read_id_file(args.id_file, keys.run) if args.id is None and args.id_file else None
    try:
        granted = claim(session, keys, args.id or remembered, args.claim_timeout, stop)
    except ClaimError as error:
        if remembered is None or error.reason not in (UNKNOWN_ROBOT, ALIVE):
            raise
        granted = claim(session, keys, None, args.claim_timeout, stop)
    if args.id_file:
        try:
            write_id_file(args.id_file, keys.run, granted.robot)
        except OSError as error:  # the robot still works; it only forgets its id
            _say(f"robot {granted.robot}: cannot remember the id in {args.id_file}: {error}")
    return granted


def _env_id() -> int | None:
    text = os.environ.get(ENV_ID, "").strip()
    if not text:
        return None
    try:
        return check_robot_id(int(text))
    except ValueError:
        raise BadInput(f"{ENV_ID} must be a robot id (an integer >= 1), got {text!r}") from None


def run(args: argparse.Namespace) -> int:
    keys = Keys(args.run)
    if args.id is None:
        args.id = _env_id()
    if args.id is not None:
        check_robot_id(args.id)
    if not args.claim_timeout > 0:
        raise BadInput(f"--claim-timeout must be > 0, got {args.claim_timeout}")
    with stop_on_signals() as stop, open_session(args) as session:
        try:
            granted = _claim(session, keys, args, stop)
        except InterruptedError:
            return 0
        except ClaimError as error:
            if args.id is None and error.reason in NOTHING_TO_DO:
                _say(f"robot: {error}; nothing to do")
                return 0
            who = f"robot {args.id}" if args.id is not None else "robot"
            raise Failed(f"{who}: {error}") from None
        try:
            robot = RobotProcess(session, keys, granted, stop)
        except ValueError as error:  # the world named a controller this robot does not have
            raise Failed(f"robot {granted.robot}: {error}") from None
        return robot.run()
