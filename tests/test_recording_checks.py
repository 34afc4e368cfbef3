"""Every byte of a recording is checked: the summary against the footer's CRC (a summary that fails it is not
trusted, the file is read from its chunks and reported as "damaged (summary)"), the records outside chunks
against the data section's CRC, and a record that does not parse is reported by kind and byte offset. Each
case is exit 1 from `fallin info`."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from fallin.tools.cli import main as cli
from fallin.tools.mcap.scan import FOOTER_RECORD, MAGIC


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("checks") / "sim.mcap"
    assert cli.main(["sim", "--profile", "ideal", "--max-time", "1", "--record", str(path), "--json"]) in (0, 1)
    return path


def _info(path: Path, capsys) -> tuple[int, dict]:
    code = cli.main(["info", str(path), "--json"])
    return code, json.loads(capsys.readouterr().out)


def _summary_record(data: bytes, opcode: int) -> int:
    """The byte offset of the summary record of kind `opcode`, found through the summary offsets."""
    footer = len(data) - len(MAGIC) - FOOTER_RECORD
    _, _, _, offset, _ = struct.unpack_from("<BQQQI", data, footer)
    while offset < footer:
        _, length = struct.unpack_from("<BQ", data, offset)
        group, start, _ = struct.unpack_from("<BQQ", data, offset + 9)
        if group == opcode:
            return start
        offset += 9 + length
    raise AssertionError(f"no summary group 0x{opcode:02x}")


def _write(tmp_path: Path, data: bytes | bytearray, name: str = "bad.mcap") -> Path:
    out = tmp_path / name
    out.write_bytes(bytes(data))
    return out


def test_fallin_files_carry_every_crc(recording):
    with open(recording, "rb") as stream:
        records = list(StreamReader(stream, emit_chunks=True, validate_crcs=True).records)
    [data_end] = [r for r in records if type(r).__name__ == "DataEnd"]
    [footer] = [r for r in records if type(r).__name__ == "Footer"]
    assert data_end.data_section_crc != 0 and footer.summary_crc != 0


def test_a_changed_message_count_in_the_summary_is_not_trusted(recording, tmp_path, capsys):
    code, good = _info(recording, capsys)
    assert code == 0 and good["status"] == "finalized"
    data = bytearray(recording.read_bytes())
    data[_summary_record(data, 0x0B) + 9] ^= 0x40  # Statistics: the low byte of the message count
    code, info = _info(_write(tmp_path, data), capsys)
    assert code == 1 and info["damaged"] and not info["complete"]
    assert info["status"].startswith("damaged (summary): the summary (bytes ") and "fails its CRC" in info["status"]
    assert info["messages"] == good["messages"], "read from the chunks, not the damaged count"
    assert [c["count"] for c in info["channels"]] == [c["count"] for c in good["channels"]]


def test_a_renamed_topic_in_the_summary_is_not_shown(recording, tmp_path, capsys):
    data = bytearray(recording.read_bytes())
    summary = data.rindex(b"fallin/sim/robot/3/obs")
    data[summary : summary + 3] = b"tal"
    code, info = _info(_write(tmp_path, data), capsys)
    assert code == 1 and info["summary_problem"]
    assert "fallin/sim/robot/3/obs" in {c["topic"] for c in info["channels"]}
    assert not any(c["topic"].startswith("tal") for c in info["channels"])


def test_a_changed_metadata_key_fails_the_data_section_crc(recording, tmp_path, capsys):
    data = bytearray(recording.read_bytes())
    at = data.index(b"fallin_version")
    data[at + 12 : at + 14] = b"Xn"
    code, info = _info(_write(tmp_path, data), capsys)
    assert code == 1 and info["damaged"] and info["summary_problem"] is None
    assert info["problem"].startswith("the data section fails its CRC (DataEnd record at byte ")
    assert info["status"].startswith("damaged: the data section fails its CRC")


def test_a_metadata_record_that_does_not_parse_is_damage_with_its_offset(recording, tmp_path, capsys):
    code, good = _info(recording, capsys)
    data = bytearray(recording.read_bytes())
    data[data.index(b"fallin_version") + 3] = 0xC5
    with open(recording, "rb") as stream:
        metadata = make_reader(stream).get_summary().metadata_indexes[0].offset
    code, info = _info(_write(tmp_path, data), capsys)
    assert code == 1 and info["damaged"]
    assert info["problem"].startswith(f"Metadata record at byte {metadata}: UnicodeDecodeError")
    assert info["messages"] == good["messages"], "the records after it are still read"
    assert capsys.readouterr().err == ""


def test_a_record_length_past_the_end_of_a_finalized_file_is_damage(recording, tmp_path, capsys):
    data = bytearray(recording.read_bytes())
    struct.pack_into("<Q", data, len(MAGIC) + 1, 2**40)  # the header record's length
    code, info = _info(_write(tmp_path, data), capsys)
    assert code == 1 and info["damaged"]
    assert "the Header record (1099511627776 bytes) at byte 8" in info["problem"]
