"""The wire contract: the messages a robot receives and sends, their keys, codec and schemas.

This package owns the whole contract: the zenoh key expressions of a run (`Keys`, and `Relative` for the same
keys relative to the run), the message types (`messages`: frozen msgspec Structs with their bounds), the JSON
codec (`encode`, `decode`) and the JSON Schemas of every message (`SCHEMAS`). Nothing else builds a key string
or a payload by hand. A payload is compact UTF-8 JSON `{"v": WIRE_VERSION, "type": <type name>, ...fields}`;
floats are written as Python's repr writes them, so they round-trip exactly, and a laser beam without a return
(math.inf) is written as null. `decode` validates strictly and raises only `WireError`, whatever the bytes.

Modules: `contract` (limits, WireError), `keys`, `messages`, `params` (ControllerParams on the wire),
`checks` and `explain` (the contract's error messages), `codec`, `schemas`.
"""

from fallin.agents.wire.codec import decode, encode, json_safe, type_name
from fallin.agents.wire.contract import (
    EVENT_KINDS,
    MAX_ANGLE,
    MAX_DETAIL_DEPTH,
    MAX_LABEL,
    MAX_LASER_SAMPLES,
    MAX_PAYLOAD,
    MAX_ROBOTS,
    MAX_SPEED,
    MAX_TURN,
    READABLE_VERSIONS,
    ROOT,
    RUN_PATTERN,
    WIRE_VERSION,
    WireError,
)
from fallin.agents.wire.keys import ANY, Keys, Relative, check_robot_id, check_run
from fallin.agents.wire.messages import (
    MESSAGE_TYPES,
    ClaimReply,
    ClaimRequest,
    Command,
    Event,
    Fiducial,
    LaserScan,
    Observation,
    Odometry,
    RobotTruth,
    Status,
    WorldState,
)
from fallin.agents.wire.params import params_from_dict, params_to_dict
from fallin.agents.wire.schemas import SCHEMAS, schema_bytes, schema_for

__all__ = [
    "ANY",
    "EVENT_KINDS",
    "MAX_ANGLE",
    "MAX_DETAIL_DEPTH",
    "MAX_LABEL",
    "MAX_LASER_SAMPLES",
    "MAX_PAYLOAD",
    "MAX_ROBOTS",
    "MAX_SPEED",
    "MAX_TURN",
    "MESSAGE_TYPES",
    "READABLE_VERSIONS",
    "ROOT",
    "RUN_PATTERN",
    "SCHEMAS",
    "WIRE_VERSION",
    "ClaimReply",
    "ClaimRequest",
    "Command",
    "Event",
    "Fiducial",
    "Keys",
    "LaserScan",
    "Observation",
    "Odometry",
    "Relative",
    "RobotTruth",
    "Status",
    "WireError",
    "WorldState",
    "check_robot_id",
    "check_run",
    "decode",
    "encode",
    "json_safe",
    "params_from_dict",
    "params_to_dict",
    "schema_bytes",
    "schema_for",
    "type_name",
]
