"""Opening a fallin process's zenoh session from its flags, and a free port for a test or a local run."""

from __future__ import annotations

import argparse
import contextlib
import socket
from collections.abc import Iterator

import zenoh

from fallin.tools.zenoh.config import clean_error, effective_settings, zenoh_config


class ZenohOpenError(RuntimeError):
    """zenoh.open failed (typically: no router at the connect endpoints, or the listen port is taken)."""


@contextlib.contextmanager
def open_session(args: argparse.Namespace, default_mode: str | None = None) -> Iterator[zenoh.Session]:
    """`with open_session(args) as session:` — zenoh.open on `zenoh_config(args)`, closed on exit. Raises
    ZenohConfigError for bad settings and ZenohOpenError when zenoh cannot open (e.g. no router)."""
    config = zenoh_config(args, default_mode=default_mode)
    try:
        session = zenoh.open(config)
    except zenoh.ZError as error:
        described = effective_settings(args, default_mode=default_mode).describe()
        raise ZenohOpenError(f"cannot open a zenoh session ({described}): {clean_error(error)}") from error
    with session:
        yield session


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (bind to port 0, read it, close)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]
