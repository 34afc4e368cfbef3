"""A finalized recording with a corrupted chunk is reported as damaged, saying where (issue 11, defect 7): `fallin
info` checks every chunk's CRC and decompression as `mcap doctor` does and exits 1, and `analyze` and `replay` say
the same instead of passing the file off as complete. A file merely cut short by a killed recorder is no damage."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from test_recording import endpoint, fallin

from fallin.tools.cli import main as cli
from fallin.tools.mcap import writer
from fallin.tools.mcap.reader import Recording


def _chunks(path: Path) -> list:
    with open(path, "rb") as stream:
        return sorted(make_reader(stream).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)


@pytest.fixture(scope="module")
def chunked(tmp_path_factory) -> Path:
    """A real run (`fallin sim --record`, two simulated seconds) rewritten with small chunks, so that damage
    to one leaves a readable prefix."""
    folder = tmp_path_factory.mktemp("damage")
    sim = folder / "sim.mcap"
    assert cli.main(["sim", "--profile", "ideal", "--max-time", "2", "--record", str(sim), "--json"]) in (0, 1)
    source = Recording(sim)
    overview = source.overview()
    out = folder / "chunked.mcap"
    with writer.Recorder(out, overview.run, overview.metadata, chunk_size=16 * 1024, scene=False) as rec:
        for channel, message in source.messages():
            rec.write(channel.topic, message.data, message.log_time, message.publish_time)
    assert len(_chunks(out)) >= 5
    return out


def _damage(source: Path, target: Path, which: int) -> tuple[object, int]:
    """A copy of `source` with 16 bytes flipped inside chunk `which`'s compressed records; that chunk's index and
    the number of messages in the chunks before it."""
    chunks = _chunks(source)
    chunk = chunks[which]
    data = bytearray(source.read_bytes())
    middle = chunk.chunk_start_offset + chunk.chunk_length - chunk.compressed_size // 2
    data[middle : middle + 16] = bytes(b ^ 0xFF for b in data[middle : middle + 16])
    target.write_bytes(data)
    with open(source, "rb") as stream:
        records = StreamReader(stream, emit_chunks=True).records
        in_file_order = [record for record in records if isinstance(record, Chunk)]
    before = sum(isinstance(r, Message) for c in in_file_order[:which] for r in breakup_chunk(c))
    return chunk, before


def test_info_reports_a_damaged_chunk_and_where(chunked, tmp_path, capsys):
    assert cli.main(["info", str(chunked)]) == 0
    assert "status    finalized" in capsys.readouterr().out
    bad = tmp_path / "bad.mcap"
    chunk, before = _damage(chunked, bad, 2)
    assert cli.main(["info", str(bad), "--json"]) == 1
    info = json.loads(capsys.readouterr().out)
    assert info["damaged"] and not info["complete"] and info["finalized"]
    start = (chunk.message_start_time - _chunks(chunked)[0].message_start_time) / 1e9
    assert info["problem"].startswith(f"chunk 3 at byte {chunk.chunk_start_offset} (messages logged {start:.3f} s")
    assert "ZstdError" in info["problem"] or "crc" in info["problem"].lower()
    assert info["messages"] == before > 0
    assert info["status"] == f"damaged: {info['problem']}; {before} messages readable before it"


def test_analyze_and_replay_say_the_file_is_damaged(chunked, tmp_path, router_port):
    bad = tmp_path / "bad.mcap"
    chunk, _ = _damage(chunked, bad, 2)
    where = f"damaged: chunk 3 at byte {chunk.chunk_start_offset}"
    analyzed = fallin("analyze", str(bad), "--json")
    assert analyzed.returncode in (0, 1), analyzed.stderr
    [report] = json.loads(analyzed.stdout)["runs"]
    assert report["status"].startswith(where) and not report["complete"]
    played = fallin("replay", str(bad), "--connect", endpoint(router_port), "--rate", "1000", "--wait-match", "0")
    assert played.returncode == 0, played.stderr
    assert f"fallin replay: {bad}: {where}" in played.stderr


def test_damage_in_the_first_chunk_leaves_nothing_to_analyze(chunked, tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    _damage(chunked, bad, 0)
    assert cli.main(["analyze", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "(the file is damaged: chunk 1 at byte " in err, err


def test_a_file_cut_short_is_incomplete_not_damaged(chunked, tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    last = _chunks(chunked)[-1]
    cut.write_bytes(chunked.read_bytes()[: last.chunk_start_offset + last.chunk_length // 2])
    assert cli.main(["info", str(cut), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert not info["damaged"] and info["status"].startswith("incomplete (not finalized)")
