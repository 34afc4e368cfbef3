"""Run the zenoh router every fallin process connects to (a zenoh session in router mode; no zenohd needed).

By default it listens on tcp/127.0.0.1:7447 only, which is safe on a laptop; in a container, pass
`--listen tcp/0.0.0.0:7447` (or set FALLIN_LISTEN) so other containers can reach it. Multicast scouting is off
unless a --zenoh-config file turns it on.

Once the router is listening it prints `ready <endpoint>[,<endpoint>...]` on stdout (flushed), so a parent
process can wait for that line instead of sleeping, and `fallin router listening on ...` on stderr. It runs until
SIGINT or SIGTERM, then closes the session and exits 0. Exit status 2: bad zenoh settings; 1: zenoh could not
open (e.g. the port is taken).
"""

from __future__ import annotations

import argparse
import sys

from fallin.tools.cli.errors import exit_status
from fallin.tools.zenoh.config import ZenohConfigError, add_zenoh_arguments, effective_settings
from fallin.tools.zenoh.session import ZenohOpenError, open_session
from fallin.tools.zenoh.signals import stop_on_signals

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_zenoh_arguments(parser, default_mode="router", default_listen=(DEFAULT_LISTEN,))


def run(args: argparse.Namespace) -> int:
    # Handlers first: a signal that arrives while zenoh is opening still stops the router cleanly.
    with stop_on_signals() as stop:
        settings = effective_settings(args, default_mode="router")
        with open_session(args, default_mode="router"):
            endpoints = ",".join(settings.listen or ())
            print(f"fallin router listening on {endpoints or '(no listen endpoints)'}", file=sys.stderr)
            print(f"ready {endpoints}", flush=True)
            stop.wait()
    return 0


def main(argv: list[str] | None = None) -> int:
    """`python -m fallin.tools.cli.commands.router`: the router without the `fallin` entry point (errors as `fallin
    router`)."""
    parser = argparse.ArgumentParser(
        prog="python -m fallin.tools.cli.commands.router", description=(__doc__ or "").strip()
    )
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except (ZenohConfigError, ZenohOpenError) as error:
        print(f"fallin router: {error}", file=sys.stderr)
        return exit_status(error) or 1


if __name__ == "__main__":
    sys.exit(main())
