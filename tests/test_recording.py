"""The MCAP recorder: `fallin record` as its own process against real publishers, and tools/recording.py.

Every zenoh test runs real processes (a router, the recorder, a publisher:
`python -m fallin.tools.bench.record publish`, which puts wire-encoded messages of a run with timestamps and
CongestionControl.BLOCK) over 127.0.0.1 on free ports, and reads the files back with mcap's own reader. Waits are on
lines and process exits, never sleeps: the publisher ends with a "finished" event, on which the recorder finalizes and
exits by itself.
"""

from __future__ import annotations

import itertools
import json
import math
import re
import signal
import threading
from pathlib import Path

import pytest
import zenoh
from foxglove_client import protobuf_decoder
from mcap.reader import make_reader
from mcap.writer import Writer
from zenoh_helpers import FALLIN, Child, expect_line, fallin, kill, start_role, stop

from fallin.agents import wire
from fallin.agents.wire import Keys, WorldState
from fallin.tools.bench import record as bench_record
from fallin.tools.cli import main as cli
from fallin.tools.foxglove import scene
from fallin.tools.mcap import reader, writer
from fallin.tools.mcap.reader import Recording
from fallin.tools.mcap.recorder import LiveRecorder
from fallin.tools.mcap.writer import Recorder
from fallin.world import scenario as scenarios

TIMEOUT = 30.0


# --- helpers shared with test_mcap_tools ---------------------------------------------------------------------


class Merged(Child):
    """A `Child` whose stderr is merged into its stdout, so `expect_line` also sees stderr lines (the recorder
    prints its ready line on stderr)."""

    def __init__(self, argv: list[str]) -> None:
        super().__init__(argv, stderr="merge")

    def rest(self, timeout: float = TIMEOUT) -> list[str]:  # type: ignore[override]
        """Every line up to EOF (the process must be ending)."""
        return super().rest("out", timeout)


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def start_recorder(port: int, path: Path, run: str, *extra: str) -> Merged:
    proc = Merged([*FALLIN, "record", str(path), "--run", run, "--connect", endpoint(port), *extra])
    try:
        expect_line(proc, "fallin record: ready", TIMEOUT)
    except BaseException:
        stop(proc)
        raise
    return proc


def start_publisher(port: int, run: str, *extra: str) -> Merged:
    proc = Merged(["-m", "fallin.tools.bench.record", "publish", "--run", run, "--connect", endpoint(port), *extra])
    try:
        expect_line(proc, "ready", TIMEOUT)
    except BaseException:
        stop(proc)
        raise
    return proc


def sent_report(proc: Merged) -> dict:
    return json.loads(expect_line(proc, "sent ", TIMEOUT)[len("sent ") :])


def expected_traffic(run: str, robots: int, ticks: int, finish: bool) -> dict[str, list[bytes]]:
    """What `bench_record publish` sends, by key, in order."""
    out: dict[str, list[bytes]] = {}
    tmpl = bench_record.templates(run, robots)
    for tick in range(ticks):
        for key, payload in bench_record.tick_messages(tmpl, tick):
            out.setdefault(key, []).append(payload)
    if finish:
        out[Keys(run).world_events] = [bench_record.finished_event(ticks)]
    return out


def read_by_topic(path: Path) -> tuple[dict[str, list], dict[int, object], dict[int, object], list]:
    """Messages by topic (file order), channels, schemas and metadata records, with mcap's reader."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        by_topic: dict[str, list] = {}
        channels, schemas = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            by_topic.setdefault(channel.topic, []).append(message)
            channels[channel.id] = channel
            if schema is not None:
                schemas[schema.id] = schema
        metadata = list(reader.iter_metadata())
    return by_topic, channels, schemas, metadata


def merged_metadata(records) -> dict[str, str]:
    out: dict[str, str] = {}
    for record in records:
        if record.name == "fallin":
            out.update(record.metadata)
    return out


# --- the recorder process ------------------------------------------------------------------------------------


def test_recorder_writes_every_message_byte_for_byte(router_port, tmp_path):
    run, robots, ticks = "rec-complete", 4, 40
    out = tmp_path / "complete.mcap"
    recorder = start_recorder(router_port, out, run, "--metadata", "scenario=paper-a", "--metadata", "operator=ci")
    publisher = start_publisher(router_port, run, "--robots", str(robots), "--ticks", str(ticks), "--tick-rate",
                                "0", "--finish", "--token")  # fmt: skip
    try:
        sent = sent_report(publisher)
        assert recorder.wait(timeout=TIMEOUT) == 0, recorder.output  # the "finished" event ended it
        lines = recorder.rest()
    finally:
        stop(publisher)
        stop(recorder)
    expected = expected_traffic(run, robots, ticks, finish=True)
    assert sent["counts"] == {key: len(v) for key, v in expected.items()}

    by_topic, _, _, metadata = read_by_topic(out)
    keys = Keys(run)
    wire_topics = {t for t in by_topic if keys.channel_kind(t) is not None}
    assert wire_topics == set(expected)
    for key, payloads in expected.items():  # every message, byte for byte, in order per channel
        assert [m.data for m in by_topic[key]] == payloads, key

    with open(out, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics.message_count == sum(len(v) for v in by_topic.values())
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        kind = keys.channel_kind(channel.topic)
        if kind is not None:
            assert channel.message_encoding == "json"
            assert schema.encoding == "jsonschema" and schema.data == wire.schema_bytes(kind)
            assert schema.name == wire.SCHEMAS[kind]["title"]

    # log time = receipt, publish time = the sender's timestamp (sent before received, same host clock)
    messages = [m for topic in wire_topics for m in by_topic[topic]]
    assert all(m.publish_time != m.log_time for m in messages)
    assert all(-5_000_000 <= m.log_time - m.publish_time <= 5_000_000_000 for m in messages)
    per_channel = sorted(messages, key=lambda m: (m.channel_id, m.sequence))
    assert all(a.log_time <= b.log_time for a, b in itertools.pairwise(per_channel) if a.channel_id == b.channel_id)

    # the derived Foxglove scene, one per world state, protobuf with the schema of Foxglove's SDK
    scenes = by_topic[writer.scene_topic(run)]
    assert len(scenes) == len(expected[keys.world_state])
    scene_channel = next(c for c in summary.channels.values() if c.topic == writer.scene_topic(run))
    scene_schema = summary.schemas[scene_channel.schema_id]
    assert (scene_schema.name, scene_schema.encoding, scene_channel.message_encoding) == (
        "foxglove.SceneUpdate",
        "protobuf",
        "protobuf",
    )
    first = protobuf_decoder(scene_schema.name, scene_schema.data)(scenes[0].data)
    truth = wire.decode(expected[keys.world_state][0], WorldState)
    assert [e.id for e in first.entities] == [f"robot/{i}" for i in range(1, robots + 1)] + ["start_line"]
    box = first.entities[0].cubes[0]
    assert (box.size.x, box.size.y, box.size.z) == (0.44, 0.38, scene.ROBOT_HEIGHT)  # no started event: default
    assert (box.pose.position.x, box.pose.position.y) == (truth.robots[0].x, truth.robots[0].y)
    assert first.entities[0].texts[0].text == "1" and first.entities[0].frame_id == "world"

    # the publisher's liveliness token
    alive = [json.loads(m.data) for m in by_topic[writer.alive_topic(run)]]
    assert {"key": keys.alive_world, "kind": "put"} in alive

    meta = merged_metadata(metadata)
    assert meta["run"] == run and meta["clock"] == "wall" and meta["operator"] == "ci"
    assert meta["scenario"] == "paper-a"  # the command line wins over what the run said ("bench")
    assert meta["profile"] == "bench" and meta["seed"] == "1"  # learnt from the "finished" summary
    assert meta["ended"] == "finished" and meta["missed"] == "0"
    assert meta["zenoh_version"] and meta["mcap_version"] and meta["fallin_version"]
    assert "record" in meta["command_line"]

    # the recorder's own report, and `fallin info`, count what the publisher sent
    assert "missed 0" in lines
    for key, payloads in expected.items():
        assert f"{len(payloads):10d}  {key}" in lines
    info = fallin("info", str(out), "--json")
    assert info.returncode == 0, info.stderr
    report = json.loads(info.stdout)
    assert report["finalized"] and report["complete"] and report["status"] == "finalized"
    counts = {c["topic"]: c["count"] for c in report["channels"]}
    assert {key: counts[key] for key in expected} == sent["counts"]
    encodings = {c["topic"]: c["schema_encoding"] for c in report["channels"]}
    assert encodings.pop(writer.scene_topic(run)) == "protobuf"
    assert set(encodings.values()) == {"jsonschema"}


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_finalizes_the_file(router_port, tmp_path, sig):
    run = f"rec-signal-{int(sig)}"
    out = tmp_path / "signal.mcap"
    holder = start_role("token", router_port, "--key", Keys(run).alive_robot(7))  # alive before the recorder
    recorder = start_recorder(router_port, out, run)
    publisher = start_publisher(router_port, run, "--robots", "3", "--ticks", "10", "--tick-rate", "0")
    try:
        sent_report(publisher)
        assert stop(recorder, sig=sig) == 0
        lines = recorder.rest()
    finally:
        stop(publisher)
        stop(recorder)
        stop(holder)
    with open(out, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    by_topic, _, _, metadata = read_by_topic(out)
    expected = expected_traffic(run, 3, 10, finish=False)
    for key, got in by_topic.items():
        if key in expected:  # what arrived before the signal, in order
            assert [m.data for m in got] == expected[key][: len(got)], key
    # Whatever the recorder received before the signal is in the file: its own per-channel counts, printed on
    # exit, are the file's (how much arrived before the signal depends on the scheduler; that none is lost not).
    printed = {line.split()[1]: int(line.split()[0]) for line in lines if re.fullmatch(r"\s*\d+  \S+", line)}
    assert printed and printed == {key: len(got) for key, got in by_topic.items()}, (printed, lines)
    assert merged_metadata(metadata)["ended"] == "stopped"
    alive = [json.loads(m.data) for m in by_topic[writer.alive_topic(run)]]
    assert alive[0] == {"key": Keys(run).alive_robot(7), "kind": "put"}  # from the liveliness history
    assert any(line.startswith("recorded ") for line in lines)
    info = fallin("info", str(out))
    assert info.returncode == 0 and "status    finalized" in info.stdout


def test_sigkill_leaves_a_readable_prefix(router_port, tmp_path):
    run, robots, ticks, rate = "rec-kill", 4, 60, 20.0  # 3 s of traffic; chunks close every 0.5 s
    out = tmp_path / "killed.mcap"
    recorder = start_recorder(router_port, out, run)
    publisher = start_publisher(router_port, run, "--robots", str(robots), "--ticks", str(ticks), "--tick-rate",
                                str(rate))  # fmt: skip
    try:
        sent = sent_report(publisher)
        kill(recorder)
    finally:
        stop(publisher)
        stop(recorder)
    readable = Recording(out)
    assert not readable.finalized
    got: dict[str, list[bytes]] = {}
    for channel, message in readable.messages():
        got.setdefault(channel.topic, []).append(message.data)
    assert readable.incomplete
    expected = expected_traffic(run, robots, ticks, finish=False)
    n_wire = 0
    for key, payloads in got.items():
        if key in expected:
            assert payloads == expected[key][: len(payloads)], key  # a prefix of what was sent
            n_wire += len(payloads)
    per_tick = sent["messages"] / ticks
    assert n_wire >= per_tick * rate * 1.0, "more than ~2 s of data lost to the kill"  # 3 s sent, >= 1 s kept

    total = sum(len(v) for v in got.values())
    info = fallin("info", str(out))
    assert info.returncode == 0, info.stderr
    assert f"incomplete (not finalized): {total} messages readable" in info.stdout
    info_json = json.loads(fallin("info", str(out), "--json").stdout)
    assert info_json["finalized"] is False and info_json["messages"] == total
    analysis = fallin("analyze", str(out))
    assert analysis.returncode in (0, 1), analysis.stderr
    assert "incomplete (not finalized)" in analysis.stdout and "Traceback" not in analysis.stderr


def test_throughput_64_robots_at_10_ticks_per_second_without_loss(router_port, tmp_path):
    """64 observations (~5 KiB), 64 commands, 64 statuses and one world state (~6 KiB) per tick, 10 ticks/s for
    3 s: every message recorded."""
    row = bench_record.trial(endpoint(router_port), tmp_path, robots=64, tick_rate=10.0, ticks=30)
    assert row["sent"] == 30 * (3 * 64 + 1)
    assert row["lost"] == 0 and row["missed"] == 0 and row["recorded"] == row["sent"], row
    assert row["rate"] >= 0.95 * row["target"] and row["finalized"], row


def test_record_refuses_bad_arguments(tmp_path, capsys):
    existing = tmp_path / "taken.mcap"
    existing.write_bytes(b"precious")
    cases = [
        (["record", str(tmp_path / "a.mcap"), "--run", "no/slashes"], "run name"),
        (["record", str(existing), "--run", "r"], "exists (pass --force"),
        (["record", str(tmp_path), "--run", "r"], "is a directory"),
        (["record", str(tmp_path / "a.mcap"), "--run", "r", "--metadata", "novalue"], "KEY=VALUE"),
        (["record", str(tmp_path / "a.mcap"), "--run", "r", "--queue", "0"], "--queue"),
    ]
    for argv, message in cases:
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("fallin record: ") and message in err and err.count("\n") == 1, err
    assert existing.read_bytes() == b"precious"


class _FakeSample:
    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr, self.kind, self.timestamp = key, zenoh.SampleKind.PUT, None
        self.payload = type("Payload", (), {"to_bytes": lambda _self: payload})()


def test_a_full_queue_counts_what_it_drops():
    """The zenoh callback never blocks: once the writer's queue is full, samples are counted as missed."""
    session = LiveRecorder(recorder=None, keys=Keys("q"), capacity=2, stop=threading.Event())
    for i in range(5):
        session.on_sample(_FakeSample("fallin/q/world/state", b"%d" % i))
    assert session.missed == 3 and session.queue.qsize() == 2
    _, key, payload, received, sent = session.queue.get_nowait()
    assert (key, payload, sent) == ("fallin/q/world/state", b"0", None) and received > 0


# --- tools/recording.py in-process ---------------------------------------------------------------------------


def _decode_scene(update) -> object:
    return protobuf_decoder(scene.SCENE_SCHEMA.name, scene.SCENE_SCHEMA.data)(update.encode())


def test_scene_update_draws_the_state_with_the_layout_and_the_sensors():
    state = WorldState(
        tick=3,
        t=0.3,
        robots=(
            wire.RobotTruth(2, 3.0, 0.5, -1.0, 0.0, 0.2, 0.1, active=False),
            wire.RobotTruth(1, 1.5, -0.25, math.pi / 2, 0.1, 0.0, 0.0),
        ),
    )
    laser = wire.LaserScan(angle_min=-0.5, angle_increment=0.5, range_max=8.0, ranges=(math.inf, 2.0, math.inf))
    obs = {1: wire.Observation(1, 3, 0.3, -0.25, math.pi / 2, (wire.Fiducial(2, 1.0, -math.pi / 2),), laser)}
    layout = scene.Layout(length=0.6, width=0.3, y0=0.25, known=True)
    update = _decode_scene(scene.scene_update(state, 1_500_000_123, layout, obs, deletions=["robot/9"]))
    assert [d.id for d in update.deletions] == ["robot/9"]
    first = update.entities[0]
    assert (first.timestamp.seconds, first.timestamp.nanos) == (1, 500_000_123)
    assert first.id == "robot/1" and first.cubes[0].pose.position.x == 1.5
    assert (first.cubes[0].size.x, first.cubes[0].size.y) == (0.6, 0.3)
    quat = first.cubes[0].pose.orientation
    assert math.isclose(2 * math.atan2(quat.z, quat.w), math.pi / 2)
    assert {kv.key: kv.value for kv in first.metadata} == {"tick": "3", "active": "true"}
    sight, beams = first.lines  # heading up, the fiducial at -90 deg: 1 m to the right; the one beam straight up
    assert [(round(p.x, 9), round(p.y, 9)) for p in sight.points] == [(1.5, -0.25), (2.5, -0.25)]
    assert [(round(p.x, 9), round(p.y, 9)) for p in beams.points] == [(1.5, -0.25), (1.5, 1.75)]
    assert [e.texts[0].text for e in update.entities[:2]] == ["1", "2"] and not update.entities[1].lines
    line = update.entities[2]
    assert line.id == "start_line" and {p.y for p in line.lines[0].points} == {0.25}


def test_scene_tracker_takes_the_layout_from_the_started_event_and_deletes_robots_gone():
    tracker = scene.SceneTracker("unit")
    keys = Keys("unit")
    detail = {"robots": [1, 2], "body": {"length": 0.7, "width": 0.2}, "y0": 0.0}
    tracker.feed(keys.world_events, wire.encode(wire.Event("started", 0, 0.0, detail=detail)))
    assert tracker.layout == scene.Layout(length=0.7, width=0.2, y0=0.0, known=True)
    two = WorldState(0, 0.0, (wire.RobotTruth(1, 0, 0, 0, 0, 0, 0), wire.RobotTruth(2, 1, 0, 0, 0, 0, 0)))
    one = WorldState(1, 0.1, (wire.RobotTruth(1, 0, 0, 0, 0, 0, 0),))
    assert not _decode_scene(tracker.update(two, 1)).deletions
    update = _decode_scene(tracker.update(one, 2))
    assert [d.id for d in update.deletions] == ["robot/2"] and update.entities[0].cubes[0].size.x == 0.7
    tracker.feed(keys.world_events, wire.encode(wire.Event("started", 0, 0.0, detail={"robots": [1]})))
    assert tracker.layout == scene.Layout()  # a started event without a footprint: the default again


def _small_recording(path: Path, flush_interval: float = 0.5) -> list[tuple[str, bytes]]:
    """A file of 40 ticks of 2-robot traffic plus a key that is no wire channel; returns what went in."""
    run = "unit"
    written = []
    meta = writer.run_metadata(run, "sim", scenario="paper-a", seed=7, argv=["test"])
    with Recorder(path, run, meta, overwrite=True, flush_interval=flush_interval) as rec:
        tmpl = bench_record.templates(run, 2)
        for tick in range(40):
            for key, payload in bench_record.tick_messages(tmpl, tick):
                rec.write(key, payload, log_time=tick * 100_000_000 + 1)
                written.append((key, payload))
        rec.write("fallin/unit/notes", b"free text", log_time=4_000_000_001)
        written.append(("fallin/unit/notes", b"free text"))
        rec.write_alive(Keys(run).alive_robot(1), "delete", 4_000_000_002)
    return written


@pytest.mark.parametrize("toml", ["", "[body]\nlength = 1.25\nwidth = 0.5\n"], ids=["default", "custom"])
def test_the_scene_draws_the_scenarios_body(tmp_path, toml):
    """`fallin sim --record` of a scenario with its own [body]: the Foxglove boxes have that footprint."""
    scenario_file = tmp_path / "s.toml"
    scenario_file.write_text('name = "s"\n[random]\ncount = 2\nspacing = 1.0\n' + toml)
    out = tmp_path / "s.mcap"
    assert cli.main(["sim", "--scenario", str(scenario_file), "--max-time", "0.2", "--record", str(out)]) in (0, 1)
    body = scenarios.load(str(scenario_file)).profile.body
    message = next(m for c, m in Recording(out).messages() if c.topic == writer.scene_topic("sim"))
    decode = protobuf_decoder("foxglove.SceneUpdate", scene.SCENE_SCHEMA.data)
    robots = [e for e in decode(message.data).entities if e.id.startswith("robot/")]
    sizes = {(cube.size.x, cube.size.y) for e in robots for cube in e.cubes}
    assert sizes == {(body.length, body.width)}
    assert (body.length == 1.25) == bool(toml)


def test_recorder_layout_in_process(tmp_path):
    out = tmp_path / "unit.mcap"
    written = _small_recording(out)
    by_topic, channels, schemas, metadata = read_by_topic(out)
    got = [(c.topic, m.data) for c, m in Recording(out).messages() if c.topic in {k for k, _ in written}]
    assert got == written
    notes = next(c for c in channels.values() if c.topic == "fallin/unit/notes")
    assert notes.schema_id == 0  # no wire channel: recorded as it came, without a schema
    assert json.loads(by_topic["fallin/unit/alive"][0].data) == {"key": "fallin/unit/alive/robot/1", "kind": "delete"}
    alive_schema = next(s for s in schemas.values() if s.name == "fallin.alive")
    assert json.loads(alive_schema.data) == writer.ALIVE_SCHEMA
    assert merged_metadata(metadata)["seed"] == "7"
    assert all(m.publish_time == m.log_time for ms in by_topic.values() for m in ms)  # none given: the log time
    with pytest.raises(FileExistsError):
        Recorder(out, "unit", {})


def test_every_truncation_reads_as_a_prefix(tmp_path):
    """Cut a many-chunk file anywhere: the reader yields a prefix of what was written and never raises."""
    full = tmp_path / "full.mcap"
    _small_recording(full, flush_interval=0.0)  # a chunk per message
    data = full.read_bytes()
    everything = [(c.topic, m.data) for c, m in Recording(full).messages()]
    cut = tmp_path / "cut.mcap"
    step = max(len(data) // 300, 1)
    for size in [*range(8, len(data), step), len(data) - 1]:
        cut.write_bytes(data[:size])
        try:
            readable = Recording(cut)
            got = [(c.topic, m.data) for c, m in readable.messages()]
            overview = readable.overview()
        except reader.RecordingError as exc:  # nothing of a fallin recording left: said in one line
            assert "\n" not in str(exc)
            continue
        assert got == everything[: len(got)], size
        assert not readable.finalized and readable.incomplete
        assert reader.status_line(overview) == f"incomplete (not finalized): {len(got)} messages readable"


def test_foreign_mcap_is_no_fallin_recording(tmp_path):
    out = tmp_path / "foreign.mcap"
    with open(out, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema = writer.register_schema("Image", "jsonschema", b"{}")
        channel = writer.register_channel("/camera", "json", schema)
        writer.add_message(channel, log_time=1, data=b"{}", publish_time=1)
        writer.finish()
    with pytest.raises(reader.RecordingError, match="no fallin channels"):
        Recording(out).overview()


def test_generated_traffic_is_valid_wire_messages():
    tmpl = bench_record.templates("gen", 5)
    for key, payload in bench_record.tick_messages(tmpl, 17):
        message = wire.decode(payload)
        assert message.tick == 17
        if hasattr(message, "t"):
            assert message.t == round(17 * bench_record.TICK, 9)
        assert Keys("gen").channel_kind(key) == wire.type_name(message)
    obs = dict(bench_record.tick_messages(bench_record.templates("gen", 64), 0))
    assert 4000 <= len(obs[Keys("gen").obs(1)]) <= 6500  # a 64-robot observation is ~5 KiB
    assert 5000 <= len(obs[Keys("gen").world_state]) <= 8000
