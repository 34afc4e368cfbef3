"""fallin.agents.claims: refusal reasons survive the trip through an error reply's text, and the id file a restarted
replica reads back its old id from (anything odd in it means no id, never a crash)."""

from __future__ import annotations

import pytest

from fallin.agents.claims import (
    FULL,
    NOTHING_TO_DO,
    REFUSALS,
    UNKNOWN_ROBOT,
    parse_refusal,
    read_id_file,
    refusal,
    write_id_file,
)


@pytest.mark.parametrize("reason", REFUSALS)
def test_every_refusal_reason_reads_back(reason):
    payload = refusal(reason, "run r: because: reasons")
    assert parse_refusal(payload) == (reason, f"{reason}: run r: because: reasons")


def test_a_refusal_without_a_known_reason_has_none():
    assert parse_refusal(b"run r has no free robot id") == (None, "run r has no free robot id")
    assert parse_refusal(b"fully: booked") == (None, "fully: booked")
    assert parse_refusal(b"\xff\xfe")[0] is None
    with pytest.raises(ValueError, match="must be one of"):
        refusal("busy", "no")


def test_only_full_and_finishing_mean_nothing_to_do():
    assert FULL in NOTHING_TO_DO and UNKNOWN_ROBOT not in NOTHING_TO_DO


def test_id_file_round_trip_and_bad_contents(tmp_path):
    path = tmp_path / "robot.id"
    assert read_id_file(path, "swarm-1") is None  # no file yet
    write_id_file(path, "swarm-1", 7)
    assert read_id_file(path, "swarm-1") == 7
    assert read_id_file(path, "swarm-2") is None  # another run's id
    assert [p.name for p in tmp_path.iterdir()] == ["robot.id"]
    for junk in ("", "swarm-1", "swarm-1 0", "swarm-1 1025", "swarm-1 x", "a/b 3", "swarm-1 3 4", "\xff"):
        path.write_text(junk, encoding="utf-8")
        assert read_id_file(path, "swarm-1") is None, junk
    path.unlink()
    path.mkdir()  # unreadable as a file
    assert read_id_file(path, "swarm-1") is None
