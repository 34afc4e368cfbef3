"""The live view: `fallin view` (and `fallin run --view`) served to a plain Foxglove WebSocket client.

Real processes over 127.0.0.1 on ports the test picks: `fallin run` with its router, world and robots, or a router
of our own with `fallin view` and `fallin replay`. The client (tests/foxglove_client.py) speaks the protocol
itself and decodes the SDK's protobuf SceneUpdates with the schema the channel advertises. What the scene shows is
checked against the run's own world states, from a recording of the same run. Waits are on lines, process exits
and received messages, never sleeps. The `processes` fixture fails a test that leaves any process behind.
"""

from __future__ import annotations

import math
import signal
import socket
from pathlib import Path

import foxglove
import pytest
from foxglove_client import FoxgloveClient, Received, protobuf_decoder
from mcap.reader import make_reader
from test_distributed import (  # noqa: F401 - processes: a fixture
    Proc,
    converging,
    final_positions,
    processes,
    stop,
)

from fallin.agents import wire
from fallin.agents.wire import Keys, WorldState
from fallin.tools.foxglove.liveview import LiveView, log_topic
from fallin.tools.foxglove.scene import scene_topic
from fallin.tools.mcap.reader import Recording
from fallin.tools.zenoh.session import free_port

BODY = (0.6, 0.3)
"""A footprint no built-in profile has, so that a box of this size can only come from the scenario."""
SCENARIO = """\
name = "view-test"
description = "paper-a with an unusual body, for the live view's tests"
profile = "lifelike"
max_time = 900
robots = [{{ id = 1, x = 2.0 }}, {{ id = 2, x = 6.0 }}, {{ id = 3, x = 1.0 }}{extra}]

[body]
length = {length}
width = {width}
"""


def scenario_file(tmp_path: Path, body: tuple[float, float] = BODY, robots: int = 3) -> Path:
    extra = ", { id = 4, x = 3.0 }" if robots == 4 else ""
    path = tmp_path / f"view-{robots}-{body[0]}.toml"
    path.write_text(SCENARIO.format(extra=extra, length=body[0], width=body[1]))
    return path


def address(proc: Proc, stream: str) -> str:
    """The ws:// address of the view's ready line (stdout of `fallin view`, stderr of `fallin run --view`)."""
    return proc.expect(r"fallin view: ready (ws://\S+) run \S+", stream=stream, timeout=60).group(1)


def boxes(item: Received) -> dict[int, tuple[float, float, float, float]]:
    """Robot id -> (x, y, length, width) of each box in a received scene."""
    out = {}
    for entity in item.message.entities:
        if entity.id.startswith("robot/"):
            (cube,) = entity.cubes
            out[int(entity.id.split("/")[1])] = (cube.pose.position.x, cube.pose.position.y, cube.size.x, cube.size.y)
    return out


def tick(item: Received) -> int:
    entity = next(e for e in item.message.entities if e.id.startswith("robot/"))
    return int({kv.key: kv.value for kv in entity.metadata}["tick"])


def recorded_states(path: Path, run: str) -> dict[int, WorldState]:
    """Tick -> world state, as recorded."""
    messages = Recording(path).messages({Keys(run).world_state})
    states = (wire.decode(message.data, WorldState) for _, message in messages)
    return {state.tick: state for state in states}


def test_live_view_relays_valid_messages_draws_the_latest_state_and_counts_the_bad(tmp_path):
    keys, out = Keys("unit"), tmp_path / "sink.mcap"
    context = foxglove.Context()
    with foxglove.open_mcap(out, context=context):  # the SDK's own MCAP sink on the view's channels
        view = LiveView("unit", context, scene_rate=10.0)
        robots = (wire.RobotTruth(1, 1.0, 0.1, 0.0, 0, 0, 0), wire.RobotTruth(2, 2.0, -0.1, 0.0, 0, 0, 0))
        detail = {"robots": [1, 2], "body": {"length": BODY[0], "width": BODY[1]}, "y0": 0.0}
        good = wire.encode(WorldState(7, 0.7, robots))
        feed = [
            (keys.world_events, wire.encode(wire.Event("started", 0, 0.0, detail=detail))),
            (keys.world_state, b'{"v": 1, "type": "world_state", "tick": -1}'),  # breaks the contract
            (keys.world_state, wire.encode(WorldState(6, 0.6, robots))),
            (keys.world_state, good),  # the latest: the one drawn
            (keys.obs(1), wire.encode(wire.Observation(1, 7, 0.7, 0.1, 0.0, (wire.Fiducial(2, 1.0, 0.0),)))),
            (keys.status(1), wire.encode(wire.Status(1, 7, "first", "sort", (2,)))),
            (keys.status(2), b"not json"),
        ]
        for key, payload in feed:
            view.on_message(key, payload, 1_000_000_000)
        assert view.draw_pending() and not view.draw_pending()
    assert dict(view.rejected) == {"world_state": 1, "status": 1}
    with open(out, "rb") as stream:
        reader = make_reader(stream)
        by_topic: dict[str, list] = {}
        for schema, channel, message in reader.iter_messages():
            by_topic.setdefault(channel.topic, []).append((schema, message))
    assert [m.data for _, m in by_topic[keys.world_state]] == [feed[2][1], good]  # the bad one not passed on
    assert len(by_topic[keys.status(1)]) == 1 and keys.status(2) not in by_topic
    ((schema, message),) = by_topic[scene_topic("unit")]
    update = protobuf_decoder(schema.name, schema.data)(message.data)
    shown = {e.id: (e.cubes[0].pose.position.x, e.cubes[0].size.x, len(e.lines)) for e in update.entities if e.cubes}
    assert shown == {"robot/1": (1.0, BODY[0], 1), "robot/2": (2.0, BODY[0], 0)}  # robot 1 sees robot 2
    logged = [protobuf_decoder(s.name, s.data)(m.data).message for s, m in by_topic[log_topic("unit")]]
    assert logged[0].startswith("started") and any("-> sort" in line for line in logged)
    assert sum("rejected" in line for line in logged) == 2


def test_view_draws_a_live_run_as_its_world_states_say(processes, tmp_path):  # noqa: F811
    run_name, port, record = "live-view", free_port(), tmp_path / "live.mcap"
    run = processes.start(
        "run", "--scenario", str(scenario_file(tmp_path)), "--run", run_name, "--clock", "realtime", "--rate", "2",
        "--max-time", "8", "--record", str(record), "--view", "--view-port", str(port),
    )  # fmt: skip
    client = FoxgloveClient(address(run, "err"))
    try:
        assert client.subprotocol == "foxglove.sdk.v1"
        topic = scene_topic(run_name)
        channel = client.subscribe(topic)
        assert (channel["schemaName"], channel["encoding"]) == ("foxglove.SceneUpdate", "protobuf")
        events = client.subscribe(Keys(run_name).world_events)
        assert events["encoding"] == "json" and events["schemaName"] == "fallin.event"
        client.wait(lambda: any(m.message["kind"] == "finished" for m in client.messages(events["topic"])), "finished")
        assert run.finish() in (0, 1), run.err[-20:]
        states = recorded_states(record, run_name)
        end = max(states)
        client.wait(lambda: client.messages(topic) and tick(client.messages(topic)[-1]) == end, "the last state")
        scenes = client.messages(topic)
    finally:
        client.close()
    assert len(scenes) >= 5 and end >= 70
    for scene in scenes:  # each box where the world state of its tick has the robot, of the scenario's size
        state = states[tick(scene)]
        assert boxes(scene) == {r.id: (r.x, r.y, *BODY) for r in state.robots}
    first, last = boxes(scenes[0]), boxes(scenes[-1])
    assert max(math.dist(first[i][:2], last[i][:2]) for i in first) > 0.1  # the boxes moved
    sensing = [e for s in scenes for e in s.message.entities if e.id.startswith("robot/") and e.lines]
    assert sensing, "no scene showed a line of sight or a laser return"


def test_view_follows_replays_into_its_run_name(processes, tmp_path):  # noqa: F811
    recordings = []
    for name, robots, body in (("first", 4, BODY), ("second", 3, (0.5, 0.25))):
        path = tmp_path / f"{name}.mcap"
        scenario = scenario_file(tmp_path, body, robots)
        sim = processes.start("sim", "--scenario", str(scenario), "--max-time", "6", "--record", str(path))
        assert sim.finish() in (0, 1)
        recordings.append((path, robots, body))
    router, endpoint = processes.router()
    view = processes.start("view", "--run", "watched", "--connect", endpoint, "--port", str(free_port()))
    client = FoxgloveClient(address(view, "out"))  # before any run of that name exists
    try:
        topic = scene_topic("watched")
        client.subscribe(topic)
        for path, _robots, body in recordings:
            final = recorded_states(path, "sim")
            final = final[max(final)]
            replay = processes.start("replay", str(path), "--run", "watched", "--rate", "5", "--connect", endpoint)
            assert replay.finish() == 0, replay.err[-10:]
            client.wait(lambda f=final: client.messages(topic) and tick(client.messages(topic)[-1]) == f.tick, "end")
            last = client.messages(topic)[-1]
            assert boxes(last) == {r.id: (r.x, r.y, *body) for r in final.robots}  # the recorded final positions
        # the second run has no robot 4: its first scene deleted the first run's
        assert [[d.id for d in m.message.deletions] for m in client.messages(topic) if m.message.deletions] == [
            ["robot/4"]
        ]
    finally:
        client.close()
    assert stop(view) == 0
    assert view.finish() == 0 and any("scenes drawn" in line for line in view.err)
    assert stop(router) == 0


def test_a_client_that_vanishes_does_not_disturb_the_run(processes):  # noqa: F811
    case = converging("lifelike", 4, min_ticks=300)
    run = processes.start("run", *case.args(), "--json", "--view", "--view-port", str(free_port()))
    url = address(run, "err")
    leaver, stayer = FoxgloveClient(url), FoxgloveClient(url)
    topic = scene_topic(run.expect(r"fallin run: run (\S+) on ").group(1))
    try:
        for client in (leaver, stayer):
            client.subscribe(topic)
        leaver.wait(lambda: leaver.messages(topic), "a first scene")
        left_at = tick(leaver.messages(topic)[-1])
        leaver.drop()  # mid-stream, without a closing handshake
        stayer.wait(lambda: stayer.messages(topic) and tick(stayer.messages(topic)[-1]) > left_at, "later scenes")
        assert run.finish() == 0, run.err[-20:]
    finally:
        stayer.close()
    assert final_positions(run.summary()) == final_positions(case.report)  # lockstep: `fallin sim`, float for float


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_stopping_a_run_with_a_view_leaves_nothing_behind(processes, tmp_path, sig):  # noqa: F811
    run = processes.start(
        "run", "--scenario", str(scenario_file(tmp_path)), "--clock", "realtime", "--view", "--view-port",
        str(free_port()),
    )  # fmt: skip
    client = FoxgloveClient(address(run, "err"))
    run_name = run.expect(r"fallin run: run (\S+) on ").group(1)
    try:
        client.subscribe(scene_topic(run_name))
        client.wait(lambda: client.messages(scene_topic(run_name)), "a scene")
        assert stop(run, sig) == 0
        client.wait(lambda: client.closed, "the view to go")
    finally:
        client.close()


def test_view_on_a_taken_port_says_so_and_exits_1(processes, router_port):  # noqa: F811
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        view = processes.start("view", "--run", "x", "--connect", f"tcp/127.0.0.1:{router_port}", "--port", str(port))
        assert view.finish(timeout=30) == 1
    assert any(f"cannot serve on 127.0.0.1:{port}" in line and "Address already in use" in line for line in view.err)
    assert not any("Traceback" in line for line in view.err + view.out)


@pytest.mark.parametrize(
    ("argv", "problem"),
    [
        (["--run", "a/b"], "run name must match"),
        (["--run", "ok", "--port", "70000"], "--port must be in 0..65535"),
        (["--run", "ok", "--scene-rate", "0"], "--scene-rate must be a positive number"),
    ],
)
def test_view_refuses_bad_arguments_with_status_2(processes, argv, problem):  # noqa: F811
    view = processes.start("view", *argv)
    assert view.finish(timeout=30) == 2
    assert any(problem in line for line in view.err), view.err
