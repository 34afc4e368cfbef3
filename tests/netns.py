"""Emulated hosts for tests: Linux network namespaces on a private bridge (not a test module).

    with Lan() as lan:
        router = lan.add_host("router")          # namespace + veth pair + address 10.231.X.N/24 on the bridge
        proc = NsProcess(router, ["-m", "fallin.tools.cli", "router", "--listen", "tcp/0.0.0.0:7447"], env)
        proc.expect("stdout", "ready")
        lan.cut(robot_host); ...; lan.restore(robot_host)
    # every namespace, veth and the bridge are gone here, even after a failure

Isolation and safety:

* Each host is a namespace of its own (`fallin-test-<pid>-<lan>-<role>`), joined to a bridge that this process
  creates (`fl<pid:06x><lan:02x>br`). The names carry the creating pid, so parallel test runs never collide, and
  `sweep_stale()` removes what a killed run (dead pid) left behind.
* The bridge has no address in the root namespace and no namespace has a default route: the test subnet
  (10.231.X.0/24) exists only between the namespaces of one `Lan`, and nothing can leave it. IPv6 is switched off
  inside the namespaces, so the bridge stays quiet (no router solicitations, no multicast listener reports).
* A link is cut by setting the host's bridge-side veth down (a pulled cable: the host's end loses its carrier,
  TCP connections are not reset) and restored by setting it up again; the bridge has STP off, so the port
  forwards at once.

`unavailable()` says why namespaces cannot be made here (not Linux, not root, no `ip`, the kernel refuses), so a
test can skip with that reason.

Processes: `NsProcess` runs `ip netns exec NS python ARGV` (`ip netns exec` execs in place, so the pid is the
program's own) in a new session, reads stdout and stderr line by line in threads, and `expect()` waits for a line
with a timeout; `stop()` (zenoh_helpers.stop) signals the process group and checks it is gone.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
if str(Path(__file__).resolve().parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).resolve().parent))

from zenoh_helpers import stop  # noqa: E402

from fallin.tools.processes import supervisor as procs  # noqa: E402

NETNS_PREFIX = "fallin-test-"
LINK_PREFIX = "fl"
SUBNET_BASE = "10.231"
"""The test subnet is 10.231.X.0/24, only ever inside the namespaces and bridge of one Lan."""
IP_TIMEOUT = 15.0

_counter = itertools.count()
_LINK_RE = re.compile(r"fl([0-9a-f]{6})[0-9a-f]{2}(br|h\d\d)")
_NETNS_RE = re.compile(re.escape(NETNS_PREFIX) + r"(\d+)-")


class NetnsError(RuntimeError):
    """An `ip` command failed; the message has the command and its stderr."""


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    """Run `ip ARGS` (raises NetnsError on failure when `check`)."""
    done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=IP_TIMEOUT, check=False)
    if check and done.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)} failed ({done.returncode}): {done.stderr.strip()}")
    return done


def unavailable() -> str | None:
    """Why network namespaces cannot be used here, or None when they can (checked by making a Lan with one host
    and running a command in it)."""
    if not sys.platform.startswith("linux"):
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root (CI runs the tests as root)"
    if shutil.which("ip") is None:
        return "the `ip` command (iproute2) is not installed"
    try:
        with Lan() as lan:
            done = lan.add_host("probe").run(["true"], timeout=IP_TIMEOUT)
            if done.returncode != 0:
                return f"cannot run a command in a network namespace: {done.stderr.strip()}"
    except (NetnsError, OSError, subprocess.TimeoutExpired) as error:
        return f"cannot make network namespaces, veths and a bridge here: {error}"
    return None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_stale() -> list[str]:
    """Delete the namespaces and links of test runs whose process is gone (a run killed before its clean-up).
    Returns what was deleted. Only names of this module's patterns are touched."""
    removed = []
    listing = ip("netns", "list", check=False).stdout
    for line in listing.splitlines():
        name = line.split()[0] if line.split() else ""
        match = _NETNS_RE.match(name)
        if match and not _pid_alive(int(match.group(1))) and ip("netns", "delete", name, check=False).returncode == 0:
            removed.append(name)
    for line in ip("-o", "link", "show", check=False).stdout.splitlines():
        parts = line.split(":")
        if len(parts) < 2:
            continue
        link = parts[1].strip().split("@")[0]
        match = _LINK_RE.fullmatch(link)
        if (
            match
            and not _pid_alive(int(match.group(1), 16))
            and ip("link", "delete", link, check=False).returncode == 0
        ):
            removed.append(link)
    return removed


@dataclass
class Host:
    """One emulated host: a namespace with one interface on the Lan's bridge."""

    role: str
    netns: str
    address: str
    bridge_port: str
    """The veth end on the bridge, in the root namespace: set it down to cut the host off."""
    inner: str
    """The veth end inside the namespace, holding `address`."""

    def argv(self, argv: Sequence[str]) -> list[str]:
        """`argv` run inside this host's namespace."""
        return ["ip", "netns", "exec", self.netns, *argv]

    def run(self, argv: Sequence[str], timeout: float = 30.0, **kwargs) -> subprocess.CompletedProcess:
        """Run `argv` in this host's namespace to completion (output captured as text)."""
        return subprocess.run(self.argv(argv), capture_output=True, text=True, timeout=timeout, check=False, **kwargs)


@dataclass
class Lan:
    """A bridge and the hosts on it; a context manager that removes everything on exit (see the module doc)."""

    hosts: dict[str, Host] = field(default_factory=dict)

    def __post_init__(self) -> None:
        pid = os.getpid()
        if pid > 0xFFFFFF:
            raise NetnsError(f"pid {pid} does not fit the 15-character interface names")
        self.number = next(_counter) % 256
        self.tag = f"{LINK_PREFIX}{pid:06x}{self.number:02x}"
        self.bridge = f"{self.tag}br"
        self.subnet = f"{SUBNET_BASE}.{(pid + self.number) % 256}"
        self.netns_prefix = f"{NETNS_PREFIX}{pid}-{self.number}-"
        self._made_bridge = False

    def __enter__(self) -> Lan:
        try:
            ip("link", "add", "name", self.bridge, "type", "bridge", "stp_state", "0")
            self._made_bridge = True
            ip("link", "set", self.bridge, "up")
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def add_host(self, role: str) -> Host:
        """A new host named `role` (letters, digits, '-'), with the next address of the subnet (.2, .3, ...)."""
        if not re.fullmatch(r"[a-z0-9-]{1,20}", role) or role in self.hosts:
            raise ValueError(f"bad or duplicate host role {role!r}")
        index = len(self.hosts) + 1
        if index > 99:
            raise ValueError("at most 99 hosts on a Lan")
        host = Host(
            role=role,
            netns=f"{self.netns_prefix}{role}",
            address=f"{self.subnet}.{index + 1}",
            bridge_port=f"{self.tag}h{index:02d}",
            inner=f"{self.tag}n{index:02d}",
        )
        self.hosts[role] = host  # registered first: close() removes whatever of it exists
        ip("netns", "add", host.netns)
        ip("link", "add", host.bridge_port, "type", "veth", "peer", "name", host.inner, "netns", host.netns)
        ip("link", "set", host.bridge_port, "master", self.bridge)
        ip("link", "set", host.bridge_port, "up")
        for key in ("all", "default", "lo"):  # no IPv6 chatter on the bridge; best effort
            ip("netns", "exec", host.netns, "sysctl", "-q", "-w", f"net.ipv6.conf.{key}.disable_ipv6=1", check=False)
        ip("-n", host.netns, "link", "set", "lo", "up")
        ip("-n", host.netns, "addr", "add", f"{host.address}/24", "dev", host.inner)
        ip("-n", host.netns, "link", "set", host.inner, "up")
        return host

    def cut(self, host: Host) -> None:
        """Pull `host`'s cable: its bridge port goes down (nothing passes; no reset is sent either way)."""
        ip("link", "set", host.bridge_port, "down")

    def restore(self, host: Host) -> None:
        """Plug `host`'s cable back in."""
        ip("link", "set", host.bridge_port, "up")

    def close(self) -> None:
        """Delete every namespace, veth and the bridge of this Lan; raise NetnsError if any is left."""
        for host in self.hosts.values():
            ip("netns", "delete", host.netns, check=False)  # takes the inner veth end (and so the pair) with it
            ip("link", "delete", host.bridge_port, check=False)
        if self._made_bridge:
            ip("link", "delete", self.bridge, check=False)
        left = self.leftovers()
        if left:
            raise NetnsError(f"could not remove {', '.join(left)}")

    def leftovers(self) -> list[str]:
        """The names of this Lan's namespaces and links that still exist."""
        names = set(ip("netns", "list", check=False).stdout.split())
        left = [host.netns for host in self.hosts.values() if host.netns in names]
        links = ip("-o", "link", "show", check=False).stdout
        left += [name for name in re.findall(r"^\d+:\s+([^:@\s]+)", links, re.M) if name.startswith(self.tag)]
        return left


_STREAMS = {"stdout": "out", "stderr": "err"}


class NsProcess:
    """`python ARGV` inside `host`'s namespace (host None: in this process's namespace), with `env` (and the
    repository importable; the caller's FALLIN_* variables left out), in a new session, supervised by
    tools/processes/supervisor.py. stdout and stderr are read line by line; `expect()` waits for a line."""

    def __init__(self, host: Host | None, argv: Sequence[str], env: Mapping[str, str], name: str | None = None) -> None:
        self.host = host
        self.name = name or (host.role if host else str(argv[:3]))
        pythonpath = os.pathsep.join(filter(None, [str(REPO_ROOT), os.environ.get("PYTHONPATH")]))
        full_env = procs.child_environment(drop_prefix="FALLIN_", **{**env, "PYTHONPATH": pythonpath})
        command = [sys.executable, *argv]
        self.proc = procs.Child(
            host.argv(command) if host else command,
            python=False,
            stderr="pipe",
            cwd=REPO_ROOT,
            env=full_env,
        )

    @property
    def pid(self) -> int:
        return self.proc.pid

    def expect(self, stream: str, pattern: str, timeout: float) -> tuple[float, re.Match]:
        """The next line on `stream` ("stdout"/"stderr") matching the regex `pattern` (re.search), and the
        monotonic time it was read; AssertionError after `timeout` seconds or at the end of the stream."""
        try:
            return self.proc.expect(pattern, _STREAMS[stream], timeout)
        except procs.ProcessError as error:
            raise AssertionError(f"{self.name}: {error}") from None

    def drain(self, stream: str) -> list[str]:
        """Every line read so far (does not block)."""
        return list(self.proc.streams[_STREAMS[stream]].lines)

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout=timeout)

    def rest(self, stream: str, timeout: float = 10.0) -> list[str]:
        """Every line of `stream` up to its end (after the process exited)."""
        return self.proc.rest(_STREAMS[stream], timeout)

    def tail(self, n: int = 15) -> str:
        out = self.drain("stdout")[-n:]
        err = self.drain("stderr")[-n:]
        return f"stdout tail {out}; stderr tail {err}"

    def stop(self, timeout: float = 10.0, sig: int = signal.SIGINT) -> int:
        """Signal the process group, wait, SIGKILL what lingers; assert nothing of it is left."""
        return stop(self.proc, timeout=timeout, sig=sig)


def stop_all(processes: Sequence[NsProcess]) -> list[str]:
    """Stop every process still running (each checked gone); the problems found, as text."""
    problems = []
    for proc in processes:
        if proc.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGINT)
    for proc in processes:
        try:
            stop(proc.proc)
        except AssertionError as error:
            problems.append(f"{proc.name}: {error}")
    return problems


# --- the probe, run in a namespace: `python tests/netns.py probe --run R [zenoh flags]` -------------------------


def _probe(argv: list[str]) -> int:
    """Print `ready`, then `tick N` for every world state whose tick is a multiple of --every, and
    `event KIND ROBOT TICK` for every event of the run, until the run's "finished" event or a signal."""
    import argparse

    sys.path.insert(0, str(REPO_ROOT))
    from fallin.agents.wire import Event, Keys, WorldState, decode
    from fallin.tools.zenoh.config import add_zenoh_arguments
    from fallin.tools.zenoh.session import open_session
    from fallin.tools.zenoh.signals import stop_on_signals

    parser = argparse.ArgumentParser(prog="netns.py probe")
    parser.add_argument("role", choices=("probe",))
    parser.add_argument("--run", required=True)
    parser.add_argument("--every", type=int, default=10)
    add_zenoh_arguments(parser)
    args = parser.parse_args(argv)
    keys = Keys(args.run)
    out_lock = threading.Lock()

    def say(text: str) -> None:
        with out_lock:
            sys.stdout.write(text + "\n")
            sys.stdout.flush()

    with stop_on_signals() as stopped, open_session(args) as session:

        def on_state(sample) -> None:
            state = decode(sample.payload.to_bytes(), WorldState)
            if state.tick % args.every == 0:
                say(f"tick {state.tick}")

        def on_event(sample) -> None:
            event = decode(sample.payload.to_bytes(), Event)
            say(f"event {event.kind} {event.robot} {event.tick}")
            if event.kind == "finished":
                stopped.set()

        subscribers = [
            session.declare_subscriber(keys.world_state, on_state),
            session.declare_subscriber(keys.world_events, on_event),
        ]
        say("ready")
        stopped.wait()
        for subscriber in subscribers:
            subscriber.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(_probe(sys.argv[1:]))
