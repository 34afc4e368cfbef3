"""Slices of a recording, behind `fallin cat` (JSON lines) and `fallin filter` (a new MCAP file): the messages
of the chosen keys in a time window (tools/mcap/select.py), read part by part from a file or a split recording
(tools/mcap/parts.py), each with its channel's schema."""

from __future__ import annotations

import base64
import json
import os
import shlex
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Channel, Message, Schema
from mcap.writer import CompressionType, Writer

from fallin.tools.mcap.overview import Overview
from fallin.tools.mcap.parts import SplitRecording
from fallin.tools.mcap.reader import Recording
from fallin.tools.mcap.select import KeySelection, TimeWindow
from fallin.tools.mcap.writer import CHUNK_SIZE, MESSAGE_ENCODING, METADATA_NAME, versions

FILTER_METADATA = "fallin.filter"
"""The metadata record `fallin filter` adds: its source, keys, window and command line."""


@dataclass
class Slice:
    """What to take from a recording: keys and window, and (after `messages`) how many were read and kept."""

    select: KeySelection = field(default_factory=KeySelection)
    window: TimeWindow = field(default_factory=TimeWindow)
    read: int = 0
    kept: int = 0

    def messages(
        self, recording: Recording | SplitRecording, first: int | None
    ) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """(schema, channel, message) of the slice, in file order, part after part (a damaged or cut-short part
        ends it: `recording.problem` then says where)."""
        low, high = self.window.bounds(first)
        parts = recording.by_part() if isinstance(recording, SplitRecording) else [recording]
        for part in parts:
            schemas = {schema.id: schema for schema in part.overview(verify=False).schemas}
            for channel, message in part.messages():
                self.read += 1
                if low <= message.log_time <= high and self.select(channel.topic):
                    self.kept += 1
                    yield schemas.get(channel.schema_id), channel, message


def json_line(schema: Schema | None, channel: Channel, message: Message, first: int | None) -> str:
    """One message as a JSON object on one line: t (s from the first message), log and publish time (ns),
    topic, sequence, schema, and the message itself (decoded JSON) or its bytes in base64 (`data_base64`)."""
    out: dict[str, object] = {
        "t": round((message.log_time - (first or 0)) / 1e9, 9),
        "log_time": message.log_time,
        "publish_time": message.publish_time,
        "topic": channel.topic,
        "sequence": message.sequence,
        "schema": schema.name if schema is not None else "",
    }
    decoded = None
    if channel.message_encoding == MESSAGE_ENCODING:
        try:
            decoded = json.loads(message.data)
        except (ValueError, UnicodeDecodeError):
            out["error"] = "not JSON"
    if decoded is not None:
        out["message"] = decoded
    else:
        out["data_base64"] = base64.b64encode(message.data).decode()
    return json.dumps(out, separators=(",", ":"))


class _Copier:
    """Schemas and channels of the source (by part and id) registered once each in the output, by content."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.schemas: dict[tuple[str, str, bytes], int] = {}
        self.channels: dict[tuple[str, str, int, tuple], int] = {}

    def channel(self, schema: Schema | None, channel: Channel) -> int:
        schema_id = 0
        if schema is not None:
            skey = (schema.name, schema.encoding, bytes(schema.data))
            schema_id = self.schemas.get(skey) or self.writer.register_schema(*skey)
            self.schemas[skey] = schema_id
        ckey = (channel.topic, channel.message_encoding, schema_id, tuple(sorted(channel.metadata.items())))
        channel_id = self.channels.get(ckey)
        if channel_id is None:
            channel_id = self.channels[ckey] = self.writer.register_channel(
                channel.topic, channel.message_encoding, schema_id, dict(channel.metadata)
            )
        return channel_id


def write_filtered(
    recording: Recording | SplitRecording, overview: Overview, out: str | os.PathLike[str], chosen: Slice, keys: dict
) -> None:
    """Write the slice of `recording` into `out`: a finalized MCAP file (zstd chunks, summary, footer) with the
    schemas and channels its messages use, the run's "fallin" metadata, and a FILTER_METADATA record saying how it
    was cut (`keys`: the command line's choices)."""
    with open(Path(out), "wb") as stream:
        writer = Writer(stream, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD, enable_data_crcs=True)
        writer.start(profile="", library=f"fallin {versions()['fallin_version']}")
        writer.add_metadata(METADATA_NAME, dict(overview.metadata))
        copier = _Copier(writer)
        for schema, channel, message in chosen.messages(recording, overview.start):
            writer.add_message(
                copier.channel(schema, channel),
                log_time=message.log_time,
                data=message.data,
                publish_time=message.publish_time,
                sequence=message.sequence,
            )
        provenance = {
            "source": str(overview.path),
            **{name: json.dumps(value) for name, value in keys.items()},
            "read": str(chosen.read),
            "kept": str(chosen.kept),
            "command_line": shlex.join(sys.argv),
        }
        writer.add_metadata(FILTER_METADATA, provenance)
        writer.finish()
