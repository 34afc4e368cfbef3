"""Golden bytes: one representative instance of every wire message and the exact payload it travels as.

The version-1 bytes were written by the hand-made codec of wire version 1 (agents/wire.py at 0733ba2). Version 2
writes the same bytes with "v":2 and, in an observation, the odometry after the laser; any codec that speaks
version 2 must write exactly these bytes, so recordings, ACL-filtered routers and other processes see the
same payload for the same message, and it must still read the version-1 bytes as the same message. Float text
is Python's repr (1e-07, 1e+16, 2.5e-05, -0.0), a laser beam without a return is null, ints stay ints and float
fields written as floats.
"""

from __future__ import annotations

import json
import math
from typing import Any

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fallin.agents.params import ControllerParams
from fallin.agents.wire import (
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
    WireError,
    WorldState,
    decode,
    encode,
    params_to_dict,
    type_name,
)

IDEAL = ControllerParams(drive="holonomic", max_speed=math.inf, dispersal_duration=0.0, collision_avoidance=False)

GOLDEN_V1: list[tuple[Any, bytes]] = [
    (
        Observation(
            robot=82,
            tick=5,
            t=0.5,
            y=-0.22996423535291477,
            heading=1.5707963267948966,
            fiducials=(
                Fiducial(30, 3.0132928670175194, 1.441030618404306),
                Fiducial(32, 1e-07, -1.5850676757634758),
                Fiducial(1024, 12.0, -0.0),
            ),
            laser=LaserScan(
                -1.5707963267948966,
                0.017453292519943295,
                8.0,
                (math.inf, 0.1, 2.5e-05, 0.0001, 1e-05, 7.999999999999999, math.inf, 0.0, 5e-324, 3.0),
            ),
        ),
        b'{"v":1,"type":"obs","robot":82,"tick":5,"t":0.5,"y":-0.22996423535291477,'
        b'"heading":1.5707963267948966,"fiducials":[{"id":30,"range":3.0132928670175194,'
        b'"bearing":1.441030618404306},{"id":32,"range":1e-07,"bearing":-1.5850676757634758},{"id":1024,'
        b'"range":12.0,"bearing":-0.0}],"laser":{"angle_min":-1.5707963267948966,'
        b'"angle_increment":0.017453292519943295,"range_max":8.0,"ranges":[null,0.1,2.5e-05,0.0001,1e-05,'
        b"7.999999999999999,null,0.0,5e-324,3.0]}}",
    ),
    (
        Observation(robot=1, tick=0, t=0.0, y=0.0, heading=0.0),
        b'{"v":1,"type":"obs","robot":1,"tick":0,"t":0.0,"y":0.0,"heading":0.0,"fiducials":[],"laser":null}',
    ),
    (
        Command(robot=7, tick=5, linear=0.5, lateral=-0.25, angular=1.7),
        b'{"v":1,"type":"cmd","robot":7,"tick":5,"linear":0.5,"lateral":-0.25,"angular":1.7}',
    ),
    (
        Command(robot=3, tick=2**63 - 1, linear=-1.2353816228821875e-17, lateral=0.0, angular=99.99999999999999),
        b'{"v":1,"type":"cmd","robot":3,"tick":9223372036854775807,"linear":-1.2353816228821875e-17,'
        b'"lateral":0.0,"angular":99.99999999999999}',
    ),
    (
        Status(robot=2, tick=9, role="between", state="flow", seen=(1, 3)),
        b'{"v":1,"type":"status","robot":2,"tick":9,"role":"between","state":"flow","seen":[1,3]}',
    ),
    (
        Status(robot=1, tick=0, role='é "q" \\ \n\t\x01\x7f\u2028😀', state="", seen=()),
        b'{"v":1,"type":"status","robot":1,"tick":0,'
        b'"role":"\xc3\xa9 \\"q\\" \\\\ \\n\\t\\u0001\x7f\xe2\x80\xa8\xf0\x9f\x98\x80","state":"",'
        b'"seen":[]}',
    ),
    (
        WorldState(
            tick=10,
            t=1234567.125,
            robots=(
                RobotTruth(
                    1,
                    48.0,
                    -0.09087656487913973,
                    1.5707963267948966,
                    -1.2353816228821875e-17,
                    -0.20175312975827941,
                    0.0,
                ),
                RobotTruth(
                    2, 1e16, -1.7976931348623157e308, -6.283185307179586, 1e22, 123456789012345678.0, 1e-300, False
                ),
            ),
            collisions=2,
        ),
        b'{"v":1,"type":"world_state","tick":10,"t":1234567.125,"robots":[{"id":1,"x":48.0,'
        b'"y":-0.09087656487913973,"heading":1.5707963267948966,"vx":-1.2353816228821875e-17,'
        b'"vy":-0.20175312975827941,"omega":0.0,"active":true},{"id":2,"x":1e+16,'
        b'"y":-1.7976931348623157e+308,"heading":-6.283185307179586,"vx":1e+22,"vy":1.2345678901234568e+17,'
        b'"omega":1e-300,"active":false}],"collisions":2}',
    ),
    (
        WorldState(tick=0, t=0.0, robots=()),
        b'{"v":1,"type":"world_state","tick":0,"t":0.0,"robots":[],"collisions":0}',
    ),
    (
        Event("started", 0, 0.0),
        b'{"v":1,"type":"event","kind":"started","tick":0,"t":0.0,"robot":null,"detail":{}}',
    ),
    (
        Event("robot_lost", 3, 0.30000000000000004, robot=5),
        b'{"v":1,"type":"event","kind":"robot_lost","tick":3,"t":0.30000000000000004,"robot":5,"detail":{}}',
    ),
    (
        Event(
            "finished",
            900,
            90.0,
            detail={
                "converged": True,
                "order": [3, 1, 2],
                "time": 88.5,
                "x": {"y": None},
                "tiny": 1e-07,
                "big": 10**20,
                "s": 'a"b',
                "nested": [[], {}],
            },
        ),
        b'{"v":1,"type":"event","kind":"finished","tick":900,"t":90.0,"robot":null,'
        b'"detail":{"converged":true,"order":[3,1,2],"time":88.5,"x":{"y":null},"tiny":1e-07,'
        b'"big":100000000000000000000,"s":"a\\"b","nested":[[],{}]}}',
    ),
    (ClaimRequest(), b'{"v":1,"type":"claim_request","robot":null}'),
    (ClaimRequest(robot=12), b'{"v":1,"type":"claim_request","robot":12}'),
    (
        ClaimReply(robot=4, run="paper-a.7", seed=2**64 - 1, params=params_to_dict(IDEAL)),
        b'{"v":1,"type":"claim_reply","robot":4,"run":"paper-a.7","seed":18446744073709551615,'
        b'"params":{"y0":0.0,"epsilon":0.0,"drive":"holonomic","max_speed":"inf","avoid_speed":0.1,'
        b'"avoid_turn_rate":0.5,"avoid_distance":1.0,"stop_distance":0.5,"avoid_duration_min":1.0,'
        b'"avoid_duration_max":2.0,"occlusion_speed":0.2,"dispersal_duration":0.0,"dispersal_speed":0.6,'
        b'"heading_gain":2.0,"max_turn_rate":1.7,"line_gain":1.0,"reverse":true,'
        b'"avoid_half_angle":1.0471975511965976,"avoid_min_speed":0.1,"collision_avoidance":false,'
        b'"infer_neighbours":true,"occlusion_sweep":10.0,"integration":"euler","fiducial_range_noise":0.0,'
        b'"fiducial_bearing_noise":0.0,"unbiased_squares":true}}',
    ),
]


def version_2(payload: bytes, message: Any) -> bytes:
    """The version-2 bytes of a message whose version-1 bytes are `payload`."""
    assert payload.startswith(b'{"v":1,')
    payload = b'{"v":2,' + payload[len(b'{"v":1,') :]
    return payload[:-1] + b',"odometry":null}' if isinstance(message, Observation) else payload


ODOMETRY = Observation(
    robot=3, tick=12, t=1.2, y=0.25, heading=-3.5, odometry=Odometry(-1.5e-05, 0.25, -7.000000000000001)
)
GOLDEN = [(message, version_2(payload, message)) for message, payload in GOLDEN_V1] + [
    (
        ODOMETRY,
        b'{"v":2,"type":"obs","robot":3,"tick":12,"t":1.2,"y":0.25,"heading":-3.5,"fiducials":[],"laser":null,'
        b'"odometry":{"x":-1.5e-05,"y":0.25,"heading":-7.000000000000001}}',
    )
]


@pytest.mark.parametrize(
    ("message", "payload"), GOLDEN_V1, ids=[f"{type_name(m)}-{i}" for i, (m, _) in enumerate(GOLDEN_V1)]
)
def test_version_1_bytes_still_read(message: Any, payload: bytes) -> None:
    assert decode(payload) == message


def test_a_version_1_observation_cannot_carry_odometry() -> None:
    payload = b'{"v":1,"type":"obs","robot":1,"tick":0,"t":0.0,"y":0.0,"heading":0.0,"fiducials":[],"laser":null,'
    with pytest.raises(WireError, match=r"obs\.odometry is not a field of wire version 1"):
        decode(payload + b'"odometry":null}')


@pytest.mark.parametrize(("message", "payload"), GOLDEN, ids=[f"{type_name(m)}-{i}" for i, (m, _) in enumerate(GOLDEN)])
def test_golden_bytes(message: Any, payload: bytes) -> None:
    assert encode(message) == payload
    assert decode(payload) == message


def test_every_message_type_has_a_golden_payload() -> None:
    assert {type_name(m) for m, _ in GOLDEN} == set(MESSAGE_TYPES)


def reference(message: Any) -> bytes:
    """The payload as the standard library writes it (repr floats, inf as null): an oracle for any float."""
    body = msgspec.to_builtins(message)
    laser = body.get("laser")
    if laser is not None:
        laser["ranges"] = [None if r == math.inf else r for r in laser["ranges"]]
    return json.dumps({"v": 2, **body}, separators=(",", ":"), ensure_ascii=False).encode()


floats = st.floats(allow_nan=False, allow_infinity=False)
small = st.builds(lambda m, e: m * 10.0**e, st.floats(-10.0, 10.0), st.integers(-12, 20))


@settings(max_examples=300, deadline=None)
@given(st.lists(floats | small, min_size=7, max_size=7), st.floats(0.0, 1e6) | small.map(abs))
def test_float_text_is_python_repr(values: list[float], positive: float) -> None:
    x, y, vx, vy, omega, a, b = values
    state = WorldState(3, positive, (RobotTruth(1, x, y, 0.5, vx, vy, omega),))
    assert encode(state) == reference(state)
    scan = LaserScan(-1.0, 0.01, 8.0, (positive, math.inf, abs(a)))
    obs = Observation(2, 7, positive, b, 0.25, (Fiducial(1, abs(a), 0.5),), scan, Odometry(x, y, a))
    assert encode(obs) == reference(obs)
    command = Command(1, 2, max(-100.0, min(100.0, a)), max(-100.0, min(100.0, b)), 0.0)
    assert encode(command) == reference(command)
