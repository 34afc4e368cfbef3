"""Run one robot of a distributed run: claim an id from the run's world (--id, or the lowest free one), then
answer every observation with the controller's command until the world says the run is finished.

Prints `robot <id> ready (run R, pid P)` on stderr once it is live. Exit status: 0 when the run finished or on
SIGINT/SIGTERM; 1 when no world of the run answered within --claim-timeout, the world refused the claim, or the
world went away for more than a few seconds; 2 on bad arguments or zenoh settings.
"""

from __future__ import annotations

import argparse

from agents.robot import ClaimError, RobotProcess, claim
from agents.wire import Keys, check_robot_id
from tools.errors import BadInput, Failed
from tools.zenoh_args import add_zenoh_arguments, open_session, stop_on_signals


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run", required=True, help="the run to join (the world's --run)")
    parser.add_argument("--id", type=int, help="the robot id (rank) to claim; default: the lowest free one")
    parser.add_argument(
        "--claim-timeout", type=float, default=30.0, help="seconds to keep asking for the world's answer (30)"
    )
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    keys = Keys(args.run)
    if args.id is not None:
        check_robot_id(args.id)
    if not args.claim_timeout > 0:
        raise BadInput(f"--claim-timeout must be > 0, got {args.claim_timeout}")
    with stop_on_signals() as stop, open_session(args) as session:
        try:
            granted = claim(session, keys, args.id, args.claim_timeout, stop)
        except InterruptedError:
            return 0
        except ClaimError as error:
            who = f"robot {args.id}" if args.id is not None else "robot"
            raise Failed(f"{who}: {error}") from None
        return RobotProcess(session, keys, granted, stop).run()
