"""`fallin robot` that dies on a given tick, for tests/test_faults.py (not a test module).

    python tests/robots/dying_robot.py --die-at TICK ROBOT-OPTIONS...

It is the real robot (`tools.robot_cmd`, `fallin.agents.robot.RobotProcess`) with one change: on the observation of
tick TICK it leaves at once with os._exit(3) instead of answering, as a crash would (no clean-up; zenoh's link
closes with the process). Against a lockstep world that is deterministic: the world cannot step past that tick
before it has lost this robot.
"""

from __future__ import annotations

import argparse
import os
import sys

from fallin.agents import robot
from fallin.agents.wire import Observation, WireError, decode
from fallin.tools.cli.commands import robot as robot_cmd


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="dying_robot.py")
    parser.add_argument("--die-at", type=int, required=True, metavar="TICK")
    robot_cmd.add_arguments(parser)
    args = parser.parse_args(argv)
    handle = robot.RobotProcess._handle

    def dying(self: robot.RobotProcess, payload: bytes) -> tuple[bytes, bytes] | None:
        try:
            tick = decode(payload, Observation).tick
        except WireError:
            tick = None
        if tick == args.die_at:
            os._exit(3)
        return handle(self, payload)

    robot.RobotProcess._handle = dying  # type: ignore[method-assign]
    return robot_cmd.run(args)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
