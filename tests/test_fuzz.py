"""Property-based fuzzing of every input fallin reads: scenario documents, recordings, and the traffic on every key
a robot or the world subscribes to. The invariant: bad input is refused in one line (exit 2), damage is reported
(exit 1), never a traceback, a signal or a hang; and a run is unaffected by junk.

Hypothesis is derandomized and keeps no database, so every run (CI's included) tries the same examples.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from dataclasses import replace
from pathlib import Path

import pytest
import zenoh
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from test_distributed import TIMEOUT, converging, final_positions, processes, stop  # noqa: F401 - a fixture
from test_faults import Watcher, _send, port_of
from zenoh_helpers import client_config

from fallin.agents import settings as declarations
from fallin.agents.wire import ClaimRequest, Command, Event, Keys, Observation, WireError, decode, encode
from fallin.tools.cli import main as cli
from fallin.tools.experiments.inprocess import simulate
from fallin.tools.mcap import writer
from fallin.tools.mcap.reader import Recording
from fallin.world import scenario as sc

FUZZ = settings(
    derandomize=True,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)

# --- scenario documents ---------------------------------------------------------------------------------------

EDGES = [0, 1, -1, 0.5, 1e-12, 1e6, 1e300, 2**70, math.inf, -math.inf, math.nan, 2 * math.pi, True, "", "x"]
scalars = st.one_of(
    st.sampled_from(EDGES),
    st.booleans(),
    st.integers(),
    st.floats(),
    st.text(max_size=6),
)
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3),
    max_leaves=6,
)


def _setting(kind: type, rule: declarations.Range) -> st.SearchStrategy[object]:
    """A value for a setting: mostly of its type, near its range, sometimes anything at all."""
    typed = {
        bool: st.booleans(),
        int: st.integers(-2, 20) | st.integers(),
        float: st.floats(-1, 10) | st.sampled_from([0.0, 1e-9, 1e6, 1e300, math.inf, -math.inf, math.nan]),
        str: st.sampled_from(rule.choices or ("paper", "exchange", "ladder", "")),
    }[kind]
    return st.one_of(typed, typed, typed, values)


def _section(cls: type) -> st.SearchStrategy[dict]:
    """A few settings of a section's table, and now and then an unknown key."""
    declared = declarations.declared(cls)
    entries = [st.tuples(st.just(name), _setting(*spec)) for name, spec in declared.items()]
    entries.append(st.tuples(st.sampled_from(["bogus", "\n", ""]), values))
    return st.lists(st.one_of(entries), max_size=3).map(dict)


_ROBOTS = st.lists(st.floats(-10, 10), min_size=1, max_size=4, unique=True).map(
    lambda xs: [{"id": i + 1, "x": x} for i, x in enumerate(xs)]
)
_TOP = st.fixed_dictionaries(
    {},
    optional={
        "profile": st.sampled_from(["ideal", "lifelike"]) | values,
        "y0": _setting(float, declarations.Range()),
        "initial_offset": _setting(float, declarations.Range()),
        "epsilon": _setting(float, declarations.Range()),
        "seed": st.integers(-1, 2**64) | values,
        "max_time": _setting(float, declarations.Range()),
        "random": st.dictionaries(st.sampled_from(["count", "spacing", "spaceing"]), st.integers(-1, 6) | values),
        "colour": values,
        "robots": values,
    },
)
documents = st.builds(
    lambda robots, top, sections: {"robots": robots, **top, **sections},
    _ROBOTS,
    _TOP,
    st.fixed_dictionaries({}, optional={name: _section(cls) | values for name, (_, cls) in sc._SECTIONS.items()}),
)
"""Scenario documents: a valid line of robots, with a few settings changed, mostly to values of their type."""


def _check_document(data: object) -> None:
    """`from_dict` gives a Scenario or one ScenarioError line; a Scenario runs three ticks without an error."""
    try:
        scenario = sc.from_dict(data)  # type: ignore[arg-type]
    except sc.ScenarioError as error:
        assert "\n" not in str(error) and str(error)
        return
    if scenario.n <= 8:
        short = replace(scenario, max_time=3 * scenario.profile.world.tick)
        simulate(short, log=io.StringIO())


@settings(FUZZ, max_examples=300)
@given(documents)
def test_random_scenario_documents_load_or_are_refused_in_one_line(data: dict) -> None:
    _check_document(data)


PAPER_A = (Path(sc.__file__).parent / "scenarios" / "paper-a.toml").read_bytes()


@settings(FUZZ, max_examples=100)
@given(st.lists(st.tuples(st.integers(0, len(PAPER_A)), st.binary(max_size=4), st.integers(0, 4)), max_size=4))
def test_mutated_scenario_files_parse_or_are_refused_in_one_line(edits: list[tuple[int, bytes, int]]) -> None:
    raw = bytearray(PAPER_A)
    for at, inserted, removed in edits:  # replace `removed` bytes at `at` with `inserted`
        raw[at : at + removed] = inserted
    try:
        data = sc.parse(bytes(raw), "mutated.toml")
    except sc.ScenarioError as error:
        assert "\n" not in str(error)
        return
    _check_document(data)


# --- recordings -----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> bytes:
    """A real run (`fallin sim --record`, one simulated second) rewritten with 4 KiB chunks, so that a mutation
    lands in chunks, message indexes, metadata and the summary alike."""
    folder = tmp_path_factory.mktemp("fuzz")
    sim = folder / "sim.mcap"
    with contextlib.redirect_stdout(io.StringIO()):
        assert cli.main(["sim", "--max-time", "1", "--record", str(sim), "--json"]) in (0, 1)
    source = Recording(sim)
    overview = source.overview()
    out = folder / "chunked.mcap"
    with writer.Recorder(out, overview.run, overview.metadata, chunk_size=4096, scene=False) as rec:
        for channel, message in source.messages():
            rec.write(channel.topic, message.data, message.log_time, message.publish_time)
    return out.read_bytes()


def _info(data: bytes, folder: Path) -> tuple[int, str, str]:
    path = folder / "mutated.mcap"
    path.write_bytes(data)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(["info", str(path), "--json"])
    return code, out.getvalue(), err.getvalue()


def _reported(code: int, out: str, err: str) -> dict | None:
    """The checks every outcome passes: a JSON report (exit 0 or 1) or one line on stderr (exit 2)."""
    assert code in (0, 1, 2), code
    if code == 2:
        assert out == "" and err.count("\n") == 1 and err.startswith("fallin info: "), err
        return None
    assert err == "", err
    return json.loads(out)


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("mutations")


def test_the_unmutated_recording_is_finalized(recording, folder):
    code, out, err = _info(recording, folder)
    assert code == 0 and _reported(code, out, err)["status"] == "finalized"


@settings(FUZZ, max_examples=250)
@given(st.data())
def test_any_changed_byte_of_a_recording_is_caught(recording, folder, data):
    at = data.draw(st.integers(0, len(recording) - 1), label="offset")
    flip = data.draw(st.integers(1, 255), label="xor")
    mutated = bytearray(recording)
    mutated[at] ^= flip
    code, out, err = _info(bytes(mutated), folder)
    report = _reported(code, out, err)
    assert code != 0, f"byte {at} ^ {flip}: {report and report['status']}"
    if report is not None:
        assert report["damaged"] and not report["complete"]


def test_every_byte_of_the_head_and_the_tail_is_checked(recording, folder):
    """The places a random offset seldom hits: the magic and header, and the footer and magic at the end."""
    missed = []
    for at in [*range(64), *range(len(recording) - 64, len(recording))]:
        mutated = bytearray(recording)
        mutated[at] ^= 0x01
        code, out, err = _info(bytes(mutated), folder)
        _reported(code, out, err)
        if code == 0:
            missed.append(at)
    assert not missed, f"bytes changed without a complaint: {missed}"


@settings(FUZZ, max_examples=120)
@given(st.data())
def test_overwritten_ranges_and_cut_files_never_crash(recording, folder, data):
    cut = data.draw(st.integers(0, len(recording)), label="length")
    at = data.draw(st.integers(0, len(recording)), label="offset")
    junk = data.draw(st.binary(min_size=1, max_size=64), label="junk")
    mutated = bytearray(recording[:cut])
    mutated[at : at + len(junk)] = junk
    assume(bytes(mutated) != recording)
    code, out, err = _info(bytes(mutated), folder)
    report = _reported(code, out, err)
    if code == 0:  # only a file cut short is read without complaint, and it says so
        assert report["status"].startswith("incomplete (not finalized)"), report["status"]


# --- junk on every key a robot or the world subscribes to -----------------------------------------------------


def _mutations(valid: bytes) -> st.SearchStrategy[bytes]:
    """`valid` with a few bytes replaced, inserted or cut; or random bytes; or random JSON."""
    edit = st.tuples(st.integers(0, len(valid)), st.binary(max_size=3), st.integers(0, 3))

    def apply(edits: list[tuple[int, bytes, int]]) -> bytes:
        out = bytearray(valid)
        for at, inserted, removed in edits:
            out[at : at + removed] = inserted
        return bytes(out)

    json_values = st.recursive(
        st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
        lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
        max_leaves=8,
    )
    return st.one_of(
        st.lists(edit, min_size=1, max_size=3).map(apply),
        st.binary(max_size=200),
        json_values.map(lambda v: json.dumps(v).encode()),
    )


def test_junk_on_every_subscribed_key_leaves_the_run_as_fallin_sim(processes):  # noqa: F811
    """With the world up and robots 1-3 claimed and waiting for robot 4, hypothesis sends junk commands (the
    world's subscription), junk observations and events (the robots'), and junk claim queries (the world's
    queryable). Then robot 4 comes and the lockstep run ends on `fallin sim`'s floats, every junk command
    counted as malformed, every process exiting 0."""
    case = converging("lifelike", 4)
    run = "fuzz-junk"
    keys = Keys(run)
    router, endpoint = processes.router()
    world = processes.start("world", *case.args(), "--run", run, "--connect", endpoint, "--json")
    world.expect(r"waiting for robots")
    robots = [processes.start("robot", "--run", run, "--id", str(i), "--connect", endpoint) for i in (1, 2, 3)]
    for robot in robots:
        robot.expect(r"^robot \d+ ready")
    kinds = {
        "cmd": (Command, encode(Command(robot=1, tick=0))),
        "obs": (Observation, encode(Observation(robot=1, tick=0, t=0.0, y=0.0, heading=0.0))),
        "event": (Event, encode(Event(kind="finished", tick=0, t=0.0))),
        "claim": (ClaimRequest, encode(ClaimRequest(robot=2))),
    }
    sent = dict.fromkeys(kinds, 0)
    fed: set[int] = set()  # the robots sent junk observations
    with zenoh.open(client_config(port_of(endpoint))) as session:
        watcher = Watcher(session, keys)

        @settings(FUZZ, max_examples=40)
        @given(st.data())
        def send(data) -> None:
            kind = data.draw(st.sampled_from(sorted(kinds)), label="kind")
            cls, valid = kinds[kind]
            payloads = data.draw(st.lists(_mutations(valid), min_size=1, max_size=6), label="payloads")
            # every draw before anything is sent: hypothesis may abandon an example at any draw
            robot = data.draw(st.integers(1, 4 if kind == "cmd" else 3), label="robot")  # 4 has not come yet
            junk = []
            for payload in payloads:
                try:
                    decode(payload, cls)
                except WireError:
                    junk.append(payload)  # only what does not decode is junk: a valid message is another test's
            if kind == "claim":
                for payload in junk:  # each answered with a refusal, or not at all; never a grant
                    for reply in session.get(keys.world_claim, payload=payload, timeout=TIMEOUT):
                        assert reply.ok is None, reply.ok.payload.to_bytes()
                sent[kind] += len(junk)
                return
            key = {"cmd": keys.cmd(robot), "obs": keys.obs(robot), "event": keys.world_events}[kind]
            _send(session, [(key, payload, "") for payload in junk])
            sent[kind] += len(junk)
            if kind == "obs" and junk:
                fed.add(robot)

        try:
            send()
            robots.append(processes.start("robot", "--run", run, "--id", "4", "--connect", endpoint))
            watcher.event("finished", timeout=120)
        finally:
            watcher.close()
    assert world.finish() == 0, world.err[-20:]
    report = world.summary()
    assert final_positions(report) == final_positions(case.report)
    assert report["ticks"] == case.report["ticks"]
    assert report["rejected"] == ({"malformed": sent["cmd"]} if sent["cmd"] else {})
    assert [robot.finish(TIMEOUT) for robot in robots] == [0] * 4
    for robot in fed:
        assert any("ignored a bad observation" in line for line in robots[robot - 1].err), robots[robot - 1].err
    print(f"junk sent before the run: {sent}, observations to robots {sorted(fed)}")
    assert stop(router) == 0
