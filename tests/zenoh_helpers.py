"""Helpers for integration tests that run real zenoh processes over real sockets (not a test module).

Everything stays on 127.0.0.1, on ports picked with `free_port()`, with multicast scouting off. Child processes
are started with subprocess (never fork() a process that has a zenoh session open), each in its own process
group, and announce readiness with a line on stdout (`ready ...`) that the parent waits for: no sleeps.

Run as a script, this file is also the tiny zenoh program the tests start in separate processes:

    python tests/zenoh_helpers.py ROLE --connect tcp/127.0.0.1:PORT [...]

with ROLE one of `pub`, `sub`, `token`, `queryable` (see `_roles`). Each prints `ready` once it is set up, may
print result lines, and exits 0 on SIGINT/SIGTERM.
"""

from __future__ import annotations

import itertools
import json
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import zenoh

REPO_ROOT = Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:  # when run as a script from tests/
    sys.path.insert(0, str(REPO_ROOT))

from fallin.tools.processes import supervisor as procs  # noqa: E402
from fallin.tools.zenoh.session import free_port  # noqa: E402

__all__ = [
    "FALLIN",
    "REPO_ROOT",
    "Child",
    "clean_environment",
    "client_config",
    "expect_line",
    "fallin",
    "fallin_child",
    "free_port",
    "kill",
    "spawn",
    "start_role",
    "start_router",
    "stop",
]

READY_TIMEOUT = 15.0
FALLIN = ("-m", "fallin.tools.cli")
"""This checkout's `fallin` command after the interpreter: every test starts it as `[python, *FALLIN, ARGS]`,
through `fallin`, `fallin_child`, or a wrapper of its own that needs another environment (a network namespace)."""


def clean_environment(**extra: str) -> dict[str, str]:
    """The test's environment minus FALLIN_* (a developer's settings must not leak into tests), with the repo
    importable, plus `extra`."""
    pythonpath = os.pathsep.join(filter(None, [str(REPO_ROOT), os.environ.get("PYTHONPATH")]))
    return procs.child_environment(drop_prefix="FALLIN_", PYTHONPATH=pythonpath, **extra)


def fallin(
    *args: str,
    timeout: float = 120.0,
    python: str | Path | None = None,
    cwd: Path | None = None,
    env: dict[str, str] | None = None,
) -> subprocess.CompletedProcess[str]:
    """`fallin ARGS` run to its end in a clean environment (plus `env`), its stdout and stderr captured as text;
    `python` is another interpreter (a venv a test made), `cwd` another working directory than the checkout."""
    return subprocess.run(
        [str(python or sys.executable), *FALLIN, *args],
        cwd=cwd or REPO_ROOT,
        env=clean_environment(**(env or {})),
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def fallin_child(
    *args: str, stderr: str | None = None, cwd: Path | None = None, env: dict[str, str] | None = None
) -> Child:
    """`fallin ARGS` as a supervised `Child` (its own process group, stdout read line by line; `stderr` as
    `Child` takes it: None inherited, "pipe", or "merge" into stdout), in `cwd` (default: the checkout), with
    `env` added to the clean environment."""
    return Child([*FALLIN, *args], stderr=stderr, cwd=cwd, env=env)


class Child(procs.Child):
    """`sys.executable *argv` supervised by tools/processes/supervisor.py: in its own process group, stdin closed,
    stdout read line by line (see `expect_line`), stderr inherited (pytest shows it on failure) or merged into
    stdout."""

    def __init__(
        self, argv: list[str], stderr: str | None = None, cwd: Path | None = None, env: dict[str, str] | None = None
    ) -> None:
        super().__init__(argv, cwd=cwd or REPO_ROOT, env=clean_environment(**(env or {})), stderr=stderr)

    @property
    def output(self) -> list[str]:
        return self.out


def spawn(argv: list[str]) -> Child:
    """Start `sys.executable *argv` as a `Child`."""
    return Child(argv)


def expect_line(proc: Child, prefix: str, timeout: float = READY_TIMEOUT) -> str:
    """The next stdout line of `proc` starting with `prefix` (earlier lines are skipped); fails the test after
    `timeout` seconds or if the process ends first."""
    try:
        return proc.expect("^" + re.escape(prefix), "out", timeout)[1].string
    except procs.ProcessError as error:
        raise AssertionError(str(error)) from None


def start_router(port: int, timeout: float = READY_TIMEOUT) -> Child:
    """A fallin router listening on tcp/127.0.0.1:`port`, returned once it printed its ready line."""
    proc = fallin_child("router", "--listen", f"tcp/127.0.0.1:{port}")
    try:
        expect_line(proc, "ready", timeout)
    except BaseException:
        stop(proc)
        raise
    return proc


def start_role(role: str, port: int, *extra: str, timeout: float = READY_TIMEOUT) -> Child:
    """One of this file's roles (see the module docstring), client of the router on `port`, once ready."""
    proc = spawn([str(Path(__file__).resolve()), role, "--connect", f"tcp/127.0.0.1:{port}", *extra])
    try:
        expect_line(proc, "ready", timeout)
    except BaseException:
        stop(proc)
        raise
    return proc


def stop(proc: procs.Child, timeout: float = 10.0, sig: int = signal.SIGINT) -> int:
    """Send `sig` to `proc`'s process group, wait for it, SIGKILL the group if it does not end in `timeout`;
    assert that nothing of the group is left. Returns the exit status (negative: killed by that signal)."""
    status, killed = proc.stop(timeout, sig)
    if killed:
        raise AssertionError(f"{proc.args} ignored signal {sig} for {timeout} s; killed")
    if proc.own_group and proc.group_alive():
        proc.kill_group()
        raise AssertionError(f"process group {proc.pid} of {proc.args} outlived its leader")
    return status


def kill(proc: procs.Child) -> None:
    """SIGKILL `proc`'s process group (a crash: no cleanup at all) and reap it."""
    proc.kill_group()


def client_config(port: int) -> zenoh.Config:
    """A client-mode config for an in-test session: connect to the router on 127.0.0.1:`port`, no scouting."""
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("client"))
    config.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


# --- the roles, run in child processes -----------------------------------------------------------------------


def _roles(argv: list[str]) -> int:
    import argparse

    from fallin.tools.zenoh.config import add_zenoh_arguments
    from fallin.tools.zenoh.session import open_session
    from fallin.tools.zenoh.signals import stop_on_signals

    parser = argparse.ArgumentParser(prog="zenoh_helpers.py")
    parser.add_argument("role", choices=("pub", "sub", "token", "queryable"))
    parser.add_argument("--key", default="fallin/test/data")
    parser.add_argument("--count", type=int, default=100)
    parser.add_argument("--size", type=int, default=64, help="payload bytes (pub), at least 8")
    add_zenoh_arguments(parser)
    args = parser.parse_args(argv)

    with stop_on_signals() as stopped, open_session(args) as session:
        if args.role == "pub":
            # Publish only once the router has told us a subscriber matches; BLOCK so nothing is dropped.
            publisher = session.declare_publisher(args.key, congestion_control=zenoh.CongestionControl.BLOCK)
            matched = threading.Event()
            listener = publisher.declare_matching_listener(lambda status: status.matching and matched.set())
            if publisher.matching_status:
                matched.set()
            print("ready", flush=True)
            if not matched.wait(READY_TIMEOUT):
                print("error no matching subscriber", flush=True)
                return 3
            padding = b"\xa5" * max(args.size - 8, 0)
            for seq in range(args.count):
                publisher.put(seq.to_bytes(8, "big") + padding, timestamp=session.new_timestamp())
            print(f"sent {args.count}", flush=True)
            stopped.wait()  # stay up until told: closing right away could drop the tail of the send queue
            listener.undeclare()
        elif args.role == "sub":
            received: list[int] = []
            stamps: list[zenoh.Timestamp | None] = []

            def on_sample(sample: zenoh.Sample) -> None:
                received.append(int.from_bytes(sample.payload.to_bytes()[:8], "big"))
                stamps.append(sample.timestamp)
                if len(received) == args.count:
                    in_order = received == list(range(args.count))
                    stamped = all(stamp is not None for stamp in stamps)
                    ordered = stamped and all(b >= a for a, b in itertools.pairwise(stamps))
                    print(f"received {len(received)} in_order={in_order} timestamped={stamped and ordered}", flush=True)

            session.declare_subscriber(args.key, on_sample)
            print("ready", flush=True)
            stopped.wait()
        elif args.role == "token":
            # Keep the token referenced: a LivelinessToken is undeclared when garbage
            # collected. Callback subscribers and queryables, by contrast, run in the background.
            token = session.liveliness().declare_token(args.key)
            print(f"ready {session.zid()}", flush=True)
            stopped.wait()
            token.undeclare()
        elif args.role == "queryable":

            def on_query(query: zenoh.Query) -> None:
                # `with`: the query is finalised (its "no more replies" sent) here, not whenever the garbage
                # collector gets to the Query object, so the asker's get ends as soon as the reply is in.
                with query:
                    asked = query.payload.to_bytes() if query.payload is not None else b""
                    query.reply(query.key_expr, b"echo:" + asked + b":" + str(query.parameters).encode())

            session.declare_queryable(args.key, on_query)
            print("ready", flush=True)
            stopped.wait()
    return 0


if __name__ == "__main__":
    sys.exit(_roles(sys.argv[1:]))
