"""A robot that breaks one rule of the wire contract on purpose, for tests/test_conformance.py (not a test module).

    FALLIN_CONNECT=tcp/127.0.0.1:PORT FALLIN_RUN=RUN python tests/robots/broken_robot.py --fault FAULT

It does what docs/wire.md's "A robot in another language" says, in that order (claim any id, subscribe to its
observations and the run's events, declare its token, answer each observation, exit 0 on "finished"), and
answers with a standing-still command, except for its --fault:

    none          nothing broken
    wrong-tick    answers observation k with a command for tick k + 1
    skip          does not answer tick 2
    never-exit    ignores "finished" (it leaves on SIGINT)
    crash-on-bad  does not catch the error of an observation that does not decode: dies on the first bad one
    lateral       drives sideways (lateral 0.1 m/s) on a unicycle drive
"""

from __future__ import annotations

import argparse
import os
import queue
import sys

from fallin.agents.robot import claim
from fallin.agents.wire import Command, Event, Keys, Observation, WireError, decode, encode
from fallin.tools.zenoh.config import add_zenoh_arguments
from fallin.tools.zenoh.session import open_session
from fallin.tools.zenoh.signals import stop_on_signals

FAULTS = ("none", "wrong-tick", "skip", "never-exit", "crash-on-bad", "lateral")


def answer(obs: Observation, robot: int, fault: str) -> Command | None:
    if fault == "skip" and obs.tick == 2:
        return None
    tick = obs.tick + 1 if fault == "wrong-tick" else obs.tick
    return Command(robot=robot, tick=tick, lateral=0.1 if fault == "lateral" else 0.0)


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--fault", choices=FAULTS, default="none")
    add_zenoh_arguments(parser)
    args = parser.parse_args()
    keys = Keys(os.environ["FALLIN_RUN"])
    inbox: queue.Queue[tuple[str, bytes]] = queue.Queue()
    with stop_on_signals() as stop, open_session(args) as session:
        granted = claim(session, keys, None, 10.0, stop)
        robot = granted.robot
        cmd_pub = session.declare_publisher(keys.cmd(robot))
        session.declare_subscriber(keys.obs(robot), lambda s: inbox.put(("obs", s.payload.to_bytes())))
        session.declare_subscriber(keys.world_events, lambda s: inbox.put(("event", s.payload.to_bytes())))
        token = session.liveliness().declare_token(keys.alive_robot(robot))
        while not stop.is_set():
            try:
                kind, payload = inbox.get(timeout=0.2)
            except queue.Empty:
                continue
            if kind == "event":
                if decode(payload, Event).kind == "finished" and args.fault != "never-exit":
                    break
                continue
            try:
                obs = decode(payload, Observation)
            except WireError:
                if args.fault == "crash-on-bad":
                    raise
                continue
            if obs.robot != robot:
                continue
            command = answer(obs, robot, args.fault)
            if command is not None:
                cmd_pub.put(encode(command))
        token.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(main())
