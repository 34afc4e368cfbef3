"""fallin.tools.bench.codec: the table of a small real run, --old with another codec module, bad arguments."""

from __future__ import annotations

import json

from fallin.agents import wire
from fallin.tools.bench import codec


def test_rows_for_both_messages_and_operations(capsys) -> None:
    assert codec.main(["--robots", "4", "--ticks", "2", "--samples", "3", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(row["message"], row["op"]) for row in rows] == [
        ("obs", "encode"), ("obs", "decode"), ("world_state", "encode"), ("world_state", "decode"),
    ]  # fmt: skip
    for row in rows:
        assert row["json_us"] > 0 and row["wire_us"] > 0
        assert row["wire_vs_json"] == row["wire_us"] / row["json_us"]
        assert "old_us" not in row


def test_the_messages_come_from_a_lifelike_world() -> None:
    messages = codec.lifelike_messages(robots=6, ticks=2)
    obs, state = messages["obs"], messages["world_state"]
    assert isinstance(obs, wire.Observation) and obs.laser is not None and obs.tick == 2
    assert isinstance(state, wire.WorldState) and len(state.robots) == 6 and state.tick == 2


def test_old_codec_is_timed_beside(tmp_path, capsys) -> None:
    other = tmp_path / "other_wire.py"
    other.write_text("from fallin.agents.wire import decode, encode\n")
    assert codec.main(["--robots", "3", "--ticks", "1", "--samples", "2", "--old", str(other)]) == 0
    table = capsys.readouterr().out.splitlines()
    assert "old µs" in table[0] and "old/wire" in table[0]
    assert set(table[1]) == {"-", " "} and len(table) == 6  # header, rule (terminal.table), four rows


def test_bad_arguments(tmp_path, capsys) -> None:
    assert codec.main(["--robots", "1"]) == 2
    assert codec.main(["--old", str(tmp_path / "missing.py"), "--robots", "3"]) == 2
    assert "bench codec" in capsys.readouterr().err
