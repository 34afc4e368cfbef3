"""`fallin info`, `fallin replay`, `fallin analyze` and `fallin sim --record`, on real files and real processes.

Replays are checked by recording what they publish with `fallin record` (a separate process) and comparing
keys, bytes, order and pacing with the source. The open-loop test replays one robot's recorded observations into
a live `fallin robot` and checks that it answers with the recorded commands, byte for byte.
"""

from __future__ import annotations

import itertools
import json
import struct
import threading
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader
from test_recording import (
    TIMEOUT,
    Merged,
    endpoint,
    expect_line,
    fallin,
    merged_metadata,
    read_by_topic,
    start_recorder,
)
from zenoh_helpers import FALLIN, client_config, stop

from fallin.agents import wire
from fallin.agents.wire import ClaimReply, Command, Event, Keys, Observation, RobotTruth, Status, WorldState
from fallin.tools.cli import main as cli
from fallin.tools.mcap import reader, writer
from fallin.tools.mcap.reader import Recording
from fallin.tools.mcap.writer import Recorder

ORIGINAL_GAPS_MS = [0, 5, 30, 80, 12, 50, 0, 3, 120, 20, 60, 7, 40, 90, 15, 25, 0, 70, 10, 35]
"""Gaps between the messages of the synthetic source recording (ms), irregular on purpose; ~0.7 s in all."""
PACING_TOLERANCE_S, PACING_TOLERANCE_REL = 0.020, 0.10
"""A replayed gap may differ from the recorded one (scaled by 1/rate) by 20 ms + 10 %."""


@pytest.fixture(scope="module")
def ideal_file(tmp_path_factory) -> tuple[Path, dict]:
    """paper-a, ideal profile (the paper's Fig. 4(a)-(b)), recorded by `fallin sim --record`; with its summary."""
    out = tmp_path_factory.mktemp("sim") / "ideal.mcap"
    done = fallin("sim", "--scenario", "paper-a", "--profile", "ideal", "--record", str(out), "--json")
    assert done.returncode == 0, done.stderr
    return out, json.loads(done.stdout)


@pytest.fixture(scope="module")
def lifelike_file(tmp_path_factory) -> tuple[Path, dict]:
    """The first 15 s of paper-a, lifelike profile (dispersal, noise, laser): not converged by then."""
    out = tmp_path_factory.mktemp("sim") / "lifelike.mcap"
    done = fallin("sim", "--scenario", "paper-a", "--max-time", "15", "--record", str(out), "--run", "life", "--json")
    assert done.returncode in (0, 1), done.stderr
    return out, json.loads(done.stdout)


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR", "not a PNG file"
    return struct.unpack(">II", data[16:24])


# --- fallin sim --record, info, analyze ------------------------------------------------------------------------


def test_sim_record_reads_in_info(ideal_file):
    path, report = ideal_file
    done = fallin("info", str(path), "--json")
    assert done.returncode == 0, done.stderr
    info = json.loads(done.stdout)
    assert info["finalized"] and info["run"] == "sim" and info["clock"] == "sim"
    meta = info["metadata"]
    assert (meta["scenario"], meta["profile"], meta["seed"]) == ("paper-a", "ideal", str(report["seed"]))
    assert wire.params_from_dict(json.loads(meta["params"])).drive == "holonomic"
    counts = {c["topic"]: c["count"] for c in info["channels"]}
    keys, ticks = Keys("sim"), report["ticks"]
    for robot in range(1, 5):
        assert counts[keys.obs(robot)] == counts[keys.cmd(robot)] == counts[keys.status(robot)] == ticks
    assert counts[keys.world_state] == counts[writer.scene_topic("sim")] == ticks + 1  # + the initial state
    assert counts[keys.world_events] == 2  # started, finished
    assert math_close(info["duration"], report["sim_time"])
    _, channels, schemas, _ = read_by_topic(path)
    for channel in channels.values():
        kind = keys.channel_kind(channel.topic)
        if kind is not None:
            assert schemas[channel.schema_id].data == wire.schema_bytes(kind)
    text = fallin("info", str(path))
    assert text.returncode == 0 and "status    finalized" in text.stdout and "fallin.world_state" in text.stdout


def math_close(a: float, b: float, tol: float = 1e-6) -> bool:
    return abs(a - b) <= tol


def test_analyze_an_ideal_run_with_a_known_answer(ideal_file, tmp_path):
    path, report = ideal_file
    plot = tmp_path / "fig4.png"
    done = fallin("analyze", str(path), "--json", "--plot", str(plot))
    assert done.returncode == 0, done.stderr
    (run,) = json.loads(done.stdout)["runs"]
    assert run["complete"] and run["status"] == "finalized"
    assert run["sorted"] and run["converged"] and run["convergence_source"] == "finished"
    assert run["convergence_time"] == report["convergence_time"]
    final_x = [r["x"] for r in sorted(run["robots"], key=lambda r: r["id"])]
    assert final_x == pytest.approx([1.0, 2.0, 3.0, 6.0], abs=0.01)  # the eigenvalues (1, 2, 3, 6)
    assert run["position_set_error"] < 0.01  # the final set of x is the initial one, within 1 cm
    assert run["position_set_error"] == pytest.approx(report["position_set_error"], abs=1e-12)
    assert run["collisions"] == 0
    assert run["closest_approach"] == pytest.approx(report["closest_approach"], abs=1e-12)
    for robot, summary in zip(sorted(run["robots"], key=lambda r: r["id"]), report["robots"], strict=True):
        assert (robot["x0"], robot["x"], robot["y"]) == (summary["x0"], summary["x"], summary["y"])
        assert robot["messages"] == {"obs": report["ticks"], "cmd": report["ticks"], "status": report["ticks"]}
        assert sum(robot["time_in_state"].values()) == pytest.approx(report["sim_time"], abs=1e-6)
        assert robot["path_length"] >= abs(robot["x"] - robot["x0"])
    assert png_size(plot) == (1000, 420)
    text = fallin("analyze", str(path))
    assert "sorted    yes" in text.stdout and "finished" in text.stdout


def test_analyze_recomputes_convergence_without_a_finished_event(ideal_file, tmp_path):
    path, report = ideal_file
    stripped = tmp_path / "no-finish.mcap"
    source = Recording(path)
    meta = source.overview().metadata
    with Recorder(stripped, "sim", meta, scene=False) as rec:
        for channel, message in source.messages():
            if channel.topic != Keys("sim").world_events and channel.topic != writer.scene_topic("sim"):
                rec.write(channel.topic, message.data, message.log_time, message.publish_time)
    done = fallin("analyze", str(stripped), "--json")
    assert done.returncode == 0, done.stderr
    (run,) = json.loads(done.stdout)["runs"]
    assert run["convergence_source"] == "recomputed"
    assert run["convergence_time"] == pytest.approx(report["convergence_time"], abs=1e-9)


def test_two_runs_side_by_side(ideal_file, lifelike_file, tmp_path):
    plot = tmp_path / "fig4-pair.png"
    done = fallin("analyze", str(ideal_file[0]), str(lifelike_file[0]), "--plot", str(plot), "--json")
    assert done.returncode == 1, done.stderr  # the lifelike run has not converged in 15 s
    ideal, lifelike = json.loads(done.stdout)["runs"]
    assert (ideal["profile"], lifelike["profile"]) == ("ideal", "lifelike")
    assert lifelike["converged"] is False and lifelike["sim_time"] == pytest.approx(15.0)
    assert lifelike["robots"][0]["time_in_state"].get("disperse", 0) > 0  # statuses of the lifelike controller
    assert png_size(plot) == (2000, 420)


# --- bad files ---------------------------------------------------------------------------------------------------


def _foreign(path: Path) -> None:
    from mcap.writer import Writer

    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        channel = writer.register_channel("/camera", "json", writer.register_schema("Image", "jsonschema", b"{}"))
        writer.add_message(channel, log_time=1, data=b"{}", publish_time=1)
        writer.finish()


def _empty_mcap(path: Path) -> None:
    from mcap.writer import Writer

    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        writer.finish()


BAD_FILES = {
    "missing": (lambda p: None, "no such file"),
    "directory": (lambda p: p.mkdir(), "is a directory"),
    "empty": (lambda p: p.write_bytes(b""), "empty file"),
    "not-mcap": (lambda p: p.write_text("id,x\n1,2.0\n"), "not an MCAP file"),
    "short": (lambda p: p.write_bytes(b"\x89MC"), "MCAP"),
    "truncated-header": (lambda p: p.write_bytes(writer.MAGIC + b"\x01\x20\x00"), "truncated"),
    "foreign-channels": (_foreign, "no fallin channels"),
    "mcap-without-fallin": (_empty_mcap, "no fallin channels"),
}


@pytest.mark.parametrize("kind", sorted(BAD_FILES))
@pytest.mark.parametrize("command", ["info", "analyze", "replay"])
def test_bad_files_exit_2_with_one_line(tmp_path, capsys, kind, command):
    make, expected = BAD_FILES[kind]
    path = tmp_path / "bad.mcap"
    make(path)
    status = cli.main([command, str(path), "--connect", endpoint(1)] if command == "replay" else [command, str(path)])
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and err.startswith(f"fallin {command}: ") and expected in err, err


def test_unreadable_file_exits_2(tmp_path, capsys, monkeypatch):
    path = tmp_path / "locked.mcap"
    path.write_bytes(writer.MAGIC + b"\0" * 64)

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(reader, "open", refuse, raising=False)
    for command in ("info", "analyze"):
        assert cli.main([command, str(path)]) == 2
        err = capsys.readouterr().err
        assert err == f"fallin {command}: {path}: cannot read: Permission denied\n"


def test_bad_files_from_the_command_line(tmp_path):
    """The real entry point: a message, exit 2, no traceback."""
    path = tmp_path / "x.mcap"
    path.write_text("not mcap")
    for command in ("info", "analyze", "replay"):
        done = fallin(command, str(path))
        assert done.returncode == 2 and "Traceback" not in done.stderr and done.stderr.count("\n") == 1, done.stderr


# --- replay --------------------------------------------------------------------------------------------------


def make_source(path: Path, run: str = "orig") -> list[tuple[str, bytes, int]]:
    """A recording with irregular gaps (ORIGINAL_GAPS_MS, cycled): robots' obs / cmd / status and world states,
    a liveliness token, and a final "finished" event. Returns the (key, bytes, log time) of its wire messages."""
    keys = Keys(run)
    makers = [
        lambda i: (keys.obs(1), Observation(1, i, i * 0.1, 0.01, 1.5)),
        lambda i: (keys.obs(2), Observation(2, i, i * 0.1, -0.2, 1.5)),
        lambda i: (keys.cmd(1), Command(1, i, 0.1 * i, 0.0, -0.05)),
        lambda i: (keys.world_state, WorldState(i, i * 0.1, (RobotTruth(1, 1.0 + i, 0.0, 0.0, 0.0, 0.0, 0.0),))),
        lambda i: (keys.status(2), Status(2, i, "between", "flow", (1,))),
    ]
    out = []
    now = 1_700_000_000_000_000_000
    meta = writer.run_metadata(run, "wall", argv=["make_source"])
    with Recorder(path, run, meta, overwrite=True) as rec:
        rec.write_alive(keys.alive_world, "put", now)
        for i, gap in enumerate(itertools.islice(itertools.cycle(ORIGINAL_GAPS_MS), 40)):
            now += gap * 1_000_000
            key, message = makers[i % len(makers)](i)
            payload = wire.encode(message)
            rec.write(key, payload, now, now - 1000)
            out.append((key, payload, now))
        now += 10_000_000
        finished = wire.encode(Event("finished", tick=40, t=4.0, detail={"scenario": "synthetic"}))
        rec.write(keys.world_events, finished, now)
        out.append((keys.world_events, finished, now))
    return out


def rename(key: str, old: str, new: str) -> str:
    return key.replace(f"fallin/{old}/", f"fallin/{new}/", 1)


def replay(port: int, path: Path, *extra: str) -> Merged:
    return Merged([*FALLIN, "replay", str(path), "--connect", endpoint(port), "--wait-match", "20", *extra])


def recorded_wire(path: Path, run: str) -> list[tuple[str, bytes, int]]:
    keys = Keys(run)
    return [
        (c.topic, m.data, m.log_time) for c, m in Recording(path).messages() if keys.channel_kind(c.topic) is not None
    ]


def assert_paced(source: list[int], replayed: list[int], rate: float) -> None:
    for k, (a, b) in enumerate(zip(itertools.pairwise(source), itertools.pairwise(replayed), strict=True)):
        original = (a[1] - a[0]) / 1e9 / rate
        got = (b[1] - b[0]) / 1e9
        assert abs(got - original) <= PACING_TOLERANCE_S + PACING_TOLERANCE_REL * original, (k, original, got)


def run_replay(port: int, source: Path, record_as: str, *extra: str) -> tuple[Path, list[str]]:
    """Record `record_as` while replaying `source` with `extra`; the recorder stops on the replayed finished
    event. Returns the recording of the replay and the replay's output."""
    out = source.parent / f"{record_as}.mcap"
    recorder = start_recorder(port, out, record_as)
    player = replay(port, source, *extra)
    try:
        assert player.wait(timeout=TIMEOUT) == 0, player.rest()
        assert recorder.wait(timeout=TIMEOUT) == 0, recorder.rest()
        return out, player.rest()
    finally:
        stop(player)
        stop(recorder)


def test_replay_reproduces_keys_bytes_order_and_pacing(router_port, tmp_path):
    source_path = tmp_path / "source.mcap"
    source = make_source(source_path)
    out, output = run_replay(router_port, source_path, "orig-replay")  # the default namespace: <run>-replay
    got = recorded_wire(out, "orig-replay")
    assert [(k, b) for k, b, _ in got] == [(rename(k, "orig", "orig-replay"), b) for k, b, _ in source]
    assert_paced([t for _, _, t in source], [t for _, _, t in got], rate=1.0)
    by_topic, _, _, _ = read_by_topic(out)
    alive = [json.loads(m.data) for m in by_topic["fallin/orig-replay/alive"]]
    assert {"key": "fallin/orig-replay/alive/world", "kind": "put"} in alive  # the token came back too
    assert any(line.startswith("replayed 41 messages") for line in output), output
    assert "fallin/orig-replay/world/state" in " ".join(output)


def test_replay_rate_2_halves_the_duration(router_port, tmp_path):
    source_path = tmp_path / "source.mcap"
    source = make_source(source_path)
    out, _ = run_replay(router_port, source_path, "fast", "--rate", "2", "--run", "fast")
    got = recorded_wire(out, "fast")
    assert [b for _, b, _ in got] == [b for _, b, _ in source]
    original = (source[-1][2] - source[0][2]) / 1e9
    replayed = (got[-1][2] - got[0][2]) / 1e9
    assert abs(replayed - original / 2) <= PACING_TOLERANCE_S + PACING_TOLERANCE_REL * original / 2
    assert_paced([t for _, _, t in source], [t for _, _, t in got], rate=2.0)


def test_replay_keys_filter(router_port, tmp_path):
    source_path = tmp_path / "source.mcap"
    source = make_source(source_path)
    out, _ = run_replay(router_port, source_path, "filtered", "--run", "filtered", "--keys", "fallin/orig/world/*")
    got = recorded_wire(out, "filtered")
    wanted = [(rename(k, "orig", "filtered"), b) for k, b, _ in source if k.startswith("fallin/orig/world/")]
    assert [(k, b) for k, b, _ in got] == wanted
    by_topic, _, _, _ = read_by_topic(out)
    assert "fallin/filtered/alive" not in by_topic  # the token's key is not under world/*


def test_replay_remap(router_port, tmp_path):
    """--remap moves the world's keys to another run; the rest goes to --run."""
    source_path = tmp_path / "source.mcap"
    source = make_source(source_path)
    robot_keys = [(k, b) for k, b, _ in source if "/robot/" in k]
    received: list[tuple[str, bytes]] = []
    all_in = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        received.append((str(sample.key_expr), sample.payload.to_bytes()))
        if len(received) >= len(robot_keys):
            all_in.set()

    with zenoh.open(client_config(router_port)) as session:
        session.declare_subscriber("fallin/rest/**", on_sample)
        out, _ = run_replay(
            router_port, source_path, "moved", "--run", "rest", "--remap", "fallin/orig/world:=fallin/moved/world"
        )
        assert all_in.wait(TIMEOUT), received
    got = recorded_wire(out, "moved")
    assert [(k, b) for k, b, _ in got] == [(rename(k, "orig", "moved"), b) for k, b, _ in source if "/world/" in k]
    assert received == [(rename(k, "orig", "rest"), b) for k, b in robot_keys]


def test_replay_plan_never_feeds_the_recorded_run_by_default():
    from fallin.tools.cli.commands.replay import ReplayError, _remaps, default_run, make_plan

    parser_args = cli.build_parser("replay").parse_args(["replay", "f.mcap"])
    plan = make_plan(parser_args, "paper")
    assert plan.run == "paper-replay" != "paper"
    assert plan.target("fallin/paper/robot/3/obs") == "fallin/paper-replay/robot/3/obs"
    assert default_run("x" * 64) == "x" * 57 + "-replay"
    assert _remaps(["fallin/a:=fallin/b", "fallin/a/world:=other/w"])[0] == ("fallin/a/world", "other/w")
    for bad in (["nothing"], ["fallin/*:=x"], [":=x"]):
        with pytest.raises(ReplayError):
            _remaps(bad)


# --- open loop: a live robot answers recorded observations with the recorded commands ------------------------


def test_open_loop_robot_reproduces_recorded_commands(router_port, lifelike_file, tmp_path):
    """The recipe: replay one robot's recorded observations into a live `fallin robot` of the same id and seed
    (claiming from a stand-in world that answers with the recording's seed and parameters) and compare the
    commands it publishes with the recorded ones."""
    path, report = lifelike_file
    robot, run = 2, "openloop"
    meta = Recording(path).overview().metadata
    recorded_cmds = [m.data for c, m in Recording(path).messages({Keys("life").cmd(robot)})]
    assert len(recorded_cmds) == report["ticks"]
    keys = Keys(run)
    got: list[bytes] = []
    all_in = threading.Event()

    def on_cmd(sample: zenoh.Sample) -> None:
        got.append(sample.payload.to_bytes())
        if len(got) >= len(recorded_cmds):
            all_in.set()

    def on_claim(query: zenoh.Query) -> None:
        reply = ClaimReply(robot=robot, run=run, seed=int(meta["seed"]), params=json.loads(meta["params"]))
        query.reply(query.key_expr, wire.encode(reply))

    with zenoh.open(client_config(router_port)) as session:
        session.declare_queryable(keys.world_claim, on_claim)
        token = session.liveliness().declare_token(keys.alive_world)  # the robot watches for its world
        session.declare_subscriber(keys.cmd(robot), on_cmd)
        live = Merged([*FALLIN, "robot", "--run", run, "--id", str(robot), "--connect", endpoint(router_port)])
        try:
            expect_line(live, f"robot {robot} ready", TIMEOUT)
            player = replay(router_port, path, "--keys", Keys("life").obs(robot), "--run", run, "--rate", "10")
            assert player.wait(timeout=TIMEOUT) == 0, player.rest()
            assert all_in.wait(TIMEOUT), f"{len(got)} of {len(recorded_cmds)} commands came back"
        finally:
            stop(live)
        token.undeclare()
    assert got == recorded_cmds


# --- live runs -----------------------------------------------------------------------------------------------


def test_recording_a_live_world_and_robots(router_port, tmp_path):
    """`fallin world` + four `fallin robot` processes, recorded by `fallin record`; lockstep, so the recorded
    states are those of `fallin sim`."""
    run = "live"
    out = tmp_path / "live.mcap"
    common = ["--scenario", "paper-a", "--profile", "ideal", "--max-time", "1"]
    recorder = start_recorder(router_port, out, run)
    world = Merged([*FALLIN, "world", *common, "--run", run, "--connect", endpoint(router_port)])
    robots = [
        Merged([*FALLIN, "robot", "--run", run, "--id", str(i), "--connect", endpoint(router_port)])
        for i in range(1, 5)
    ]
    try:
        assert recorder.wait(timeout=90) == 0, recorder.rest()  # ended by the world's "finished" event
        world.wait(timeout=TIMEOUT)
    finally:
        for proc in (*robots, world, recorder):
            stop(proc)
    sim = tmp_path / "sim.mcap"
    assert fallin("sim", *common, "--record", str(sim), "--run", run).returncode == 1  # not converged in 1 s
    live_states = {m.data for c, m in Recording(out).messages({Keys(run).world_state})}
    sim_states = [m.data for c, m in Recording(sim).messages({Keys(run).world_state})]
    assert live_states and live_states <= set(sim_states)
    assert sim_states[-1] in live_states  # float for float, to the last tick
    done = fallin("analyze", str(out), "--json")
    (analysis,) = json.loads(done.stdout)["runs"]
    assert analysis["complete"] and analysis["convergence_source"] == "finished"
    assert analysis["n"] == 4 and all(r["messages"]["cmd"] > 0 for r in analysis["robots"])


def test_recording_a_fallin_run(tmp_path):
    out = tmp_path / "run.mcap"
    done = fallin("run", "--scenario", "paper-a", "--profile", "ideal", "--max-time", "1", "--record", str(out),
                  "--run", "fullrun", "--json", timeout=180)  # fmt: skip
    assert done.returncode in (0, 1), done.stderr
    info = json.loads(fallin("info", str(out), "--json").stdout)
    assert info["finalized"] and info["run"] == "fullrun"
    (analysis,) = json.loads(fallin("analyze", str(out), "--json").stdout)["runs"]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert analysis["ticks"] == summary["ticks"] and analysis["convergence_source"] == "finished"
    by_topic, _, _, metadata = read_by_topic(out)
    assert merged_metadata(metadata)["run"] == "fullrun"
    # Everything the world and the robots published is there, in order: one observation, command and status
    # per robot per tick, one world state per tick, and the run's events.
    keys, ticks = Keys("fullrun"), summary["ticks"]
    for rid in range(1, 5):
        for key, kind in ((keys.obs(rid), Observation), (keys.cmd(rid), Command), (keys.status(rid), Status)):
            assert [wire.decode(m.data, kind).tick for m in by_topic[key]] == list(range(ticks)), key
    assert [wire.decode(m.data, WorldState).tick for m in by_topic[keys.world_state]] == list(range(1, ticks + 1))
    kinds = [wire.decode(m.data, Event).kind for m in by_topic[keys.world_events]]
    assert kinds[0] == "started" and kinds[-1] == "finished"
    # Publish times are the senders' zenoh timestamps, taken before the recorder received the message.
    with out.open("rb") as stream:
        times = [(message.publish_time, message.log_time) for _, _, message in make_reader(stream).iter_messages()]
    assert times and all(publish <= log + 5_000_000 for publish, log in times)
    assert sum(publish != log for publish, log in times) > 0.9 * len(times)
