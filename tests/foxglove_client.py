"""A plain client of the Foxglove WebSocket protocol, for tests (not a test module), and the protobuf decoding of
Foxglove's schemas that tests of recordings share.

The protocol (github.com/foxglove/ws-protocol, docs/spec.md), as far as a subscriber needs it: the client asks
for the subprotocol "foxglove.sdk.v1" (the SDK's server answers the older name of the same protocol,
"foxglove.websocket.v1", with HTTP 400); the server sends JSON text frames `{"op": "serverInfo", ...}` and
`{"op": "advertise", "channels": [{"id", "topic", "encoding", "schemaName", "schema", "schemaEncoding"}]}` (a
protobuf schema is a base64 FileDescriptorSet), `{"op": "unadvertise", "channelIds": [...]}`; the client sends
`{"op": "subscribe", "subscriptions": [{"id": <its subscription id>, "channelId": <channel id>}]}`; then each
message comes as a binary frame: opcode 0x01, the subscription id (uint32 LE), the log time (uint64 LE, ns), the
payload.
"""

from __future__ import annotations

import base64
import contextlib
import itertools
import json
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01
_HEADER = struct.Struct("<BIQ")


def protobuf_decoder(schema_name: str, descriptor_set: bytes) -> Callable[[bytes], Any]:
    """A function from payload bytes to the decoded protobuf message `schema_name`, from its FileDescriptorSet."""
    files = descriptor_pb2.FileDescriptorSet.FromString(descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    for proto in files.file:
        pool.Add(proto)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))
    return cls.FromString


@dataclass
class Received:
    topic: str
    log_time: int
    message: Any


@dataclass
class FoxgloveClient:
    """Connects to `url`, reads every frame on a thread, and decodes the messages of the topics it subscribed to
    (JSON as dicts, protobuf as messages). Wait for what you need with `wait`."""

    url: str
    timeout: float = 20.0
    channels: dict[str, dict] = field(default_factory=dict)
    received: list[Received] = field(default_factory=list)
    server_info: dict | None = None
    closed: bool = False

    def __post_init__(self) -> None:
        self._stack = contextlib.ExitStack()  # websockets wants connect() used as a context manager
        self._ws = self._stack.enter_context(
            connect(self.url, subprotocols=[SUBPROTOCOL], open_timeout=self.timeout, max_size=None)
        )
        self._cond = threading.Condition()
        self._ids = itertools.count(1)
        self._subscriptions: dict[int, tuple[str, Callable[[bytes], Any]]] = {}
        self._thread = threading.Thread(target=self._read, name="foxglove-client", daemon=True)
        self._thread.start()

    @property
    def subprotocol(self) -> str | None:
        return self._ws.subprotocol

    def _read(self) -> None:
        try:
            for frame in self._ws:
                if isinstance(frame, str):
                    self._control(json.loads(frame))
                elif frame and frame[0] == MESSAGE_DATA:
                    _, subscription, log_time = _HEADER.unpack_from(frame)
                    topic, decode = self._subscriptions[subscription]
                    item = Received(topic, log_time, decode(bytes(frame[_HEADER.size :])))
                    with self._cond:
                        self.received.append(item)
                        self._cond.notify_all()
        except ConnectionClosed:
            pass
        finally:
            with self._cond:
                self.closed = True
                self._cond.notify_all()

    def _control(self, message: dict) -> None:
        with self._cond:
            if message.get("op") == "serverInfo":
                self.server_info = message
            elif message.get("op") == "advertise":
                for channel in message["channels"]:
                    self.channels[channel["topic"]] = channel
            elif message.get("op") == "unadvertise":
                gone = set(message["channelIds"])
                self.channels = {t: c for t, c in self.channels.items() if c["id"] not in gone}
            self._cond.notify_all()

    def wait(self, predicate: Callable[[], bool], what: str, timeout: float | None = None) -> None:
        """Block until `predicate()` holds (checked on every frame); fail the test after `timeout` seconds."""
        timeout = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        with self._cond:
            while not predicate():
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self.closed:
                    why = "the server closed the connection" if self.closed else f"{timeout:g} s"
                    raise AssertionError(f"waited in vain for {what} ({why}); channels {sorted(self.channels)}")
                self._cond.wait(remaining)

    def subscribe(self, topic: str) -> dict:
        """Wait until `topic` is advertised, subscribe to it; its channel advertisement."""
        self.wait(lambda: topic in self.channels, f"an advertisement of {topic}")
        with self._cond:
            channel = self.channels[topic]
            if channel["encoding"] == "json":
                decode: Callable[[bytes], Any] = json.loads
            else:
                assert channel["encoding"] == "protobuf" and channel["schemaEncoding"] == "protobuf", channel
                decode = protobuf_decoder(channel["schemaName"], base64.b64decode(channel["schema"]))
            subscription = next(self._ids)
            self._subscriptions[subscription] = (topic, decode)
        self._ws.send(
            json.dumps({"op": "subscribe", "subscriptions": [{"id": subscription, "channelId": channel["id"]}]})
        )
        return channel

    def messages(self, topic: str) -> list[Received]:
        with self._cond:
            return [item for item in self.received if item.topic == topic]

    def drop(self) -> None:
        """Vanish without a closing handshake, as a killed client would."""
        self._ws.socket.close()
        self._thread.join(timeout=self.timeout)

    def close(self) -> None:
        self._stack.close()
        self._thread.join(timeout=self.timeout)
