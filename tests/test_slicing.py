"""Recordings people can slice: `fallin record --keys/--exclude`, split recordings (`--split-size`,
`--split-duration`) read as one run, `fallin cat` and `fallin filter`, on real runs.

The live test runs a router, `fallin world` and four `fallin robot` processes (lockstep, so the run is
deterministic) recorded at once by three `fallin record` processes: one whole, one split by size, one split by
duration and limited by keys. Every file is read back with mcap's own reader as well as with `fallin info`.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader
from test_recording import TIMEOUT, Merged, endpoint, start_recorder
from zenoh_helpers import FALLIN, fallin, stop

from fallin.agents import wire
from fallin.agents.wire import Keys, WorldState
from fallin.tools.mcap.parts import existing_parts, part_path
from fallin.tools.mcap.select import KeySelection, SelectionError, TimeWindow

RUN = "slices"
KEYS = ["robot/*/cmd", "world/**"]
EXCLUDE = ["robot/4/**"]


def independent(path: Path) -> tuple[dict[str, int], dict[str, str], set[str]]:
    """mcap's reader on `path`: per-topic counts from its summary (which must be there, and agree with the
    messages), the merged "fallin" metadata, and the metadata record names."""
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, f"{path} has no summary"
        counted: dict[str, int] = {}
        for schema, channel, _ in reader.iter_messages():
            counted[channel.topic] = counted.get(channel.topic, 0) + 1
            assert channel.message_encoding != "json" or schema is not None, f"{channel.topic} lost its schema"
        by_summary = {
            summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items() if n
        }
        assert by_summary == counted
        metadata: dict[str, str] = {}
        names = set()
        for record in reader.iter_metadata():
            names.add(record.name)
            if record.name == "fallin":
                metadata.update(record.metadata)
    return counted, metadata, names


def info(path: Path) -> dict:
    done = fallin("info", str(path), "--json")
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def counts(report: dict) -> dict[str, int]:
    return {c["topic"]: c["count"] for c in report["channels"] if c["count"]}


def steady(by_topic: dict[str, int]) -> dict[str, int]:
    """Counts without the liveliness channel: the tokens' deletes as the run ends race each recorder's own end
    (on the "finished" event), so two recorders of one run may hold different numbers of them."""
    return {topic: n for topic, n in by_topic.items() if topic != Keys(RUN).alive_channel}


@pytest.fixture(scope="module")
def live(router_port, tmp_path_factory) -> dict[str, Path]:
    """One lockstep run (paper-a, ideal, 1 s) recorded whole, split by size, and split by duration with keys."""
    out = tmp_path_factory.mktemp("live")
    files = {"whole": out / "whole.mcap", "sized": out / "sized.mcap", "timed": out / "timed.mcap"}
    recorders = [
        start_recorder(router_port, files["whole"], RUN),
        start_recorder(router_port, files["sized"], RUN, "--split-size", "64K"),
        start_recorder(
            router_port, files["timed"], RUN, "--split-duration", "0.4", "--keys", *KEYS, "--exclude", *EXCLUDE
        ),
    ]
    common = ["--scenario", "paper-a", "--profile", "ideal", "--max-time", "1", "--run", RUN]
    world = Merged([*FALLIN, "world", *common, "--connect", endpoint(router_port)])
    robots = [
        Merged([*FALLIN, "robot", "--run", RUN, "--id", str(i), "--connect", endpoint(router_port)])
        for i in range(1, 5)
    ]
    try:
        for recorder in recorders:  # each ends by itself on the world's "finished" event
            assert recorder.wait(timeout=90) == 0, recorder.rest()
        world.wait(timeout=TIMEOUT)
    finally:
        for proc in (*robots, world, *recorders):
            stop(proc)
    return files


def test_a_split_recording_is_the_whole_run_in_valid_parts(live):
    whole, sized = live["whole"], live["sized"]
    parts = existing_parts(sized)
    assert len(parts) >= 3 and parts[0] == part_path(sized, 0) and not sized.exists()
    merged: dict[str, int] = {}
    for index, part in enumerate(parts):
        report = info(part)
        assert report["complete"] and report["metadata"]["part"] == str(index) and report["run"] == RUN
        counted, metadata, _ = independent(part)
        assert metadata["part"] == str(index)
        for topic, n in counted.items():
            merged[topic] = merged.get(topic, 0) + n
        if index < len(parts) - 1:  # every part but the last ends past its size, by at most a chunk or so
            assert part.stat().st_size >= 64 * 1024
    assert steady(merged) == steady(independent(whole)[0])
    joined = info(sized)  # the name of the split recording: its parts as one run
    assert joined["complete"] and joined["metadata"]["parts"] == str(len(parts))
    assert counts(joined) == merged and joined["messages"] == sum(merged.values())
    assert steady(counts(joined)) == steady(counts(info(whole)))
    assert joined["metadata"]["ended"] == "finished"


def test_analyze_and_replay_take_the_parts_as_one_run(live, router_port):
    whole, sized = live["whole"], live["sized"]
    reports = [json.loads(fallin("analyze", str(path), "--json").stdout)["runs"][0] for path in (whole, sized)]
    for report in reports:
        report.pop("file")
    assert reports[0] == reports[1] and reports[0]["ticks"] == 200
    replayed = [
        fallin("replay", str(path), "--run", f"again-{i}", "--rate", "20", "--connect", endpoint(router_port))
        for i, path in enumerate((whole, sized))
    ]
    assert [done.returncode for done in replayed] == [0, 0], replayed[1].stderr
    lines = [done.stdout.splitlines()[0].replace("again-1", "again-0") for done in replayed]
    assert lines[0] == lines[1] and lines[0].startswith("replayed ")


def test_record_keys_exclude_and_split_duration(live):
    timed, whole = live["timed"], live["whole"]
    parts = existing_parts(timed)
    assert len(parts) >= 2
    keys, select = Keys(RUN), KeySelection.parse(RUN, KEYS, EXCLUDE)
    expected = {topic: n for topic, n in independent(whole)[0].items() if select(topic)}
    assert keys.cmd(1) in expected and keys.cmd(4) not in expected and keys.world_state in expected
    scene = f"fallin/{RUN}/foxglove/scene"  # drawn from each world state recorded, so it comes along
    assert steady(counts(info(timed))) == {**steady(expected), scene: expected[keys.world_state]}
    for part in parts[:-1]:  # each part spans less than its duration plus one message gap
        with part.open("rb") as stream:
            stats = make_reader(stream).get_summary().statistics
        assert stats.message_end_time - stats.message_start_time < 0.4e9


def test_cat_prints_one_json_line_per_message(live):
    whole = live["whole"]
    done = fallin("cat", str(whole), "--keys", "world/state", "--start", "0.2", "--end", "0.6")
    assert done.returncode == 0, done.stderr
    lines = [json.loads(line) for line in done.stdout.splitlines()]
    assert lines and {line["topic"] for line in lines} == {Keys(RUN).world_state}
    assert all(0.2 <= line["t"] <= 0.6 for line in lines)
    ticks = [wire.decode(json.dumps(line["message"]).encode(), WorldState).tick for line in lines]
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))  # none lost, none repeated, in order
    everything = fallin("cat", str(live["sized"]))  # a split recording, every message; the scene as base64
    rows = [json.loads(line) for line in everything.stdout.splitlines()]
    assert len(rows) == info(live["sized"])["messages"]
    assert all(("message" in row) != ("data_base64" in row) for row in rows)
    assert any(row["schema"] == "foxglove.SceneUpdate" and "data_base64" in row for row in rows)


def test_filter_writes_a_valid_mcap_of_the_slice(live, tmp_path):
    whole, out = live["whole"], tmp_path / "cut.mcap"
    done = fallin("filter", str(whole), str(out), "--keys", "world/**", "robot/2/*", "--exclude", "robot/2/obs",
                  "--start", "0.25", "--end", "0.75")  # fmt: skip
    assert done.returncode == 0, done.stderr
    counted, metadata, names = independent(out)
    keys = Keys(RUN)
    assert set(counted) <= {keys.world_state, keys.world_events, keys.cmd(2), keys.status(2)}
    assert keys.world_state in counted and keys.cmd(2) in counted
    assert metadata["run"] == RUN and "fallin.filter" in names
    cat = fallin("cat", str(whole), "--keys", "world/**", "robot/2/*", "--exclude", "robot/2/obs",
                 "--start", "0.25", "--end", "0.75")  # fmt: skip
    assert len(cat.stdout.splitlines()) == sum(counted.values())
    assert done.stdout.startswith(f"kept {sum(counted.values())} of ")
    report = info(out)
    assert report["complete"] and report["run"] == RUN and counts(report) == counted
    analysis = json.loads(fallin("analyze", str(out), "--json").stdout)["runs"][0]
    last = json.loads([line for line in cat.stdout.splitlines() if keys.world_state in line][-1])
    assert analysis["n"] == 4 and analysis["ticks"] == last["message"]["tick"]
    joined = tmp_path / "joined.mcap"  # no option: the parts of a split recording become one file
    assert fallin("filter", str(live["sized"]), str(joined)).returncode == 0
    assert independent(joined)[0] == counts(info(live["sized"]))


@pytest.mark.parametrize(
    "argv, message",
    [
        (["cat", "{f}", "--keys", "robot//cmd"], "--keys 'robot//cmd' is not a valid zenoh key expression"),
        (["cat", "{f}", "--start", "5", "--end", "1"], "--end 1 is before --start 5"),
        (["cat", "{f}", "--start", "-1"], "--start must be a number of seconds >= 0"),
        (["filter", "{f}", "{p}"], "exists (pass --force to overwrite it)"),
        (["filter", "{f}", "{f}", "--force"], "it is the input"),
        (["filter", "{s}", "{p}", "--force"], "it is the input"),
        (["cat", "{d}/none.mcap"], "no such file"),
        (["record", "{d}/r.mcap", "--run", "x", "--split-size", "10"], "at least 4096 bytes"),
        (["record", "{d}/r.mcap", "--run", "x", "--split-size", "12Q"], "wants bytes, or a number with K, M or G"),
        (["record", "{d}/r.mcap", "--run", "x", "--split-duration", "0"], "--split-duration must be"),
        (["record", "{d}/r.mcap", "--run", "x", "--exclude", "a/**/**/$*"], "--exclude"),
    ],
)
def test_bad_slices_exit_2_with_one_line(live, tmp_path, argv, message):
    names = {"f": live["whole"], "s": live["sized"], "p": part_path(live["sized"], 0), "d": tmp_path}
    done = fallin(*(arg.format(**names) for arg in argv))
    assert done.returncode == 2 and message in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert not (tmp_path / "r-000.mcap").exists()


def test_selection_and_window_by_hand():
    select = KeySelection.parse("r", ["robot/*/cmd", "fallin/r/world/state"], ["robot/4/*"])
    assert select("fallin/r/robot/1/cmd") and select("fallin/r/world/state")
    assert not select("fallin/r/robot/4/cmd") and not select("fallin/r/robot/1/obs")
    assert not select("fallin/other/robot/1/cmd")
    assert KeySelection()("anything/at/all")
    assert TimeWindow(1.0, 2.5).bounds(10) == (1_000_000_010, 2_500_000_010)
    assert TimeWindow().bounds(None) == (-1, 2**64)
    with pytest.raises(SelectionError):
        TimeWindow(float("nan"))
