"""fallin's MCAP files: the writer both recorders share (`Recorder`, used by `fallin record` and
`fallin sim --record`); the reader every tool shares is tools/mcap/reader.py.

What a file holds
-----------------
* One channel per zenoh key, its topic the key itself (e.g. `fallin/<run>/robot/3/obs`, no leading slash),
  message encoding "json", the payload exactly the bytes that travelled (`fallin.agents.wire.encode`). Each message
  type has one schema, named after the type's JSON Schema title (`fallin.obs`, `fallin.world_state`, ...), schema
  encoding "jsonschema", its data `fallin.agents.wire.schema_bytes(type)`. A key of the run that is no wire channel is
  still recorded, on a channel without schema.
* Log time = when the message was received (ns since the Unix epoch; for `fallin sim --record`, the simulated
  time in ns since the start: see the metadata's `clock`). Publish time = the sender's zenoh timestamp (ns), or
  the log time when the sender put none.
* `fallin/<run>/foxglove/scene`: a `foxglove.SceneUpdate` derived from each world state by `fallin.tools.foxglove.scene`
  (the live view's code): every robot a box of the run's footprint (from its "started" event; the default 0.44 m x
  0.38 m Pioneer when the recording has none) in frame "world", with its id as a text label, and the start line.
  It is protobuf, with the schema Foxglove's SDK gives (schema and message encoding "protobuf"). The recorder
  leaves the sensors (lines of sight, laser) out of it: decoding every observation would cost it its
  throughput. Open the file in Foxglove and add a 3D panel.
* `fallin/<run>/alive`: liveliness changes of the run, `{"key": <token key>, "kind": "put" | "delete"}` (schema
  `fallin.alive`, ALIVE_SCHEMA).
* A metadata record named "fallin": run, clock ("wall" or "sim"), scenario, seed, profile (empty when the
  recorder does not know them), the fallin / eclipse-zenoh / mcap versions and the command line, plus any
  `--metadata k=v` a user gave. A recorder that learns more by the end (from the run's "finished" event) writes a
  second "fallin" record; readers merge them in order (`Overview.metadata`).

Plots in Foxglove: the world state carries every robot's x, so a Plot panel takes the message path
`fallin/<run>/world/state.robots[:]{id==3}.x` (robot 3's x against time). Foxglove's topic part needs quotes
when the run name holds a '.': `"fallin/my.run/world/state".robots[:]{id==3}.x`.

Chunks are zstd-compressed and closed at least every FLUSH_INTERVAL seconds (and whenever they reach
CHUNK_SIZE), then flushed to the OS, so a recorder killed with SIGKILL leaves a file that reads up to its last
chunk: at most ~FLUSH_INTERVAL of data is lost. Such a file has no summary or footer; `Recording` reads it
linearly and reports it as incomplete.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import shlex
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, BinaryIO

from mcap.writer import CompressionType, Writer

from fallin.agents import wire
from fallin.agents.wire import Keys, WireError, WorldState
from fallin.tools.cli.outputs import removed_on_failure
from fallin.tools.foxglove.scene import SCENE_ENCODING, SCENE_SCHEMA, SceneTracker, scene_topic

SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
METADATA_NAME = "fallin"
CHUNK_SIZE = 4 * 1024 * 1024
"""Largest uncompressed chunk (bytes); chunks are closed sooner by the flush timer."""
FLUSH_INTERVAL = 0.5
"""Seconds between chunk flushes: the most a killed recorder loses."""
ALIVE_SCHEMA_NAME = "fallin.alive"
WALL_CLOCK = "wall"
SIM_CLOCK = "sim"
MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))

ALIVE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": f"urn:fallin:recording:v{wire.WIRE_VERSION}:alive",
    "title": ALIVE_SCHEMA_NAME,
    "description": "A liveliness token of the run appeared (put) or went away (delete).",
    "type": "object",
    "properties": {"key": {"type": "string"}, "kind": {"type": "string", "enum": ["put", "delete"]}},
    "required": ["key", "kind"],
    "additionalProperties": False,
}


def alive_topic(run: str) -> str:
    return Keys(run).alive_channel


def alive_schema_bytes() -> bytes:
    return json.dumps(ALIVE_SCHEMA, separators=(",", ":")).encode()


def alive_payload(key: str, kind: str) -> bytes:
    """The payload of the alive channel for a liveliness change ("put" or "delete") of `key`."""
    if kind not in ("put", "delete"):
        raise ValueError(f"liveliness kind must be put or delete, not {kind!r}")
    return json.dumps({"key": str(key), "kind": kind}, separators=(",", ":")).encode()


def versions() -> dict[str, str]:
    out = {}
    for key, dist in (("fallin_version", "fallin"), ("zenoh_version", "eclipse-zenoh"), ("mcap_version", "mcap")):
        try:
            out[key] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[key] = "unknown"
    return out


def run_metadata(
    run: str,
    clock: str,
    *,
    scenario: str = "",
    seed: int | str | None = None,
    profile: str = "",
    argv: list[str] | None = None,
    extra: Mapping[str, str] | None = None,
) -> dict[str, str]:
    """The "fallin" metadata record: every value a string (MCAP metadata is string to string)."""
    data = {
        "run": run,
        "clock": clock,
        "scenario": scenario or "",
        "seed": "" if seed is None else str(seed),
        "profile": profile or "",
        **versions(),
        "command_line": shlex.join(sys.argv if argv is None else argv),
    }
    for key, value in (extra or {}).items():
        data[str(key)] = str(value)
    return data


class Recorder:
    """Writes one run's messages into an MCAP file (see the module docstring for the layout). Not thread-safe:
    one thread writes. `close()` (or leaving the `with` block) writes the summary and footer."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        run: str,
        metadata: Mapping[str, str],
        *,
        overwrite: bool = False,
        chunk_size: int = CHUNK_SIZE,
        flush_interval: float = FLUSH_INTERVAL,
        scene: bool = True,
    ) -> None:
        self.keys = Keys(run)
        self.path = Path(path)
        self.flush_interval = flush_interval
        self.scene = scene
        self._scene = SceneTracker(run, sensors=False)
        self.counts: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._closed = False
        with removed_on_failure(self.path):  # a header that could not be written is no recording
            self._stream: BinaryIO = open(self.path, "wb" if overwrite else "xb")  # noqa: SIM115 - closed in close()
            try:
                self._writer = Writer(
                    self._stream, chunk_size=chunk_size, compression=CompressionType.ZSTD, enable_data_crcs=True
                )
                self._writer.start(profile="", library=f"fallin {versions()['fallin_version']}")
                self._writer.add_metadata(METADATA_NAME, dict(metadata))
                self._writer.flush()
            except BaseException:
                self._stream.close()
                raise
        self._last_flush = time.monotonic()

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def _schema(self, name: str, data: bytes, encoding: str = SCHEMA_ENCODING) -> int:
        schema_id = self._schemas.get(name)
        if schema_id is None:
            schema_id = self._schemas[name] = self._writer.register_schema(name, encoding, data)
        return schema_id

    def _channel(self, topic: str) -> int:
        channel_id = self._channels.get(topic)
        if channel_id is not None:
            return channel_id
        kind = self.keys.channel_kind(topic)
        if topic == scene_topic(self.keys.run):
            schema_id = self._schema(SCENE_SCHEMA.name, SCENE_SCHEMA.data, SCENE_SCHEMA.encoding)
            encoding, meta = SCENE_ENCODING, {}
        elif topic == alive_topic(self.keys.run):
            schema_id, encoding, meta = self._schema(ALIVE_SCHEMA_NAME, alive_schema_bytes()), "json", {}
        elif kind is not None:
            schema_id = self._schema(wire.SCHEMAS[kind]["title"], wire.schema_bytes(kind))
            encoding, meta = MESSAGE_ENCODING, {"type": kind}
        else:  # a key of the run that is no wire channel: kept as it came, without a schema
            schema_id, encoding, meta = 0, "", {}
        channel_id = self._channels[topic] = self._writer.register_channel(topic, encoding, schema_id, meta)
        return channel_id

    def _add(self, topic: str, payload: bytes, log_time: int, publish_time: int) -> None:
        channel_id = self._channel(topic)
        count = self.counts.get(topic, 0)
        self._writer.add_message(
            channel_id, log_time=log_time, data=payload, publish_time=publish_time, sequence=count % 2**32
        )
        self.counts[topic] = count + 1

    def write(self, key: str, payload: bytes, log_time: int, publish_time: int | None = None) -> None:
        """Record `payload` as received on `key` at `log_time` (ns), sent at `publish_time` (ns, or None: the
        log time). A world state also yields its Foxglove scene."""
        publish = log_time if publish_time is None else publish_time
        self._add(key, bytes(payload), log_time, publish)
        if self.scene:
            self._scene.feed(key, payload)
        if self.scene and key == self.keys.world_state:
            try:
                state = wire.decode(payload, WorldState)
            except WireError:
                state = None
            if state is not None:
                update = self._scene.update(state, publish).encode()
                self._add(scene_topic(self.keys.run), update, log_time, publish)
        self.maybe_flush()

    def write_alive(self, key: str, kind: str, log_time: int) -> None:
        """Record a liveliness change ("put" or "delete") of `key`."""
        self._add(alive_topic(self.keys.run), alive_payload(key, kind), log_time, log_time)
        self.maybe_flush()

    def add_metadata(self, data: Mapping[str, str], name: str = METADATA_NAME) -> None:
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def maybe_flush(self) -> None:
        """Close the open chunk if FLUSH_INTERVAL has passed since the last time."""
        now = time.monotonic()
        if now - self._last_flush >= self.flush_interval:
            self.flush()

    def flush(self) -> None:
        self._writer.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Write the summary and footer and close the file (once)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._stream.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
