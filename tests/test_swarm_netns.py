"""The compose swarm, emulated without Docker: router, recorder, world and robots, each in a network namespace of
its own with its own address on a bridge this test creates (tests/netns.py), started with the commands and the
environment that docker/compose.yaml and docker/.env give them.

Translation from compose: the service name `router` in an endpoint becomes the router namespace's address; a
container path under a mounted volume (/data, /etc/fallin) becomes a directory under tmp_path, and a path in a
container's own filesystem (/tmp/..., such as the robots' id file) one under tmp_path for that replica alone; the
robot service becomes ROBOTS identical processes (no id: each claims one from the world); services start in
depends_on order,
each once the one before it is ready and its healthcheck (run inside its namespace) passes. Only the run's
parameters are overridden (a quick scenario and a run name of its own).

Then: the run sorts and converges, the recording is complete, and the result equals `fallin sim` float for float.
The link-cut test pulls one robot's cable mid-run (its bridge port down): with a 1 s zenoh lease (set through the
compose's per-role ZENOH_CONFIG variables) the world reports the robot lost about a second later and holds its body
still; once the cable is back the robot rejoins and the run still ends sorted.

Skipped, with the reason, where namespaces cannot be made (not root, no `ip`).
"""

from __future__ import annotations

import json
import os
import re
import secrets
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import netns
import pytest
from netns import Lan, NsProcess, stop_all

_why_not = netns.unavailable()
pytestmark = pytest.mark.skipif(_why_not is not None, reason=str(_why_not))

yaml = pytest.importorskip("yaml", reason="pyyaml parses docker/compose.yaml (pip install -e '.[test]')")

from test_compose import command_argv, environment, healthcheck_argv, resolved_compose, start_order  # noqa: E402
from zenoh_helpers import FALLIN, fallin  # noqa: E402

from fallin.agents.wire import Event, Keys, WorldState, decode  # noqa: E402
from fallin.tools.mcap.reader import Recording  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
# A quick run that converges: paper-a's four lifelike robots, seed 1, about 240 ticks of 0.1 s (checked with
# `fallin sim --scenario paper-a --profile lifelike --robots 4 --seed 1`).
RUN_PARAMETERS = {"SCENARIO": "paper-a", "PROFILE": "lifelike", "SEED": "1", "ROBOTS": "4", "CLOCK": "lockstep"}
LEASE_MS = 1000
"""The zenoh lease of the link-cut test: a silent link is declared dead after this long."""
START_TIMEOUT = 60.0
RUN_TIMEOUT = 120.0


@pytest.fixture(autouse=True, scope="module")
def _no_leftovers_from_killed_runs():
    netns.sweep_stale()


class Swarm:
    """The compose services as processes in namespaces (see the module docstring)."""

    def __init__(self, lan: Lan, tmp_path: Path, overrides: dict[str, str]) -> None:
        self.lan = lan
        self.tmp_path = tmp_path
        self.compose = resolved_compose(overrides)
        self.services = self.compose["services"]
        self.run = overrides["RUN"]
        self.robots_wanted = int(str(self.services["robot"]["deploy"]["replicas"]))
        self.mounts: dict[str, Path] = {}
        for service in self.services.values():
            for volume in service.get("volumes", []):
                _, target, *_ = f"{volume}:".split(":")
                if target and target not in self.mounts:
                    self.mounts[target] = tmp_path / target.strip("/").replace("/", "-")
                    self.mounts[target].mkdir(exist_ok=True)
        self.hosts: dict[str, netns.Host] = {}
        self.procs: list[NsProcess] = []
        self.robots: list[NsProcess] = []
        self.robot_hosts: dict[int, netns.Host] = {}

    # translation
    def host_path(self, container_path: str) -> Path:
        for target, directory in self.mounts.items():
            if container_path == target or container_path.startswith(target.rstrip("/") + "/"):
                return directory / container_path[len(target) :].lstrip("/")
        raise AssertionError(f"{container_path} is on no volume of the compose file")

    def translate(self, value: str, container: str = "") -> str:
        """A command argument or variable as seen outside the containers: service names in endpoints become
        addresses, container paths on volumes become tmp_path paths, and /tmp/... a path of `container`'s own."""
        for name, host in self.hosts.items():
            value = re.sub(rf"^(tcp|tls|udp|quic)/{re.escape(name)}:", rf"\1/{host.address}:", value)
        for target in self.mounts:
            if value == target or value.startswith(target.rstrip("/") + "/"):
                return str(self.host_path(value))
        if value.startswith("/tmp/"):
            own = self.tmp_path / f"container-{container}"
            own.mkdir(exist_ok=True)
            return str(own / value.removeprefix("/tmp/"))
        return value

    def argv(self, name: str, container: str = "") -> list[str]:
        arguments = command_argv(self.services[name])
        return [*FALLIN, *(self.translate(arg, container or name) for arg in arguments)]

    def env(self, name: str) -> dict[str, str]:
        return {key: self.translate(value) for key, value in environment(self.services[name]).items()}

    def healthcheck(self, name: str, host: netns.Host) -> None:
        argv = [self.translate(arg) for arg in healthcheck_argv(self.services[name])]
        argv = [sys.executable if arg == "python" else arg for arg in argv]
        done = host.run(argv, timeout=30)
        assert done.returncode == 0, f"{name}'s healthcheck {argv} failed: {done.stderr.strip()}"

    # the run
    def start(self, before_robots: Callable[[], None] | None = None) -> None:
        """Start the services in depends_on order; `before_robots` runs once the world waits for its robots."""
        order = start_order(self.compose)
        assert order == ["router", "recorder", "world", "robot"]
        self.hosts["router"] = self.lan.add_host("router")  # first: the others' endpoints name its address
        for name in order[1:-1]:
            self.hosts[name] = self.lan.add_host(name)
        robot_hosts = [self.lan.add_host(f"robot-{i}") for i in range(1, self.robots_wanted + 1)]

        router = self._spawn("router", self.hosts["router"])
        router.expect("stdout", r"^ready ", START_TIMEOUT)
        self.healthcheck("router", self.hosts["router"])
        recorder = self._spawn("recorder", self.hosts["recorder"])
        recorder.expect("stderr", r"fallin record: ready", START_TIMEOUT)
        self.healthcheck("recorder", self.hosts["recorder"])
        self.world = self._spawn("world", self.hosts["world"])
        self.world.expect("stderr", rf"run {re.escape(self.run)}: waiting for robots", START_TIMEOUT)
        self.recorder = recorder
        if before_robots is not None:
            before_robots()
        for index, host in enumerate(robot_hosts, 1):
            proc = NsProcess(
                host, self.argv("robot", f"robot-{index}"), self.env("robot"), name=f"robot replica {index}"
            )
            self.procs.append(proc)
            self.robots.append(proc)
        for proc in self.robots:
            _, match = proc.expect("stderr", r"robot (\d+) ready", START_TIMEOUT)
            self.robot_hosts[int(match.group(1))] = proc.host
        assert sorted(self.robot_hosts) == list(range(1, self.robots_wanted + 1)), "each replica claims its own id"
        self.world.expect("stderr", rf"run {re.escape(self.run)} started", START_TIMEOUT)

    def _spawn(self, name: str, host: netns.Host) -> NsProcess:
        proc = NsProcess(host, self.argv(name), self.env(name), name=name)
        self.procs.append(proc)
        return proc

    def finish(self) -> dict[str, Any]:
        """Wait for the world's JSON summary and for the world, the robots and the recorder to exit 0."""
        _, match = self.world.expect("stdout", r"^\{", RUN_TIMEOUT)
        summary = json.loads(match.string)
        assert self.world.wait(30) == 0, self.world.tail()
        for proc in self.robots:
            assert proc.wait(30) == 0, f"{proc.name}: {proc.tail()}"
        assert self.recorder.wait(30) == 0, self.recorder.tail()
        return summary

    def close(self) -> list[str]:
        return stop_all(self.procs)


def _fallin_json(*argv: str) -> dict[str, Any]:
    done = fallin(*argv)
    assert done.returncode == 0, f"fallin {' '.join(argv)}: {done.returncode} {done.stderr[-2000:]}"
    return json.loads(done.stdout)


def _check_recording(
    swarm: Swarm, summary: dict[str, Any], cut_off: tuple[int, ...] = ()
) -> tuple[list[WorldState], list[Event]]:
    """`fallin info` and `fallin analyze` on the recording, and its world states and events. A robot in `cut_off`
    may have missed the observations the world sent while its cable was out (and so answered fewer)."""
    path = swarm.host_path(command_argv(swarm.services["recorder"])[1])
    info = _fallin_json("info", str(path), "--json")
    assert info["complete"] and info["finalized"] and info["run"] == swarm.run, info["status"]
    assert info["metadata"]["ended"] == "finished" and info["metadata"]["missed"] == "0"
    counts = {channel["topic"]: channel["count"] for channel in info["channels"]}
    keys = Keys(swarm.run)
    assert counts[keys.world_state] == summary["ticks"], counts
    for rid in range(1, swarm.robots_wanted + 1):
        assert counts[keys.cmd(rid)] == counts[keys.status(rid)], counts
        if rid in cut_off:
            assert 0 <= counts[keys.obs(rid)] - counts[keys.cmd(rid)] <= 5, counts
        else:
            assert counts[keys.cmd(rid)] == counts[keys.obs(rid)], counts
    (analysis,) = _fallin_json("analyze", str(path), "--json")["runs"]
    assert analysis["sorted"] and analysis["converged"] and analysis["ticks"] == summary["ticks"], analysis
    states, events = [], []
    for channel, message in Recording(path).messages():
        if channel.topic == keys.world_state:
            states.append(decode(message.data, WorldState))
        elif channel.topic == keys.world_events:
            events.append(decode(message.data, Event))
    assert [state.tick for state in states] == list(range(1, summary["ticks"] + 1))
    return states, events


@pytest.fixture
def lan():
    with Lan() as made:
        yield made
    assert not made.leftovers()


def _overrides(**extra: str) -> dict[str, str]:
    return {**RUN_PARAMETERS, "RUN": f"netns-{os.getpid()}-{secrets.token_hex(3)}", **extra}


def test_compose_swarm_sorts_and_records_as_fallin_sim(lan, tmp_path):
    swarm = Swarm(lan, tmp_path, _overrides())
    try:
        swarm.start()
        summary = swarm.finish()
    finally:
        problems = swarm.close()
    assert not problems, problems
    assert summary["sorted"] and summary["converged"], summary
    assert summary["run"] == swarm.run and summary["rejected_total"] == 0 and summary["robots_lost"] == 0
    _, events = _check_recording(swarm, summary)
    assert [event.kind for event in events] == ["started", "converged", "finished"]
    args = RUN_PARAMETERS
    alone = _fallin_json(
        "sim", "--scenario", args["SCENARIO"], "--profile", args["PROFILE"], "--seed", args["SEED"],
        "--robots", args["ROBOTS"], "--json",
    )  # fmt: skip
    assert summary["ticks"] == alone["ticks"]
    assert [(r["x"], r["y"]) for r in summary["robots"]] == [(r["x"], r["y"]) for r in alone["robots"]]


def test_cut_link_robot_lost_held_still_then_rejoins(lan, tmp_path, record_property):
    roles = ("ROUTER", "WORLD", "RECORDER", "ROBOT")
    configs = {f"{role}_ZENOH_CONFIG": "/etc/fallin/lease.json5" for role in roles}
    swarm = Swarm(lan, tmp_path, _overrides(**configs))
    swarm.host_path("/etc/fallin/lease.json5").write_text(
        "// the link-cut test: a silent link is dead after 1 s; reconnect attempts every 0.1-0.5 s\n"
        f"{{ transport: {{ link: {{ tx: {{ lease: {LEASE_MS}, keep_alive: 4 }} }} }},\n"
        "  connect: { retry: { period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2 } } }\n",
        encoding="utf-8",
    )
    victim = 3
    probes: list[NsProcess] = []

    def start_probe() -> None:  # a client that prints the ticks, to cut the cable mid-run
        argv = ["tests/netns.py", "probe", "--run", swarm.run, "--every", "10"]
        probes.append(NsProcess(lan.add_host("probe"), argv, swarm.env("world"), "probe"))
        swarm.procs.append(probes[0])
        probes[0].expect("stdout", "^ready", START_TIMEOUT)

    try:
        swarm.start(before_robots=start_probe)
        (probe,) = probes
        probe.expect("stdout", r"^tick 60$", RUN_TIMEOUT)  # a quarter into the run
        cut_at = time.monotonic()
        lan.cut(swarm.robot_hosts[victim])
        lost_at, lost = swarm.world.expect("stderr", rf"robot {victim} lost at t=([\d.]+) s \(tick (\d+)\)", 20)
        lan.restore(swarm.robot_hosts[victim])
        restored_at = time.monotonic()
        joined_at, joined = swarm.world.expect("stderr", rf"robot {victim} joined at t=([\d.]+) s \(tick (\d+)\)", 20)
        summary = swarm.finish()
        assert probe.wait(30) == 0
    finally:
        problems = swarm.close()
    assert not problems, problems
    detection, rejoin = lost_at - cut_at, joined_at - restored_at
    record_property("link_cut_detection_s", round(detection, 3))
    record_property("rejoin_after_restore_s", round(rejoin, 3))
    print(f"lease {LEASE_MS} ms: robot {victim} lost {detection:.3f} s after the cut, rejoined {rejoin:.3f} s after")
    assert LEASE_MS / 1000 * 0.5 < detection < LEASE_MS / 1000 * 3, detection
    assert rejoin < 10
    assert summary["sorted"] and summary["converged"], summary
    assert summary["robots_lost"] == 1 and summary["robots_joined"] == 1, summary

    states, events = _check_recording(swarm, summary, cut_off=(victim,))
    kinds = [(event.kind, event.robot) for event in events]
    assert kinds == [("started", None), ("robot_lost", victim), ("robot_joined", victim), ("converged", None),
                     ("finished", None)]  # fmt: skip
    lost_tick, joined_tick = int(lost.group(2)), int(joined.group(2))
    assert events[1].tick == lost_tick and events[2].tick == joined_tick and lost_tick < joined_tick
    # While lost, the body is held still where it was: inactive, not moving, same pose.
    held = [
        next(r for r in state.robots if r.id == victim) for state in states if lost_tick < state.tick <= joined_tick
    ]
    assert held, "the robot was lost for no tick at all"
    assert all(not r.active and r.vx == r.vy == r.omega == 0.0 for r in held)
    assert len({(r.x, r.y, r.heading) for r in held}) == 1
    after = [next(r for r in state.robots if r.id == victim) for state in states if state.tick > joined_tick + 1]
    assert after and all(r.active for r in after)
    assert any((r.x, r.y) != (held[0].x, held[0].y) for r in after), "the rejoined robot never moved again"
