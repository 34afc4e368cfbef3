"""The wire contract: keys, codec round trips, strict rejection, fuzzing, and schemas that match the payloads."""

from __future__ import annotations

import copy
import json
import math
import re
import struct
from dataclasses import replace
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fallin.agents.params import ControllerParams
from fallin.agents.wire import (
    EVENT_KINDS,
    MAX_LASER_SAMPLES,
    MAX_PAYLOAD,
    MAX_ROBOTS,
    MESSAGE_TYPES,
    RUN_PATTERN,
    SCHEMAS,
    WIRE_VERSION,
    ClaimReply,
    ClaimRequest,
    Command,
    Event,
    Fiducial,
    Keys,
    LaserScan,
    Observation,
    Relative,
    RobotTruth,
    Status,
    WireError,
    WorldState,
    decode,
    encode,
    params_from_dict,
    params_to_dict,
    schema_bytes,
    schema_for,
    type_name,
)
from fallin.agents.wire.params import LEFT_OUT_WHEN

FUZZ = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
QUICK = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])

LIFELIKE = ControllerParams()
IDEAL = ControllerParams(drive="holonomic", max_speed=math.inf, dispersal_duration=0.0, collision_avoidance=False)

SAMPLES: list[Any] = [
    Observation(
        robot=3,
        tick=120,
        t=12.0,
        y=-0.25,
        heading=1.5,
        fiducials=(Fiducial(2, 1.2, -0.4), Fiducial(4, 0.0, 3.0)),
        laser=LaserScan(-math.pi / 2, math.pi / 4, 8.0, (1.0, math.inf, 0.0, 7.5, math.inf)),
    ),
    Observation(robot=1, tick=0, t=0.0, y=0.0, heading=0.0),
    Command(robot=7, tick=5, linear=0.5, lateral=-0.25, angular=1.7),
    Command(robot=MAX_ROBOTS, tick=0),
    Status(robot=2, tick=9, role="between", state="flow", seen=(1, 3)),
    Status(robot=1, tick=0, role="", state="disperse"),
    WorldState(
        tick=10,
        t=1.0,
        robots=(RobotTruth(1, 0.5, -1.0, -3.0, 0.1, 0.2, -0.3), RobotTruth(2, 1.5, 2.0, 0.0, 0.0, 0.0, 0.0, False)),
        collisions=2,
    ),
    WorldState(tick=0, t=0.0, robots=()),
    Event("started", 0, 0.0),
    Event("robot_joined", 3, 0.3, robot=5),
    Event("finished", 900, 90.0, detail={"converged": True, "order": [1, 2, 3], "time": 88.5, "x": {"y": None}}),
    ClaimRequest(),
    ClaimRequest(robot=12),
    ClaimReply(robot=4, run="paper-a.7", seed=2**64 - 1, params=params_to_dict(IDEAL)),
    ClaimReply(robot=1, run="r", seed=0, params=params_to_dict(LIFELIKE)),
]


def obj(message: Any) -> dict[str, Any]:
    """The JSON object `encode` emits for a message."""
    return json.loads(encode(message))


def raw(value: Any) -> bytes:
    return json.dumps(value).encode()


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


# --------------------------------------------------------------------------- a tiny JSON Schema validator (test only)

JSON_TYPES = {
    "null": lambda v: v is None,
    "boolean": lambda v: isinstance(v, bool),
    "integer": lambda v: type(v) is int or (type(v) is float and v.is_integer()),
    "number": lambda v: type(v) in (int, float),
    "string": lambda v: isinstance(v, str),
    "array": lambda v: isinstance(v, list),
    "object": lambda v: isinstance(v, dict),
}
SUPPORTED = {
    "$schema", "$id", "title", "description", "type", "properties", "required", "additionalProperties", "items",
    "enum", "const", "minimum", "maximum", "maxItems", "maxLength", "pattern", "anyOf",
}  # fmt: skip


def violations(schema: dict[str, Any], value: Any, path: str = "$") -> list[str]:
    """What is wrong with `value` under the subset of draft 2020-12 the wire schemas use."""
    unknown = set(schema) - SUPPORTED
    assert not unknown, f"schema uses keywords this validator does not know: {unknown}"
    out: list[str] = []
    if "type" in schema:
        types = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
        if not any(JSON_TYPES[t](value) for t in types):
            return [f"{path}: {value!r} is not of type {types}"]
    if "const" in schema and not (value == schema["const"] and type(value) is type(schema["const"])):
        out.append(f"{path}: {value!r} != const {schema['const']!r}")
    if "enum" in schema and not any(value == e and type(value) is type(e) for e in schema["enum"]):
        out.append(f"{path}: {value!r} not in {schema['enum']}")
    if "anyOf" in schema and not any(not violations(s, value, path) for s in schema["anyOf"]):
        out.append(f"{path}: {value!r} matches none of anyOf")
    if type(value) in (int, float):
        if "minimum" in schema and value < schema["minimum"]:
            out.append(f"{path}: {value!r} < {schema['minimum']}")
        if "maximum" in schema and value > schema["maximum"]:
            out.append(f"{path}: {value!r} > {schema['maximum']}")
    if isinstance(value, str):
        if "maxLength" in schema and len(value) > schema["maxLength"]:
            out.append(f"{path}: longer than {schema['maxLength']}")
        # ECMA-262 '$' only matches at the very end; Python's also before a final newline.
        if "pattern" in schema and not re.search(schema["pattern"].replace("$", r"\Z"), value):
            out.append(f"{path}: {value!r} does not match {schema['pattern']}")
    if isinstance(value, list):
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            out.append(f"{path}: more than {schema['maxItems']} items")
        if "items" in schema:
            for i, item in enumerate(value):
                out.extend(violations(schema["items"], item, f"{path}[{i}]"))
    if isinstance(value, dict):
        props = schema.get("properties", {})
        out.extend(f"{path}: missing {name!r}" for name in schema.get("required", []) if name not in value)
        for name, item in value.items():
            if name in props:
                out.extend(violations(props[name], item, f"{path}.{name}"))
            elif schema.get("additionalProperties", True) is False:
                out.append(f"{path}: additional property {name!r}")
    return out


def test_the_validator_catches_what_matters():
    schema = SCHEMAS["obs"]
    good = obj(SAMPLES[0])
    assert violations(schema, good) == []
    assert violations(schema, {**good, "extra": 1})
    assert violations(schema, {k: v for k, v in good.items() if k != "tick"})
    assert violations(schema, {**good, "robot": 0})
    assert violations(schema, {**good, "type": "cmd"})
    assert violations(schema, {**good, "heading": "north"})
    assert violations(SCHEMAS["claim_reply"], {**obj(SAMPLES[-1]), "run": "a/b"})
    assert violations(SCHEMAS["claim_reply"], {**obj(SAMPLES[-1]), "run": "ab\n"})


# ------------------------------------------------------------------------------------------- strategies

ids = st.integers(1, MAX_ROBOTS)
ticks = st.integers(0, 2**63 - 1)
times = st.floats(min_value=0.0, allow_nan=False, allow_infinity=False)
finite = st.floats(allow_nan=False, allow_infinity=False)
angles = st.floats(-2 * math.pi, 2 * math.pi)
ranges = st.floats(min_value=0.0, allow_nan=False, allow_infinity=False) | st.just(math.inf)
labels = st.text(max_size=32)
lasers = st.builds(LaserScan, angles, angles, st.floats(0.0, 1e6), st.lists(ranges, max_size=16).map(tuple))
fiducials = st.builds(Fiducial, ids, st.floats(min_value=0.0, allow_nan=False, allow_infinity=False), angles)
truths = st.builds(RobotTruth, ids, finite, finite, angles, finite, finite, finite, st.booleans())
json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | finite | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)
params = st.sampled_from([LIFELIKE, IDEAL, replace(LIFELIKE, y0=-2.5, epsilon=1e-9, max_speed=0.7)])

messages = st.one_of(
    st.builds(
        Observation, ids, ticks, times, finite, angles, st.lists(fiducials, max_size=4).map(tuple), st.none() | lasers
    ),
    st.builds(Command, ids, ticks, st.floats(-100.0, 100.0), st.floats(-100.0, 100.0), st.floats(-100.0, 100.0)),
    st.builds(Status, ids, ticks, labels, labels, st.lists(ids, max_size=4).map(tuple)),
    st.builds(WorldState, ticks, times, st.lists(truths, max_size=4).map(tuple), st.integers(0, 2**63 - 1)),
    st.builds(
        Event,
        st.sampled_from(EVENT_KINDS),
        ticks,
        times,
        st.none() | ids,
        st.dictionaries(st.text(max_size=8), json_values, max_size=4),
    ),
    st.builds(ClaimRequest, st.none() | ids),
    st.builds(
        ClaimReply,
        ids,
        st.from_regex(RUN_PATTERN, fullmatch=True),
        st.integers(0, 2**64 - 1),
        params.map(params_to_dict),
    ),
)


# ------------------------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("message", SAMPLES, ids=lambda m: type_name(m))
def test_samples_round_trip(message):
    payload = encode(message)
    assert decode(payload) == message
    assert decode(payload, expected=type(message)) == message
    assert decode(bytearray(payload)) == message
    assert decode(memoryview(payload)) == message
    assert encode(decode(payload)) == payload


def test_envelope_is_compact_json_with_version_and_type():
    payload = encode(Command(robot=7, tick=5, linear=0.5))
    assert payload == b'{"v":2,"type":"cmd","robot":7,"tick":5,"linear":0.5,"lateral":0.0,"angular":0.0}'
    assert obj(SAMPLES[0])["v"] == WIRE_VERSION


def test_laser_inf_travels_as_null_and_comes_back_inf():
    message = SAMPLES[0]
    assert obj(message)["laser"]["ranges"] == [1.0, None, 0.0, 7.5, None]
    scan = decode(encode(message)).laser
    assert scan.ranges == (1.0, math.inf, 0.0, 7.5, math.inf)
    assert isinstance(scan.ranges, tuple)


def test_decoded_lists_are_tuples():
    observation = decode(encode(SAMPLES[0]))
    assert isinstance(observation.fiducials, tuple)
    assert isinstance(observation.fiducials[0], Fiducial)
    assert isinstance(decode(encode(SAMPLES[4])).seen, tuple)
    assert isinstance(decode(encode(SAMPLES[6])).robots, tuple)
    # Lists given to encode travel as well.
    assert decode(encode(Status(1, 0, "alone", "flow", [2, 3]))).seen == (2, 3)  # type: ignore[arg-type]


def test_ints_become_floats_in_float_fields():
    command = decode(raw({"v": 1, "type": "cmd", "robot": 1, "tick": 0, "linear": 1, "lateral": 0, "angular": -2}))
    assert command == Command(1, 0, 1.0, 0.0, -2.0)
    assert type(command.linear) is float


def test_event_with_no_robot_and_detail():
    event = Event("converged", 7, 0.7)
    assert obj(event)["robot"] is None
    assert obj(event)["detail"] == {}
    assert decode(encode(event)) == event


def test_event_kind_is_validated():
    for kind in EVENT_KINDS:
        assert Event(kind, 0, 0.0).kind == kind
    with pytest.raises(WireError, match="event kind must be one of"):
        Event("exploded", 0, 0.0)


def test_claim_reply_carries_infinite_max_speed():
    reply = SAMPLES[-2]
    assert obj(reply)["params"]["max_speed"] == "inf"
    back = decode(encode(reply), expected=ClaimReply)
    assert back == reply
    assert back.controller_params() == IDEAL
    assert math.isinf(back.controller_params().max_speed)


@pytest.mark.parametrize("p", [LIFELIKE, IDEAL, replace(LIFELIKE, max_speed=3)], ids=["lifelike", "ideal", "int"])
def test_params_round_trip(p):
    data = params_to_dict(p)
    # The paper's controller goes unnamed, gain 1 throughout and the Pioneer's tick and body unsaid (the bytes of
    # wire version 1).
    assert set(data) == set(vars(ControllerParams())) - set(LEFT_OUT_WHEN)
    assert set(LEFT_OUT_WHEN) == {"name", "flow_gain_min", "flow_gain_rate", "tick", "body_length", "body_width"}
    coarse = replace(p, tick=0.2, body_length=0.6, body_width=0.5)
    assert params_from_dict(params_to_dict(coarse)) == coarse
    assert params_from_dict(data) == p
    named = params_to_dict(replace(p, name="exchange"))
    assert named["name"] == "exchange" and params_from_dict(named) == replace(p, name="exchange")
    ramped = replace(p, flow_gain_min=0.25, flow_gain_rate=0.005)
    assert params_from_dict(params_to_dict(ramped)) == ramped
    assert params_to_dict(ramped)["flow_gain_min"] == 0.25
    assert params_from_dict(json.loads(json.dumps(data, allow_nan=False))) == p


def test_params_rejections():
    good = params_to_dict(LIFELIKE)
    cases = [
        ({**good, "warp": 9.0}, "params: unknown field 'warp'"),
        ({k: v for k, v in good.items() if k != "line_gain"}, "params: missing field 'line_gain'"),
        ({**good, "line_gain": True}, "params.line_gain: must be a number, got boolean"),
        ({**good, "line_gain": "1.0"}, "params.line_gain: must be a number, got string"),
        ({**good, "line_gain": "inf"}, "params.line_gain: must be a number, got string 'inf'"),
        ({**good, "line_gain": math.nan}, "params.line_gain: must be finite"),
        ({**good, "max_speed": "nan"}, "params.max_speed: must be a number, got string 'nan'"),
        ({**good, "max_speed": math.nan}, "params.max_speed: must be finite"),
        ({**good, "max_speed": "-inf"}, "controller.max_speed must be a number > 0 (or inf)"),
        ({**good, "drive": 2}, "params.drive: must be a string"),
        ({**good, "drive": "legs"}, "controller.drive must be 'unicycle' or 'holonomic'"),
        ({**good, "collision_avoidance": 1}, "params.collision_avoidance: must be a boolean"),
        ({**good, "stop_distance": 5.0}, "stop_distance must be <= controller.avoid_distance"),
        ([1, 2], "params: must be an object, got array"),
    ]
    for data, message in cases:
        with pytest.raises(WireError, match=re.escape(message)):
            params_from_dict(data)  # type: ignore[arg-type]
    with pytest.raises(WireError, match="must be a ControllerParams"):
        params_to_dict(good)  # type: ignore[arg-type]
    # An invalid ControllerParams cannot be made, so none reaches the wire.
    with pytest.raises(ValueError, match=re.escape("controller.line_gain must be a finite number >= 0, got inf")):
        replace(LIFELIKE, line_gain=math.inf)
    with pytest.raises(ValueError, match=re.escape("controller.avoid_speed must be a finite number > 0, got -1.0")):
        replace(LIFELIKE, avoid_speed=-1.0)


@QUICK
@given(messages)
def test_any_valid_message_round_trips_and_matches_its_schema(message):
    payload = encode(message)
    back = decode(payload, expected=type(message))
    assert back == message
    assert encode(back) == payload
    assert violations(SCHEMAS[type_name(message)], json.loads(payload)) == []


@QUICK
@given(finite, finite, st.floats(-100.0, 100.0))
def test_floats_round_trip_exactly(y, x, linear):
    observation = Observation(1, 0, abs(x), y, 0.0)
    back = decode(encode(observation))
    assert bits(back.y) == bits(y) and bits(back.t) == bits(abs(x))
    assert repr(y).encode() in encode(observation)  # Python's repr: the same text in every process
    truth = decode(encode(WorldState(0, 0.0, (RobotTruth(1, x, y, 0.0, y, x, -y),)))).robots[0]
    assert (bits(truth.x), bits(truth.vy), bits(truth.omega)) == (bits(x), bits(x), bits(-y))
    assert bits(decode(encode(Command(1, 0, linear=linear))).linear) == bits(linear)
    assert bits(decode(encode(Event("started", 0, 0.0, detail={"f": [x]}))).detail["f"][0]) == bits(x)


def test_negative_zero_and_extremes_survive():
    for value in (-0.0, 5e-324, 1.7976931348623157e308, 0.1 + 0.2, -1e-300):
        assert bits(decode(encode(Observation(1, 0, 0.0, value, 0.0))).y) == bits(value)


def test_encoding_is_deterministic():
    for message in SAMPLES:
        assert encode(message) == encode(copy.deepcopy(message))


def test_a_big_observation_is_small():
    big = Observation(
        robot=64,
        tick=10**6,
        t=12345.678,
        y=0.25,
        heading=-0.5,
        fiducials=tuple(Fiducial(i, 1.25, 0.375) for i in range(1, 65)),
        laser=LaserScan(-math.pi / 2, math.pi / 179, 8.0, (3.5,) * 180),
    )
    assert len(encode(big)) < 8 * 1024 < MAX_PAYLOAD


# ------------------------------------------------------------------------------------------- type names


def test_type_names():
    expected = {
        Observation: "obs",
        Command: "cmd",
        Status: "status",
        WorldState: "world_state",
        Event: "event",
        ClaimRequest: "claim_request",
        ClaimReply: "claim_reply",
    }
    assert {cls: name for name, cls in MESSAGE_TYPES.items()} == expected
    for message in SAMPLES:
        assert type_name(message) == expected[type(message)]
        assert obj(message)["type"] == type_name(message)
    for not_a_message in (Fiducial(1, 1.0, 0.0), LaserScan(0.0, 0.1, 1.0, ()), {"type": "cmd"}, None):
        with pytest.raises(WireError, match="not a wire message"):
            type_name(not_a_message)
        with pytest.raises(WireError, match="not a wire message"):
            encode(not_a_message)


# ------------------------------------------------------------------------------------------- rejections


def mutated(message: Any, path: str, value: Any = ...) -> bytes:
    """The encoded message with the field at a dotted path ('laser.ranges.1') set to `value` (... deletes)."""
    data = obj(message)
    *parents, last = path.split(".")
    target: Any = data
    for part in parents:
        target = target[int(part)] if isinstance(target, list) else target[part]
    key: Any = int(last) if isinstance(target, list) else last
    if value is ...:
        del target[key]
    else:
        target[key] = value
    return raw(data)


OBS, CMD, STATUS, WORLD, EVENT, REPLY = SAMPLES[0], SAMPLES[2], SAMPLES[4], SAMPLES[6], SAMPLES[10], SAMPLES[-2]
TAU = repr(2 * math.pi)
CMD_TEXT = encode(CMD).decode()

REJECTIONS = [
    # The bytes and the envelope.
    (b"\xff\xfe{}", "payload is not valid UTF-8"),
    (b"{", "payload is not valid JSON"),
    (b"", "payload is not valid JSON"),
    (b'{"v":1}{"v":1}', "payload is not valid JSON"),
    (b"[" * 100_000 + b"]" * 100_000, "payload is not valid JSON"),
    (CMD_TEXT.replace('"linear":0.5', '"linear":NaN').encode(), "non-finite number NaN is not allowed"),
    (CMD_TEXT.replace('"linear":0.5', '"linear":Infinity').encode(), "non-finite number Infinity is not allowed"),
    (CMD_TEXT.replace('"linear":0.5', '"linear":-Infinity').encode(), "non-finite number -Infinity is not allowed"),
    (CMD_TEXT.replace('"linear":0.5', '"linear":1e400').encode(), "non-finite number '1e400' is not allowed"),
    (CMD_TEXT.replace('"tick":5', '"tick":' + "9" * 5000).encode(), "payload is not valid JSON"),
    (CMD_TEXT.replace('"tick":5', '"tick":5,"tick":6').encode(), "duplicate key 'tick' in JSON object"),
    (b"[]", "message must be a JSON object, got array"),
    (b'"cmd"', "message must be a JSON object, got string"),
    (b"null", "message must be a JSON object, got null"),
    (mutated(CMD, "v"), "message has no wire version field 'v'"),
    (mutated(CMD, "v", 3), "unsupported wire version 3 (this side speaks 2, reads 1, 2)"),
    (mutated(CMD, "v", True), "unsupported wire version True"),
    (mutated(CMD, "v", 1.0), "unsupported wire version 1.0"),
    (mutated(CMD, "v", "1"), "unsupported wire version '1'"),
    (mutated(CMD, "type"), "message has no 'type' field"),
    (mutated(CMD, "type", "twist"), "unknown message type 'twist'"),
    (mutated(CMD, "type", ["cmd"]), "unknown message type ['cmd']"),
    (mutated(CMD, "type", "Command"), "unknown message type 'Command'"),
    # Fields: presence and type.
    (mutated(CMD, "tick"), "cmd: missing field 'tick'"),
    (mutated(CMD, "extra", 1), "cmd: unknown field 'extra'"),
    (mutated(OBS, "fiducials.0.extra", 1), "obs.fiducials[0]: unknown field 'extra'"),
    (mutated(OBS, "laser.ranges"), "obs.laser: missing field 'ranges'"),
    (mutated(CMD, "linear", True), "cmd.linear: must be a number, got boolean True"),
    (mutated(CMD, "linear", "0.5"), "cmd.linear: must be a number, got string '0.5'"),
    (mutated(CMD, "linear", None), "cmd.linear: must be a number, got null"),
    (mutated(CMD, "tick", 5.0), "cmd.tick: must be an integer, got number 5.0"),
    (mutated(CMD, "robot", True), "cmd.robot: must be an integer, got boolean True"),
    (mutated(OBS, "fiducials", {}), "obs.fiducials: must be an array, got object"),
    (mutated(OBS, "fiducials.0", [2, 1.0, 0.0]), "obs.fiducials[0]: must be an object, got array"),
    (mutated(OBS, "laser", []), "obs.laser: must be an object, got array"),
    (mutated(STATUS, "role", 5), "status.role: must be a string, got integer 5"),
    (mutated(STATUS, "role", "\ud800"), "status.role: must be valid Unicode (no lone surrogates)"),
    (mutated(WORLD, "robots.0.active", 1), "world_state.robots[0].active: must be a boolean, got integer 1"),
    (mutated(EVENT, "detail", []), "event.detail: must be an object, got array"),
    (mutated(EVENT, "detail", {"a": "\udfff"}), "event.detail.a: must be valid Unicode"),
    # Values out of range.
    (mutated(CMD, "robot", 0), "cmd.robot: must be in [1, 1024], got 0"),
    (mutated(CMD, "robot", MAX_ROBOTS + 1), "cmd.robot: must be in [1, 1024], got 1025"),
    (mutated(OBS, "fiducials.1.id", -3), "obs.fiducials[1].id: must be in [1, 1024], got -3"),
    (mutated(STATUS, "seen.1", 0), "status.seen[1]: must be in [1, 1024], got 0"),
    (mutated(WORLD, "robots.1.id", 2000), "world_state.robots[1].id: must be in [1, 1024], got 2000"),
    (mutated(EVENT, "robot", 0), "event.robot: must be in [1, 1024], got 0"),
    (mutated(SAMPLES[11], "robot", 1025), "claim_request.robot: must be in [1, 1024], got 1025"),
    (mutated(CMD, "tick", -1), "cmd.tick: must be in [0, 9223372036854775807], got -1"),
    (mutated(CMD, "tick", 2**63), "cmd.tick: must be in [0, 9223372036854775807]"),
    (mutated(OBS, "t", -0.5), "obs.t: must be >= 0.0, got -0.5"),
    (mutated(EVENT, "t", -1), "event.t: must be >= 0.0, got -1.0"),
    (mutated(WORLD, "t", -1e-9), "world_state.t: must be >= 0.0"),
    (mutated(WORLD, "collisions", -1), "world_state.collisions: must be in [0, "),
    (mutated(CMD, "linear", 100.5), "cmd.linear: must be <= 100.0, got 100.5"),
    (mutated(CMD, "linear", -101), "cmd.linear: must be >= -100.0, got -101.0"),
    (mutated(CMD, "lateral", 1e9), "cmd.lateral: must be <= 100.0"),
    (mutated(CMD, "angular", -100.01), "cmd.angular: must be >= -100.0"),
    (mutated(OBS, "fiducials.0.range", -0.1), "obs.fiducials[0].range: must be >= 0.0, got -0.1"),
    (mutated(OBS, "fiducials.0.bearing", 6.3), f"obs.fiducials[0].bearing: must be <= {TAU}, got 6.3"),
    (mutated(OBS, "heading", -7), f"obs.heading: must be >= -{TAU}, got -7.0"),
    (mutated(WORLD, "robots.0.heading", 7.0), f"world_state.robots[0].heading: must be <= {TAU}"),
    (mutated(OBS, "laser.angle_min", -10.0), "obs.laser.angle_min: must be >= "),
    (mutated(OBS, "laser.range_max", -8.0), "obs.laser.range_max: must be >= 0.0"),
    (mutated(OBS, "laser.range_max", None), "obs.laser.range_max: must be a number, got null"),
    (mutated(OBS, "laser.ranges.2", -1.0), "obs.laser.ranges[2]: must be >= 0.0, got -1.0"),
    (mutated(OBS, "laser.ranges.2", "inf"), "obs.laser.ranges[2]: must be a number, got string 'inf'"),
    (mutated(OBS, "laser.ranges", [1.0] * (MAX_LASER_SAMPLES + 1)), "obs.laser.ranges: must have at most 4096 items"),
    (mutated(OBS, "fiducials", [obj(OBS)["fiducials"][0]] * 1025), "obs.fiducials: must have at most 1024 items"),
    (mutated(STATUS, "seen", [1] * 1025), "status.seen: must have at most 1024 items"),
    (mutated(STATUS, "role", "r" * 33), "status.role: must be at most 32 characters, got 33"),
    (mutated(STATUS, "state", "s" * 33), "status.state: must be at most 32 characters, got 33"),
    (mutated(EVENT, "kind", "exploded"), "event.kind: must be one of started, robot_joined"),
    (mutated(EVENT, "detail.deep", json.loads("[" * 40 + "]" * 40)), "nested deeper than 32"),
    (mutated(EVENT, "detail.deep", json.loads("[" * 40 + "]" * 40)), "event.detail.deep[0][0][0][0][0]"),
    (mutated(REPLY, "run", "a/b"), "claim_reply.run: must match"),
    (mutated(REPLY, "run", ""), "claim_reply.run: must match"),
    (mutated(REPLY, "seed", -1), "claim_reply.seed: must be in [0, 18446744073709551615], got -1"),
    (mutated(REPLY, "params.max_speed", "fast"), "claim_reply.params.max_speed: must be a number, got string"),
    (mutated(REPLY, "params.turbo", True), "claim_reply.params: unknown field 'turbo'"),
    (mutated(REPLY, "params.drive"), "claim_reply.params: missing field 'drive'"),
    (mutated(REPLY, "params.avoid_speed", -1.0), "claim_reply.params: invalid controller parameters"),
    (mutated(REPLY, "params", "ideal"), "claim_reply.params: must be an object, got string"),
]


@pytest.mark.parametrize(("payload", "message"), REJECTIONS, ids=[m for _, m in REJECTIONS])
def test_decode_rejects_with_a_reason(payload, message):
    with pytest.raises(WireError, match=re.escape(message)):
        decode(payload)


def test_decode_rejects_non_bytes_and_oversized():
    for payload in ('{"v":1}', None, 5, ["x"], {"v": 1}):
        with pytest.raises(WireError, match="payload must be bytes, bytearray or memoryview, got"):
            decode(payload)  # type: ignore[arg-type]
    with pytest.raises(WireError, match=f"payload too large: {MAX_PAYLOAD + 1} bytes > MAX_PAYLOAD {MAX_PAYLOAD}"):
        decode(b" " * (MAX_PAYLOAD + 1))
    padded = encode(CMD) + b" " * (MAX_PAYLOAD - len(encode(CMD)))
    assert decode(padded) == CMD  # exactly MAX_PAYLOAD is fine
    released = memoryview(encode(CMD))
    released.release()
    with pytest.raises(WireError, match="payload cannot be read"):
        decode(released)


def test_decode_checks_the_expected_type():
    with pytest.raises(WireError, match="expected a 'cmd' message, got 'obs'"):
        decode(encode(OBS), expected=Command)
    with pytest.raises(WireError, match="expected must be a message type"):
        decode(encode(OBS), expected=Fiducial)
    with pytest.raises(WireError, match="expected must be a message type"):
        decode(encode(OBS), expected=[Observation])  # type: ignore[arg-type]


def test_wire_error_is_a_value_error():
    assert issubclass(WireError, ValueError)


ENCODE_REJECTIONS = [
    (Command(1, 0, linear=math.nan), "cmd.linear: must be finite, got nan"),
    (Command(1, 0, angular=math.inf), "cmd.angular: must be finite, got inf"),
    (Command(1, 0, lateral=-100.5), "cmd.lateral: must be >= -100.0"),
    (Command(0, 0), "cmd.robot: must be in [1, 1024], got 0"),
    (Command(True, 0), "cmd.robot: must be an integer, got boolean True"),  # type: ignore[arg-type]
    (Command(1, 0.0), "cmd.tick: must be an integer, got number 0.0"),  # type: ignore[arg-type]
    (Command(1, 0, linear="1"), "cmd.linear: must be a number, got string"),  # type: ignore[arg-type]
    (Observation(1, 0, math.inf, 0.0, 0.0), "obs.t: must be finite"),
    (Observation(1, 0, 0.0, math.nan, 0.0), "obs.y: must be finite"),
    (Observation(1, 0, 0.0, 0.0, 0.0, (Fiducial(1, math.inf, 0.0),)), "obs.fiducials[0].range: must be finite"),
    (Observation(1, 0, 0.0, 0.0, 0.0, laser=LaserScan(0, 0, 1, (math.nan,))), "obs.laser.ranges[0]: must be finite"),
    (Observation(1, 0, 0.0, 0.0, 0.0, laser=LaserScan(0, 0, 1, (-math.inf,))), "obs.laser.ranges[0]: must be fin"),
    (Observation(1, 0, 0.0, 0.0, 0.0, laser=(0, 0, 1, ())), "obs.laser: must be a LaserScan, got tuple"),  # type: ignore[arg-type]
    (Observation(1, 0, 0.0, 0.0, 0.0, ({"id": 1},)), "obs.fiducials[0]: must be a Fiducial, got dict"),  # type: ignore[arg-type]
    (Status(1, 0, "x" * 33, "flow"), "status.role: must be at most 32 characters"),
    (Status(1, 0, "\ud800", "flow"), "status.role: must be valid Unicode"),
    (WorldState(0, 0.0, (RobotTruth(1, 10**400, 0, 0, 0, 0, 0),)), "world_state.robots[0].x: must be a finite number"),
    (Event("started", 0, 0.0, detail={"x": math.nan}), "event.detail.x: must be finite, got nan"),
    (Event("started", 0, 0.0, detail={1: 2}), "event.detail: object keys must be strings, got integer 1"),
    (Event("started", 0, 0.0, detail={"s": {1, 2}}), "event.detail.s: not a JSON value: set"),
    (ClaimReply(1, "a b", 0, params_to_dict(LIFELIKE)), "claim_reply.run: must match"),
    (ClaimReply(1, "r", -5, params_to_dict(LIFELIKE)), "claim_reply.seed: must be in [0, "),
    (ClaimReply(1, "r", 0, {}), "claim_reply.params: missing field"),
    (ClaimReply(1, "r", 0, LIFELIKE), "claim_reply.params: must be an object, got ControllerParams"),  # type: ignore[arg-type]
]


@pytest.mark.parametrize(("message", "reason"), ENCODE_REJECTIONS, ids=[r for _, r in ENCODE_REJECTIONS])
def test_encode_refuses_what_decode_would_reject(message, reason):
    with pytest.raises(WireError, match=re.escape(reason)):
        encode(message)


def test_encode_canonicalises_numbers_and_tuples():
    assert decode(encode(Command(1, 0, linear=1))).linear == 1.0
    event = Event("finished", 1, 1.0, detail={"order": (3, 1, 2)})
    assert decode(encode(event)).detail == {"order": [3, 1, 2]}  # detail is plain JSON: arrays are lists
    reply = ClaimReply(1, "r", 0, {**params_to_dict(IDEAL), "max_speed": math.inf, "y0": 0})
    assert decode(encode(reply)).params == params_to_dict(IDEAL)


# ------------------------------------------------------------------------------------------- fuzzing


def check_decode(payload: bytes) -> None:
    """decode either raises WireError or returns a message that re-encodes to an equal message whose JSON
    satisfies its schema, as the payload does when it is of the current version (the schemas are version 2's;
    a version-1 payload reads as version 2)."""
    try:
        message = decode(payload)
    except WireError:
        return
    again = encode(message)
    assert decode(again) == message
    assert violations(SCHEMAS[type_name(message)], json.loads(again)) == []
    read = json.loads(payload)
    if read["v"] == WIRE_VERSION:
        assert violations(SCHEMAS[type_name(message)], read) == []


@FUZZ
@given(st.binary(max_size=300))
def test_random_bytes_only_raise_wire_error(payload):
    check_decode(payload)


@FUZZ
@given(st.binary(max_size=60))
def test_random_bytes_after_a_valid_prefix(tail):
    check_decode(encode(OBS)[:-1] + tail)


any_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=10),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=10), inner, max_size=5),
    max_leaves=20,
)


@FUZZ
@given(any_json)
def test_random_json_only_raises_wire_error(value):
    check_decode(json.dumps(value).encode())


@FUZZ
@given(st.data())
def test_random_envelopes_only_raise_wire_error(data):
    name = data.draw(st.sampled_from(sorted(SCHEMAS)))
    fields = [f for f in SCHEMAS[name]["properties"] if f not in ("v", "type")]
    message: dict[str, Any] = {"v": 1, "type": name}
    for field_name in fields:
        if data.draw(st.integers(0, 9)) > 0:
            message[field_name] = data.draw(any_json)
    if data.draw(st.booleans()):
        message[data.draw(st.text(max_size=6))] = data.draw(any_json)
    check_decode(json.dumps(message).encode())


def paths(value: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(value, dict):
        for key, item in value.items():
            out.extend(paths(item, (*prefix, key)))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            out.extend(paths(item, (*prefix, index)))
    return out


@FUZZ
@given(st.data())
def test_mutated_valid_messages_only_raise_wire_error(data):
    original = obj(data.draw(st.sampled_from(SAMPLES)))
    where = data.draw(st.sampled_from(paths(original)[1:]))
    replacement = data.draw(any_json | st.sampled_from([0, -1, 1, 1025, 1e308, -0.0, "", None, True, [], {}]))
    mutant = copy.deepcopy(original)
    target = mutant
    for step in where[:-1]:
        target = target[step]
    if data.draw(st.booleans()) or not isinstance(target, dict):
        target[where[-1]] = replacement
    else:
        del target[where[-1]]
    check_decode(json.dumps(mutant).encode())


# ------------------------------------------------------------------------------------------- keys


def test_keys_of_a_run():
    keys = Keys("paper-a.seed_7")
    assert keys.run == "paper-a.seed_7"
    assert keys.prefix == "fallin/paper-a.seed_7"
    assert keys.all == "fallin/paper-a.seed_7/**"
    assert keys.obs(3) == "fallin/paper-a.seed_7/robot/3/obs"
    assert keys.cmd(3) == "fallin/paper-a.seed_7/robot/3/cmd"
    assert keys.status(1024) == "fallin/paper-a.seed_7/robot/1024/status"
    assert keys.obs_any == "fallin/paper-a.seed_7/robot/*/obs"
    assert keys.cmd_any == "fallin/paper-a.seed_7/robot/*/cmd"
    assert keys.status_any == "fallin/paper-a.seed_7/robot/*/status"
    assert keys.world_state == "fallin/paper-a.seed_7/world/state"
    assert keys.world_events == "fallin/paper-a.seed_7/world/events"
    assert keys.world_claim == "fallin/paper-a.seed_7/world/claim"
    assert keys.alive_world == "fallin/paper-a.seed_7/alive/world"
    assert keys.alive_robot(5) == "fallin/paper-a.seed_7/alive/robot/5"
    assert keys.alive_robots == "fallin/paper-a.seed_7/alive/robot/*"
    assert Keys("paper-a.seed_7") == keys


def test_relative_templates_are_the_keys():
    keys = Keys("run")
    pairs = [
        (Relative.obs(3), keys.obs(3)), (Relative.cmd(3), keys.cmd(3)), (Relative.status(3), keys.status(3)),
        (Relative.obs(), keys.obs_any), (Relative.cmd(), keys.cmd_any), (Relative.status(), keys.status_any),
        (Relative.WORLD_STATE, keys.world_state), (Relative.WORLD_EVENTS, keys.world_events),
        (Relative.WORLD_CLAIM, keys.world_claim), (Relative.ALIVE_WORLD, keys.alive_world),
        (Relative.alive_robot(7), keys.alive_robot(7)), (Relative.alive_robot(), keys.alive_robots),
        (Relative.ALIVE_ALL, keys.alive_all), (Relative.ALL, keys.all), (Relative.SCENE, keys.scene),
        (Relative.ALIVE, keys.alive_channel),
    ]  # fmt: skip
    for relative, absolute in pairs:
        assert keys.absolute(relative) == absolute
        assert keys.relative(absolute) == relative
    assert keys.alive_all == "fallin/run/alive/**"
    assert keys.scene == "fallin/run/foxglove/scene"
    assert keys.relative("fallin/other/robot/3/obs") is None
    assert keys.relative("fallin/run") is None
    for bad in (0, MAX_ROBOTS + 1, True, "3", "**"):
        with pytest.raises(WireError, match="robot id must be"):
            Relative.cmd(bad)


@pytest.mark.parametrize(
    "run", ["", "a/b", "a*", "*", "**", "$a", "a$b", "a" * 65, "-a", ".a", "_a", "a b", "é", "a\n", "a?", "a#", 5, None]
)
def test_bad_run_names_are_rejected(run):
    with pytest.raises(WireError, match="run name must match"):
        Keys(run)


@pytest.mark.parametrize("run", ["a", "0", "A" * 64, "run-1", "x.y_z-9"])
def test_good_run_names(run):
    assert Keys(run).prefix == f"fallin/{run}"


@pytest.mark.parametrize("robot_id", [0, -1, MAX_ROBOTS + 1, True, 1.0, "3", None])
def test_bad_robot_ids_in_keys(robot_id):
    keys = Keys("r")
    for make in (keys.obs, keys.cmd, keys.status, keys.alive_robot):
        with pytest.raises(WireError, match="robot id must be"):
            make(robot_id)


def test_robot_of():
    keys = Keys("run")
    for robot_id in (1, 42, MAX_ROBOTS):
        for key in (keys.obs(robot_id), keys.cmd(robot_id), keys.status(robot_id), keys.alive_robot(robot_id)):
            assert keys.robot_of(key) == robot_id
    not_robot_keys = [
        keys.world_state, keys.world_events, keys.world_claim, keys.alive_world, keys.obs_any, keys.alive_robots,
        keys.prefix, keys.all, "fallin/run/robot/03/obs", "fallin/run/robot/0/obs", "fallin/run/robot/1025/obs",
        "fallin/run/robot/+3/obs", "fallin/run/robot/3/pose", "fallin/run/robot/3/obs/x", "fallin/run/robot/3",
        "fallin/run2/robot/3/obs", "fallin/ru/robot/3/obs", "other/run/robot/3/obs", "fallin/run//robot/3/obs",
        "", "fallin/run/alive/robot/3/x", "fallin/run/robot/٣/obs",
    ]  # fmt: skip
    for key in not_robot_keys:
        assert keys.robot_of(key) is None, key
    assert Keys("run2").robot_of("fallin/run2/robot/3/obs") == 3


def test_channel_kind():
    keys = Keys("run")
    expected = {
        keys.obs(2): "obs",
        keys.cmd(2): "cmd",
        keys.status(2): "status",
        keys.obs_any: "obs",
        keys.cmd_any: "cmd",
        keys.status_any: "status",
        keys.world_state: "world_state",
        keys.world_events: "event",
        keys.world_claim: "claim_reply",
        keys.alive_world: None,
        keys.alive_robot(2): None,
        keys.alive_robots: None,
        keys.all: None,
        keys.prefix: None,
        "fallin/run/world/state/x": None,
        "fallin/run/world/pose": None,
        "fallin/run/robot/0/obs": None,
        "fallin/other/world/state": None,
    }
    for key, kind in expected.items():
        assert keys.channel_kind(key) == kind, key
        assert kind is None or kind in SCHEMAS


def test_is_alive():
    keys = Keys("run")
    assert keys.is_alive(keys.alive_world)
    assert keys.is_alive(keys.alive_robot(9))
    assert keys.is_alive(keys.alive_robots)
    for key in (keys.obs(9), keys.world_state, "fallin/other/alive/world", "fallin/run/alive/robot/0"):
        assert not keys.is_alive(key)


# ------------------------------------------------------------------------------------------- schemas


def test_every_type_has_a_schema():
    assert set(SCHEMAS) == set(MESSAGE_TYPES) == {
        "obs", "cmd", "status", "world_state", "event", "claim_request", "claim_reply",
    }  # fmt: skip
    for name, schema in SCHEMAS.items():
        assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
        assert schema["title"]
        assert schema["type"] == "object"
        assert schema["additionalProperties"] is False
        assert schema["required"] == list(schema["properties"])
        assert schema["properties"]["type"]["const"] == name
        assert schema["properties"]["v"]["const"] == WIRE_VERSION


@pytest.mark.parametrize("message", SAMPLES, ids=lambda m: type_name(m))
def test_encoded_samples_match_their_schema(message):
    data = obj(message)
    schema = schema_for(type_name(message))
    assert violations(schema, data) == []
    assert list(data) == list(schema["properties"])  # the same fields, in the same order


def test_schema_for_and_schema_bytes():
    for name in SCHEMAS:
        assert schema_for(name) == SCHEMAS[name]
        assert json.loads(schema_bytes(name)) == SCHEMAS[name]
        assert b" " not in schema_bytes(name).split(b'"description"')[0]
    schema_for("obs")["properties"].clear()
    assert SCHEMAS["obs"]["properties"]  # a copy
    with pytest.raises(WireError, match="unknown message type 'pose'"):
        schema_for("pose")
    with pytest.raises(WireError, match="unknown message type"):
        schema_bytes("Observation")
