"""fallin's MCAP files: the writer both recorders share (`Recorder`, used by `fallin record` and
`fallin sim --record`) and the reader every tool shares (`Recording`, used by `fallin info`, `fallin replay` and
`fallin analyze`).

What a file holds
-----------------
* One channel per zenoh key, its topic the key itself (e.g. `fallin/<run>/robot/3/obs`, no leading slash),
  message encoding "json", the payload exactly the bytes that travelled (`agents.wire.encode`). Each message
  type has one schema, named after the type's JSON Schema title (`fallin.obs`, `fallin.world_state`, ...), schema
  encoding "jsonschema", its data `agents.wire.schema_bytes(type)`. A key of the run that is no wire channel is
  still recorded, on a channel without schema.
* Log time = when the message was received (ns since the Unix epoch; for `fallin sim --record`, the simulated
  time in ns since the start: see the metadata's `clock`). Publish time = the sender's zenoh timestamp (ns), or
  the log time when the sender put none.
* `fallin/<run>/foxglove/scene`: a `foxglove.SceneUpdate` (the JSON Schema is Foxglove's own, shipped as
  tools/schemas/foxglove.SceneUpdate.json) derived from each world state: every robot a 0.44 m x 0.38 m box
  (`CubePrimitive`) in frame "world", with its id as a text label. Open the file in Foxglove and add a 3D panel.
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
import math
import os
import shlex
import sys
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, BinaryIO

from mcap.exceptions import EndOfFile
from mcap.reader import SeekingReader
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from agents import controllers, wire
from agents.wire import Keys, WireError, WorldState
from world.scenario import BodyParams

SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
METADATA_NAME = "fallin"
CHUNK_SIZE = 4 * 1024 * 1024
"""Largest uncompressed chunk (bytes); chunks are closed sooner by the flush timer."""
FLUSH_INTERVAL = 0.5
"""Seconds between chunk flushes: the most a killed recorder loses."""
SCENE_SCHEMA_NAME = "foxglove.SceneUpdate"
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

_BODY = BodyParams()
ROBOT_BOX = (_BODY.length, _BODY.width, 0.25)
"""Size of a robot's box in the scene (m): the Pioneer's footprint, and a height."""


class RecordingError(Exception):
    """A file that is not a readable fallin recording; the message is one line a user can act on."""


def scene_topic(run: str) -> str:
    return f"{Keys(run).prefix}/foxglove/scene"


def alive_topic(run: str) -> str:
    return f"{Keys(run).prefix}/alive"


def foxglove_scene_schema() -> bytes:
    """Foxglove's JSON Schema of foxglove.SceneUpdate, byte for byte as shipped in tools/schemas."""
    return (resources.files("tools") / "schemas" / "foxglove.SceneUpdate.json").read_bytes()


def alive_schema_bytes() -> bytes:
    return json.dumps(ALIVE_SCHEMA, separators=(",", ":")).encode()


def alive_payload(key: str, kind: str) -> bytes:
    """The payload of the alive channel for a liveliness change ("put" or "delete") of `key`."""
    if kind not in ("put", "delete"):
        raise ValueError(f"liveliness kind must be put or delete, not {kind!r}")
    return json.dumps({"key": str(key), "kind": kind}, separators=(",", ":")).encode()


def _time(ns: int) -> dict[str, int]:
    ns = max(int(ns), 0)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def _pose(x: float, y: float, z: float, heading: float) -> dict[str, Any]:
    half = heading / 2.0
    return {
        "position": {"x": x, "y": y, "z": z},
        "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)},
    }


def scene_update(state: WorldState, stamp_ns: int) -> bytes:
    """A foxglove.SceneUpdate (JSON) showing `state`: one entity per robot, a box and its id as a label."""
    length, width, height = ROBOT_BOX
    stamp = _time(stamp_ns)
    entities = []
    for robot in sorted(state.robots, key=lambda r: r.id):
        color = _color(0.16, 0.47, 0.85) if robot.active else _color(0.55, 0.55, 0.55)
        entities.append(
            {
                "timestamp": stamp,
                "frame_id": "world",
                "id": f"robot/{robot.id}",
                "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": False,
                "metadata": [{"key": "active", "value": "true" if robot.active else "false"}],
                "arrows": [],
                "cubes": [
                    {
                        "pose": _pose(robot.x, robot.y, height / 2, robot.heading),
                        "size": {"x": length, "y": width, "z": height},
                        "color": color,
                    }
                ],
                "spheres": [],
                "cylinders": [],
                "lines": [],
                "triangles": [],
                "texts": [
                    {
                        "pose": _pose(robot.x, robot.y, height + 0.15, 0.0),
                        "billboard": True,
                        "font_size": 14.0,
                        "scale_invariant": True,
                        "color": _color(1.0, 1.0, 1.0),
                        "text": str(robot.id),
                    }
                ],
                "models": [],
            }
        )
    return json.dumps({"deletions": [], "entities": entities}, separators=(",", ":")).encode()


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
        self.counts: dict[str, int] = {}
        self._stream: BinaryIO = open(self.path, "wb" if overwrite else "xb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._closed = False
        self._writer.start(profile="", library=f"fallin {versions()['fallin_version']}")
        self._writer.add_metadata(METADATA_NAME, dict(metadata))
        self._writer.flush()
        self._last_flush = time.monotonic()

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def _schema(self, name: str, data: bytes) -> int:
        schema_id = self._schemas.get(name)
        if schema_id is None:
            schema_id = self._schemas[name] = self._writer.register_schema(name, SCHEMA_ENCODING, data)
        return schema_id

    def _channel(self, topic: str) -> int:
        channel_id = self._channels.get(topic)
        if channel_id is not None:
            return channel_id
        kind = self.keys.channel_kind(topic)
        if topic == scene_topic(self.keys.run):
            schema_id, encoding, meta = self._schema(SCENE_SCHEMA_NAME, foxglove_scene_schema()), "json", {}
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
        if self.scene and key == self.keys.world_state:
            try:
                state = wire.decode(payload, WorldState)
            except WireError:
                state = None
            if state is not None:
                self._add(scene_topic(self.keys.run), scene_update(state, publish), log_time, publish)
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


# ------------------------------------------------------------------------------------------------------ reading


@dataclass
class ChannelInfo:
    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    count: int = 0


@dataclass
class Overview:
    """What `fallin info` shows: from the summary of a finalized file, else from a linear scan."""

    path: Path
    size: int
    finalized: bool
    problem: str | None
    messages: int
    start: int | None
    end: int | None
    channels: list[ChannelInfo]
    schemas: list[Schema]
    metadata: dict[str, str]
    clock: str
    run: str | None

    @property
    def duration(self) -> float:
        if self.start is None or self.end is None:
            return 0.0
        return (self.end - self.start) / 1e9


@dataclass
class _ScanState:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    messages: int = 0
    footer: bool = False
    problem: str | None = None
    done: bool = False


def _describe(exc: BaseException) -> str:
    if isinstance(exc, EndOfFile):
        return "the file ends inside a record, truncated"
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class Recording:
    """An MCAP file opened for reading. Raises RecordingError when it is no MCAP file at all (missing, a
    directory, unreadable, empty, wrong magic). `finalized` tells whether it ends with a summary and footer.
    `messages()` reads linearly, in file order (which is receipt order), up to the first unreadable record; then
    `incomplete` and `problem` say what stopped it."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise RecordingError(f"{self.path}: no such file")
        if self.path.is_dir():
            raise RecordingError(f"{self.path}: is a directory, not an MCAP file")
        try:
            with open(self.path, "rb") as stream:
                head = stream.read(len(MAGIC))
                self.size = os.fstat(stream.fileno()).st_size
                self.finalized, self._summary = self._read_summary(stream)
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot read: {exc.strerror or exc}") from None
        if not head:
            raise RecordingError(f"{self.path}: empty file, not an MCAP recording")
        if head != MAGIC:
            what = "too short to be" if len(head) < len(MAGIC) else "not"
            raise RecordingError(f"{self.path}: {what} an MCAP file (no MCAP magic at the start)")
        self._state = _ScanState()

    def _read_summary(self, stream: BinaryIO):
        """(finalized, summary or None): finalized when the file ends with a valid footer and magic."""
        try:
            stream.seek(-len(MAGIC), os.SEEK_END)
            if stream.read(len(MAGIC)) != MAGIC:
                return False, None
            stream.seek(0)
            reader = SeekingReader(stream, record_size_limit=self.size + 1)
            return True, reader.get_summary()
        except Exception:  # any damage at the end: not finalized
            return False, None

    @property
    def incomplete(self) -> bool:
        """After a full `messages()` pass: the file was not finalized or could not be read to its end."""
        return not self.finalized or self._state.problem is not None

    @property
    def problem(self) -> str | None:
        return self._state.problem

    def messages(self, topics: set[str] | None = None) -> Iterator[tuple[Channel, Message]]:
        """(channel, message) in file order; stops quietly at the first damaged or truncated record."""
        state = self._state = _ScanState()
        try:
            stream = open(self.path, "rb")  # noqa: SIM115 - closed below
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot read: {exc.strerror or exc}") from None
        with stream:
            records = StreamReader(stream, record_size_limit=max(self.size, 1)).records
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    break
                except Exception as exc:  # truncated or damaged: what came before stands
                    state.problem = _describe(exc)
                    break
                if isinstance(record, Message):
                    channel = state.channels.get(record.channel_id)
                    if channel is None:
                        state.problem = f"message on unknown channel {record.channel_id}"
                        break
                    state.messages += 1
                    if topics is None or channel.topic in topics:
                        yield channel, record
                elif isinstance(record, Channel):
                    state.channels[record.id] = record
                elif isinstance(record, Schema):
                    state.schemas[record.id] = record
                elif isinstance(record, Metadata):
                    state.metadata.append(record)
                elif isinstance(record, Footer):
                    state.footer = True
        if self.finalized and not state.footer and state.problem is None:
            state.problem = "no footer reached"
        state.done = True

    def scan_all(self) -> None:
        for _ in self.messages():
            pass

    def overview(self) -> Overview:
        """Channels, counts, times, schemas and metadata. A finalized file answers from its summary; another
        is scanned to its last readable record. Raises RecordingError if it is no fallin recording."""
        summary = self._summary
        stats = summary.statistics if summary is not None else None
        if self.finalized and summary is not None and stats is not None:
            with open(self.path, "rb") as stream:
                try:
                    meta_records = list(SeekingReader(stream).iter_metadata())
                except Exception as exc:
                    raise RecordingError(f"{self.path}: damaged metadata: {_describe(exc)}") from None
            schemas = dict(summary.schemas)
            channels = []
            for channel in summary.channels.values():
                schema = schemas.get(channel.schema_id)
                channels.append(
                    ChannelInfo(
                        channel.id,
                        channel.topic,
                        channel.message_encoding,
                        schema.name if schema else "",
                        schema.encoding if schema else "",
                        count=stats.channel_message_counts.get(channel.id, 0),
                    )
                )
            start = stats.message_start_time if stats.message_count else None
            end = stats.message_end_time if stats.message_count else None
            messages, problem = stats.message_count, None
        else:
            counts: dict[int, ChannelInfo] = {}
            start = end = None
            for channel, message in self.messages():
                info = counts.get(channel.id)
                if info is None:
                    schema = self._state.schemas.get(channel.schema_id)
                    info = counts[channel.id] = ChannelInfo(
                        channel.id,
                        channel.topic,
                        channel.message_encoding,
                        schema.name if schema else "",
                        schema.encoding if schema else "",
                    )
                info.count += 1
                start = message.log_time if start is None else min(start, message.log_time)
                end = message.log_time if end is None else max(end, message.log_time)
            for channel in self._state.channels.values():  # channels declared but without messages
                if channel.id not in counts:
                    schema = self._state.schemas.get(channel.schema_id)
                    counts[channel.id] = ChannelInfo(
                        channel.id,
                        channel.topic,
                        channel.message_encoding,
                        schema.name if schema else "",
                        schema.encoding if schema else "",
                    )
            channels = sorted(counts.values(), key=lambda c: c.id)
            schemas = dict(self._state.schemas)
            meta_records = self._state.metadata
            messages, problem = self._state.messages, self._state.problem
        metadata: dict[str, str] = {}
        for record in meta_records:
            if record.name == METADATA_NAME:
                metadata.update(record.metadata)
        fallin_topics = [c.topic for c in channels if c.topic.startswith(wire.ROOT + "/")]
        if not metadata and not fallin_topics:
            if not channels and problem is not None:
                raise RecordingError(f"{self.path}: truncated before any fallin data: {problem}")
            if channels:
                shown = ", ".join(sorted(c.topic for c in channels)[:3])
                raise RecordingError(f"{self.path}: not a fallin recording: no fallin channels (it has {shown})")
            raise RecordingError(f"{self.path}: not a fallin recording: no fallin channels and no fallin metadata")
        run = metadata.get("run") or (fallin_topics[0].split("/")[1] if fallin_topics else None)
        return Overview(
            path=self.path,
            size=self.size,
            finalized=self.finalized,
            problem=problem,
            messages=messages,
            start=start,
            end=end,
            channels=sorted(channels, key=lambda c: c.topic),
            schemas=[schemas[k] for k in sorted(schemas)],
            metadata=metadata,
            clock=metadata.get("clock", WALL_CLOCK),
            run=run,
        )


def open_recording(path: str | os.PathLike[str]) -> tuple[Recording, Overview]:
    """Open `path` and read its overview; RecordingError for anything that is not a fallin recording."""
    recording = Recording(path)
    return recording, recording.overview()


def status_line(overview: Overview) -> str:
    """'finalized' or 'incomplete (not finalized): N messages readable'."""
    if overview.finalized and overview.problem is None:
        return "finalized"
    if overview.finalized:
        return f"incomplete (damaged: {overview.problem}): {overview.messages} messages readable"
    return f"incomplete (not finalized): {overview.messages} messages readable"


# ------------------------------------------------------------------------------------------- the in-process sim


def sim_time_ns(t: float) -> int:
    """A simulated time (s) as a log time (ns since the start of the run)."""
    return max(round(t * 1e9), 0)


class SimRecording:
    """Records `tools.sim.simulate` into `path`, as `fallin record` would record the same run over zenoh: pass
    `observe` among simulate's observers, then `finish(report)`. Every message is `wire.encode`d on the keys of
    run `run`; the clock is simulated time. It writes the initial world state and a "started" event first, each
    tick's observations, commands and statuses (log time = the observations' time) and the world state after
    the tick, and a "finished" event carrying the summary at the end. It only reads what it is given."""

    def __init__(self, path: str | os.PathLike[str], run: str, scenario: Any, *, argv: list[str] | None = None) -> None:
        from world.world import World  # only the sim needs the physics

        self.keys = Keys(run)
        metadata = run_metadata(
            run,
            SIM_CLOCK,
            scenario=scenario.name,
            seed=scenario.seed,
            profile=scenario.profile.name,
            argv=argv,
            extra={
                "robots": str(scenario.n),
                "tick": repr(scenario.profile.world.tick),
                "params": json.dumps(wire.params_to_dict(scenario.profile.controller), separators=(",", ":")),
            },
        )
        self.recorder = Recorder(path, run, metadata, overwrite=True)
        self._status = controllers.get(scenario.profile.controller.name).status
        initial = World(scenario).state()  # the same start simulate() builds, from its own world
        started = wire.Event(
            "started",
            tick=initial.tick,
            t=initial.t,
            detail={"scenario": scenario.name, "profile": scenario.profile.name, "seed": scenario.seed},
        )
        self._last = sim_time_ns(initial.t)
        self.recorder.write(self.keys.world_events, wire.encode(started), self._last)
        self.recorder.write(self.keys.world_state, wire.encode(initial), self._last)

    def observe(self, observations, commands, memories, state) -> None:
        keys, write, status = self.keys, self.recorder.write, self._status
        for robot_id in sorted(observations):
            obs = observations[robot_id]
            write(keys.obs(robot_id), wire.encode(obs), sim_time_ns(obs.t))
        for robot_id in sorted(commands):
            when = sim_time_ns(observations[robot_id].t) if robot_id in observations else self._last
            write(keys.cmd(robot_id), wire.encode(commands[robot_id]), when)
        for robot_id in sorted(observations):
            if robot_id in memories:
                obs = observations[robot_id]
                write(keys.status(robot_id), wire.encode(status(memories[robot_id], obs.tick)), sim_time_ns(obs.t))
        self._last = sim_time_ns(state.t)
        write(keys.world_state, wire.encode(state), self._last)

    def finish(self, report: Mapping[str, Any] | None) -> None:
        """Write the "finished" event (its detail the summary) and finalize the file."""
        try:
            if report is not None:
                detail = wire.json_safe(dict(report))
                try:
                    tick, t = int(detail.get("ticks", 0)), float(detail["sim_time"])
                    payload = wire.encode(wire.Event("finished", tick=tick, t=t, detail=detail))
                except (WireError, KeyError, TypeError, ValueError):  # a summary the wire cannot carry: say so
                    payload = wire.encode(wire.Event("finished", tick=0, t=self._last / 1e9, detail={}))
                self.recorder.write(self.keys.world_events, payload, self._last)
        finally:
            self.recorder.close()
