"""What a Docker Swarm stack needs of the processes, without Docker (docker/stack.yaml): a world that waits for
its recorder (`--wait-recorder`, since Swarm ignores depends_on) and robots that take their id from the
environment (FALLIN_ID, which the stack sets to the task's slot, kept by a replacement task). Real processes on
127.0.0.1 and a router of the module's own."""

from __future__ import annotations

import json

from test_recording import TIMEOUT, endpoint, start_recorder
from zenoh_helpers import expect_line, fallin, fallin_child, stop

from fallin.agents.wire import Event, Keys, decode
from fallin.tools.mcap.reader import Recording

RUN = "waits"


def test_world_waits_for_its_recorder_and_robots_take_ids_from_the_environment(router_port, tmp_path):
    common = ["--scenario", "paper-a", "--profile", "ideal", "--max-time", "1", "--run", RUN]
    world = fallin_child("world", *common, "--wait-recorder", "--json", "--connect", endpoint(router_port),
                         stderr="merge")  # fmt: skip
    robots = [
        fallin_child(
            "robot", "--run", RUN, "--connect", endpoint(router_port), stderr="merge", env={"FALLIN_ID": str(i)}
        )
        for i in (4, 3, 2, 1)
    ]
    recorder = None
    try:
        expect_line(world, f"fallin world: run {RUN}: waiting for a recorder", TIMEOUT)
        for robot, rid in zip(robots, (4, 3, 2, 1), strict=True):
            robot.expect(rf"robot {rid} ready", "out", TIMEOUT)  # each took the id its environment gave
        # Every robot is alive: a world that did not wait would be running now; this one has not started.
        assert not any("started" in line for line in world.output), world.output
        recorder = start_recorder(router_port, tmp_path / "run.mcap", RUN)
        world.expect(rf"run {RUN} started", "out", TIMEOUT)
        assert recorder.wait(timeout=90) == 0
        summary = json.loads(world.expect(r"^\{", "out", TIMEOUT)[1].string)
        assert world.wait(timeout=TIMEOUT) == 1  # not converged in 1 s of simulated time
    finally:
        for proc in (*robots, world, *([recorder] if recorder else [])):
            stop(proc)
    keys = Keys(RUN)
    recording = Recording(tmp_path / "run.mcap")
    events = [decode(m.data, Event).kind for _, m in recording.messages({keys.world_events})]
    states = sum(1 for _ in recording.messages({keys.world_state}))
    assert events == ["started", "finished"] and states == summary["ticks"]  # the whole run, from its start


def test_a_bad_fallin_id_is_one_line_exit_2():
    done = fallin("robot", "--run", RUN, "--connect", "tcp/127.0.0.1:9", env={"FALLIN_ID": "three"})
    assert done.returncode == 2 and done.stderr.strip() == (
        "fallin robot: FALLIN_ID must be a robot id (an integer >= 1), got 'three'"
    )
