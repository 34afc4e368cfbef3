"""The processes of a one-machine run (`fallin run`): a zenoh router on a free 127.0.0.1 port, the world, one
process per robot and, if asked, the recorder and the live view, all `python -m fallin.tools.cli ...` children in one
new process group. `Orchestra.play` starts them in order and waits for the world; `close` stops them in order
(world, robots, router), killing whatever lingers past a grace period, so nothing is left behind.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import threading
import time

from fallin.tools.processes.supervisor import READY, Child, child_environment, speaker
from fallin.tools.zenoh.config import ENV_CONNECT, ENV_LISTEN, ENV_MODE, ENV_ZENOH_CONFIG
from fallin.tools.zenoh.session import free_port
from fallin.world import scenario as scenarios

ROUTER_READY_TIMEOUT = 20.0
ROUTER_ATTEMPTS = 3
WORLD_GRACE = 10.0
"""Seconds the world gets to finish after SIGINT before it is killed."""
ROBOT_GRACE = 10.0
"""Seconds the robots get to leave after the world ended (they leave on its "finished" event) before SIGINT."""
STOP_GRACE = 5.0
"""Seconds a process gets after SIGINT before SIGKILL."""
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""One BLAS thread each unless the environment says otherwise: the run's processes already outnumber the cores,
and the world's small matrices gain nothing from more."""


say = speaker("run")


class Orchestra:
    """The processes of one run, started and stopped in order."""

    def __init__(
        self, args: argparse.Namespace, scenario: scenarios.Scenario, name: str, stop: threading.Event
    ) -> None:
        self.args = args
        self.scenario = scenario
        self.ids = tuple(sorted(spec.id for spec in scenario.robots))
        self.name = name
        self.stop = stop
        self.pgid = 0  # the router leads the group; the others join it
        self.router: Child | None = None
        self.world: Child | None = None
        self.robots: dict[int, Child] = {}
        self.recorder: Child | None = None
        self.view: Child | None = None
        self.endpoint = ""

    def _spawn(self, argv: list[str], stdout: str | int | None = None, **streams) -> Child:
        return Child(
            ["-m", "fallin.tools.cli", *argv],
            stdout=stdout,
            group=self.pgid,
            env=_child_environment(),
            die_with_parent=True,
            **streams,
        )

    def _start_router(self) -> bool:
        for _ in range(ROUTER_ATTEMPTS):
            self.endpoint = f"tcp/127.0.0.1:{free_port()}"
            self.pgid = 0
            self.router = self._spawn(["router", "--listen", self.endpoint], stdout="pipe")
            self.pgid = self.router.pid
            if self.router.ready("out", ROUTER_READY_TIMEOUT, self.stop):
                return True
            if self.stop.is_set():
                return False
            _stop(self.router, "router")  # it failed (e.g. the port was taken meanwhile): another port
        say("the zenoh router did not start")
        return False

    def _start_helper(self, argv: list[str], what: str, ready_on: str) -> Child | None:
        """Start `argv` and wait for its ready line on its std`ready_on` ("out" or "err"); None if it did not get
        ready. All its output goes to our stderr: stdout carries only the world's summary."""
        if ready_on == "out":
            proc = self._spawn(argv, stdout="pipe")
        else:
            proc = self._spawn(argv, stdout=sys.stderr.fileno(), stderr="pipe", echo_err=sys.stderr)
        line = proc.wait_for(READY, ready_on, ROUTER_READY_TIMEOUT, self.stop)
        if line is not None and proc.poll() is None:
            if ready_on == "out":
                say(line.string)
            return proc
        if not self.stop.is_set():
            say(f"the {what} did not start (status {proc.poll()})")
        _stop(proc, what)
        return None

    def _start_recorder(self) -> bool:
        """`fallin record OUT --run NAME` on the run's router, once it is subscribed (its ready line). It ends by
        itself on the world's "finished" event."""
        sc = self.scenario
        argv = ["record", self.args.record, "--run", self.name, "--connect", self.endpoint]
        if self.args.force:
            argv.append("--force")
        for key, value in (("scenario", sc.name), ("profile", sc.profile.name), ("seed", sc.seed)):
            argv += ["--metadata", f"{key}={value}"]
        self.recorder = self._start_helper(argv, "recorder", ready_on="err")
        return self.recorder is not None

    def _start_view(self) -> bool:
        """`fallin view --run NAME` on the run's router, once it serves (its ready line names the address)."""
        argv = ["view", "--run", self.name, "--connect", self.endpoint, "--port", str(self.args.view_port)]
        self.view = self._start_helper(argv, "view", ready_on="out")
        return self.view is not None

    def _world_argv(self) -> list[str]:
        a = self.args
        argv = ["world", "--scenario", a.scenario, "--run", self.name, "--connect", self.endpoint]
        for flag, value in (
            ("--profile", a.profile),
            ("--robots", a.robots),
            ("--seed", a.seed),
            ("--max-time", a.max_time),
            ("--controller", a.controller),
            ("--stats", a.stats),
        ):
            if value is not None:
                argv += [flag, str(value)]
        argv += ["--clock", a.clock, "--rate", repr(a.rate), "--start-timeout", repr(a.start_timeout)]
        argv += ["--command-timeout", repr(a.command_timeout), "--deadman", repr(a.deadman)]
        for flag, on in (("--json", a.json), ("--force", a.force)):
            if on:
                argv.append(flag)
        return argv

    def play(self) -> int:
        """Start everything, wait for the world, stop everything. The exit status."""
        if not self._start_router():
            return 0 if self.stop.is_set() else 1
        if self.args.record and not self._start_recorder():
            return 0 if self.stop.is_set() else 1
        if self.args.view and not self._start_view():
            return 0 if self.stop.is_set() else 1
        if self.stop.is_set():
            return 0
        try:
            self.world = self._spawn(self._world_argv())
            # A robot asks for its claim as long as the world waits for the robots: starting hundreds of
            # processes on 2 cores can keep the world from answering for longer than the robot's default 30 s.
            claim = ["--claim-timeout", repr(max(self.args.start_timeout, 30.0))]
            for rid in self.ids:
                argv = ["robot", "--run", self.name, "--id", str(rid), "--connect", self.endpoint, *claim]
                self.robots[rid] = self._spawn(argv)
                _yield_to_the_world(self.robots[rid].pid)
        except OSError as error:  # e.g. the router (the group's leader) died: no group to join
            say(f"cannot start the run's processes: {error}")
            return 1
        pids = ", ".join(f"{rid}:{proc.pid}" for rid, proc in self.robots.items())
        say(
            f"run {self.name} on {self.endpoint}: router pid {self.router.pid}, world pid {self.world.pid}, "
            f"robot pids {pids}"
        )
        wake = threading.Event()
        threading.Thread(target=lambda: (self.world.wait(), wake.set()), name="fallin-run-world", daemon=True).start()
        threading.Thread(target=lambda: (self.stop.wait(), wake.set()), name="fallin-run-stop", daemon=True).start()
        wake.wait()
        if self.stop.is_set() and self.world.poll() is None:
            _stop(self.world, "world", grace=WORLD_GRACE)
            return 0
        status = self.world.wait()
        if self.stop.is_set():
            return 0
        if status < 0:
            say(f"the world was killed by signal {-status}")
            status = 1
        deadline = time.monotonic() + ROBOT_GRACE
        for proc in self.robots.values():  # they leave on the world's "finished" event
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=max(deadline - time.monotonic(), 0.0))
            if self.stop.is_set():
                break
        return 0 if self.stop.is_set() else status

    def close(self) -> None:
        """Stop whatever is still running: the world, the robots, then the router; kill what lingers."""
        if self.world is not None and self.world.poll() is None:
            _stop(self.world, "world", grace=WORLD_GRACE)
        for proc in self.robots.values():  # all at once: they leave in parallel
            proc.send(signal.SIGINT)
        for rid, proc in self.robots.items():
            _stop(proc, f"robot {rid}")
        if self.recorder is not None:  # it leaves on "finished"; SIGINT makes it close the file all the same
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.recorder.wait(timeout=0 if self.stop.is_set() else STOP_GRACE)
            _stop(self.recorder, "recorder", grace=WORLD_GRACE)
        if self.view is not None:
            _stop(self.view, "view")
        if self.router is not None:
            _stop(self.router, "router")
        if self.pgid:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.pgid, signal.SIGKILL)  # anything of the group still there (nothing, normally)


def _child_environment() -> dict[str, str]:
    """Ours, minus the zenoh settings of the environment: a run is self-contained on 127.0.0.1 (a FALLIN_LISTEN
    meant for one process would have them all listen on one port, a FALLIN_MODE=peer would bypass the router)."""
    blas = {name: "1" for name in BLAS_THREADS if name not in os.environ}
    return child_environment(drop=(ENV_CONNECT, ENV_LISTEN, ENV_MODE, ENV_ZENOH_CONFIG), **blas)


def _stop(proc: Child, what: str, grace: float = STOP_GRACE) -> int:
    """SIGINT `proc` alone (if it runs), SIGKILL it if it is still there after `grace` seconds. Its exit status."""
    status, killed = proc.stop(grace)
    if killed:
        say(f"{what} (pid {proc.pid}) ignored SIGINT for {grace:g} s: killed")
    return status


ROBOT_NICENESS = 5
"""How much lower the robots' CPU priority is than the router's and the world's. Starting hundreds of robot
processes on 2 cores (about a second of CPU each) otherwise starves the world of the CPU its zenoh session needs
to keep its link: the router drops it, its liveliness token goes, and robots that see it gone for WORLD_GRACE give
up (10% of them at 300 robots, seen in CI)."""


def _yield_to_the_world(pid: int) -> None:
    """Lower a robot process's priority below the world's (after it started: no code runs between fork and exec)."""
    with contextlib.suppress(AttributeError, OSError):  # not POSIX, or the process is gone: the default priority
        os.setpriority(os.PRIO_PROCESS, pid, ROBOT_NICENESS)
