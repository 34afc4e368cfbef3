"""Zenoh plumbing with real processes over real sockets: a router, clients in separate processes, pub/sub,
liveliness, queries, the shared flags and environment, and clean exits on signals.

All traffic is on 127.0.0.1, on free ports, with multicast scouting off. Waits are on lines, events and queues
with timeouts, never sleeps.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import signal
import threading
import time

import pytest
import zenoh
from zenoh_helpers import client_config, expect_line, free_port, kill, spawn, start_role, start_router, stop

from fallin.tools.cli.commands import router
from fallin.tools.zenoh.config import (
    DEFAULT_CONNECT,
    ENV_CONNECT,
    ENV_LISTEN,
    ENV_MODE,
    ENV_ZENOH_CONFIG,
    ZenohConfigError,
    add_zenoh_arguments,
    effective_settings,
    zenoh_config,
)
from fallin.tools.zenoh.signals import stop_on_signals

TIMEOUT = 10.0


@pytest.fixture(autouse=True)
def clean_env(monkeypatch):
    for name in (ENV_CONNECT, ENV_LISTEN, ENV_MODE, ENV_ZENOH_CONFIG):
        monkeypatch.delenv(name, raising=False)


def parse(argv: list[str], **defaults) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser, **defaults)
    return parser.parse_args(argv)


def get(config: zenoh.Config, key: str):
    return json.loads(config.get_json(key))


# --- flags, environment, config file -------------------------------------------------------------------------


def test_defaults_client_to_local_router_without_multicast():
    config = zenoh_config(parse([]))
    assert get(config, "mode") == "client"
    assert get(config, "connect/endpoints") == [DEFAULT_CONNECT] == ["tcp/127.0.0.1:7447"]
    assert get(config, "scouting/multicast/enabled") is False


def test_environment_used_when_no_flag(monkeypatch):
    monkeypatch.setenv(ENV_CONNECT, "tcp/10.0.0.1:7447, tcp/10.0.0.2:7447")
    monkeypatch.setenv(ENV_LISTEN, "tcp/127.0.0.1:9000")
    monkeypatch.setenv(ENV_MODE, "peer")
    config = zenoh_config(parse([]))
    assert get(config, "mode") == "peer"
    assert get(config, "connect/endpoints") == ["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"]
    assert get(config, "listen/endpoints") == ["tcp/127.0.0.1:9000"]


def test_flags_override_environment(monkeypatch):
    monkeypatch.setenv(ENV_CONNECT, "tcp/10.0.0.1:7447")
    monkeypatch.setenv(ENV_LISTEN, "tcp/127.0.0.1:9000")
    monkeypatch.setenv(ENV_MODE, "peer")
    args = parse(["--connect", "tcp/127.0.0.1:1", "--connect", "tcp/127.0.0.1:2", "--listen", "tcp/127.0.0.1:3"])
    args.mode = "router"  # as if --mode router
    config = zenoh_config(args)
    assert get(config, "mode") == "router"
    assert get(config, "connect/endpoints") == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]
    assert get(config, "listen/endpoints") == ["tcp/127.0.0.1:3"]
    assert zenoh_config(parse(["--mode", "client"])).get_json("mode") == '"client"'


def test_caller_defaults_and_router_parser():
    parser = argparse.ArgumentParser()
    router.add_arguments(parser)
    settings = effective_settings(parser.parse_args([]))
    assert settings.mode == "router"
    assert settings.listen == ("tcp/127.0.0.1:7447",)
    assert settings.connect is None  # routers do not default to connecting anywhere
    assert effective_settings(parser.parse_args(["--listen", "tcp/0.0.0.0:7447"])).listen == ("tcp/0.0.0.0:7447",)


def test_config_file_is_the_base_and_flags_win(tmp_path, monkeypatch):
    path = tmp_path / "zenoh.json5"
    path.write_text(
        """{
          // comments are fine: json5
          mode: "peer",
          connect: { endpoints: ["tcp/127.0.0.1:5555"] },
          scouting: { multicast: { enabled: true } },
        }"""
    )
    from_file = effective_settings(parse(["--zenoh-config", str(path)]))
    assert (from_file.mode, from_file.connect) == ("peer", ("tcp/127.0.0.1:5555",))
    config = zenoh_config(parse(["--zenoh-config", str(path)]))
    assert get(config, "scouting/multicast/enabled") is True  # the file asked for it: respected
    overridden = zenoh_config(
        parse(["--zenoh-config", str(path), "--connect", "tcp/127.0.0.1:6666", "--mode", "client"])
    )
    assert get(overridden, "connect/endpoints") == ["tcp/127.0.0.1:6666"]
    assert get(overridden, "mode") == "client"
    monkeypatch.setenv(ENV_ZENOH_CONFIG, str(path))
    assert effective_settings(parse([])).mode == "peer"


@pytest.mark.parametrize(
    ("name", "text", "words"),
    [
        ("missing.json5", None, "cannot read"),
        ("broken.json5", "{mode: ", "line 1, column 8: expected"),
        ("unclosed.json5", '{mode: "peer"', "line 1, column 8"),
        ("junk.json5", '{mode: "peer"} junk', "line 1, column 16"),
        ("unknown.json5", "{no_such_key: 1}", "no_such_key"),
        ("badmode.conf", "{mode: 'robot'}", "robot"),
    ],
)
def test_bad_config_file_names_the_file(tmp_path, monkeypatch, name, text, words):
    path = tmp_path / name
    if text is not None:
        path.write_text(text)
    with pytest.raises(ZenohConfigError, match=str(path)) as raised:
        zenoh_config(parse(["--zenoh-config", str(path)]))
    assert words in str(raised.value)
    assert ".rs:" not in str(raised.value)  # zenoh's Rust source locations are stripped
    assert "\n" not in str(raised.value)  # one line, not zenoh's picture of the json5 parse error
    monkeypatch.setenv(ENV_ZENOH_CONFIG, str(path))
    with pytest.raises(ZenohConfigError, match=str(path)):
        zenoh_config(parse([]))


def test_bad_mode_variable_and_bad_endpoint(monkeypatch):
    monkeypatch.setenv(ENV_MODE, "robot")
    with pytest.raises(ZenohConfigError, match=ENV_MODE):
        zenoh_config(parse([]))
    monkeypatch.delenv(ENV_MODE)
    with pytest.raises(ZenohConfigError, match="not-an-endpoint"):
        zenoh_config(parse(["--connect", "not-an-endpoint"]))
    with pytest.raises(ValueError):  # ZenohConfigError is a ValueError
        zenoh_config(parse(["--listen", "nope"]))


def test_router_bad_config_exits_2(tmp_path, capsys):
    assert router.main(["--zenoh-config", str(tmp_path / "absent.json5")]) == 2
    assert "absent.json5" in capsys.readouterr().err
    broken = tmp_path / "broken.json5"
    broken.write_text("{\n  mode: 'client',\n  connect: {endpoints: [}\n}\n")
    assert router.main(["--zenoh-config", str(broken)]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"fallin router: invalid zenoh config file {broken}: line 3, column 25: "
        "expected array, boolean, null, number, object, or string"
    ]


def test_stop_on_signals_sets_the_event_and_restores_handlers():
    before = signal.getsignal(signal.SIGTERM)
    with stop_on_signals() as stopped:
        pass
    assert not stopped.is_set() and signal.getsignal(signal.SIGTERM) is before
    try:
        with stop_on_signals() as stopped:
            os.kill(os.getpid(), signal.SIGTERM)
            assert stopped.wait(TIMEOUT)
        # Stopping: a repeated signal on the way out is ignored rather than killing the process.
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGTERM, before)


# --- real processes ------------------------------------------------------------------------------------------


def test_publisher_and_subscriber_in_two_processes(router_port):
    count = 2000
    key = "fallin/test/pubsub"
    sub = start_role("sub", router_port, "--key", key, "--count", str(count))
    pub = start_role("pub", router_port, "--key", key, "--count", str(count), "--size", "200")
    try:
        assert expect_line(pub, "sent", TIMEOUT) == f"sent {count}"
        assert expect_line(sub, "received", TIMEOUT) == f"received {count} in_order=True timestamped=True"
    finally:
        pub_status, sub_status = stop(pub), stop(sub)
    assert (pub_status, sub_status) == (0, 0)


def test_liveliness_token_seen_and_lost_within_a_second_of_a_kill(router_port):
    key = "fallin/test/alive/robot-7"
    token = start_role("token", router_port, "--key", key)  # started before our session: we never fork with one
    events: queue.Queue[tuple[float, zenoh.SampleKind, str]] = queue.Queue()
    try:
        with zenoh.open(client_config(router_port)) as session:
            session.liveliness().declare_subscriber(
                "fallin/test/alive/**",
                lambda sample: events.put((time.monotonic(), sample.kind, str(sample.key_expr))),
                history=True,  # the token already exists: history reports it
            )
            _, kind, seen = events.get(timeout=TIMEOUT)
            assert (kind, seen) == (zenoh.SampleKind.PUT, key)
            killed_at = time.monotonic()
            kill(token)  # SIGKILL: no undeclare, no goodbye; the router sees the TCP link drop
            lost_at, kind, seen = events.get(timeout=TIMEOUT)
            assert (kind, seen) == (zenoh.SampleKind.DELETE, key)
            detection = lost_at - killed_at
            print(f"liveliness loss detected {detection * 1e3:.1f} ms after SIGKILL")
            assert detection < 1.5
    finally:
        if token.poll() is None:
            stop(token)


def test_liveliness_token_lost_on_graceful_exit(router_port):
    key = "fallin/test/alive/robot-8"
    token = start_role("token", router_port, "--key", key)
    events: queue.Queue[tuple[zenoh.SampleKind, str]] = queue.Queue()
    try:
        with zenoh.open(client_config(router_port)) as session:
            session.liveliness().declare_subscriber(
                key, lambda sample: events.put((sample.kind, str(sample.key_expr))), history=True
            )
            assert events.get(timeout=TIMEOUT) == (zenoh.SampleKind.PUT, key)
            assert stop(token, sig=signal.SIGTERM) == 0
            assert events.get(timeout=TIMEOUT) == (zenoh.SampleKind.DELETE, key)
    finally:
        if token.poll() is None:
            stop(token)


def test_queryable_in_one_process_answers_a_get_from_another(router_port):
    key = "fallin/test/echo"
    answering = start_role("queryable", router_port, "--key", key)
    try:
        with zenoh.open(client_config(router_port)) as session:
            # Wait until the router has told this session about the queryable, instead of retrying gets.
            querier = session.declare_querier(key, timeout=TIMEOUT)
            matched = threading.Event()
            listener = querier.declare_matching_listener(lambda status: status.matching and matched.set())
            if querier.matching_status:
                matched.set()
            assert matched.wait(TIMEOUT), "the queryable never became visible"
            replies = list(session.get(f"{key}?robot=3", payload=b"hello", timeout=TIMEOUT))
            assert len(replies) == 1
            assert replies[0].ok is not None, replies[0].err
            assert str(replies[0].ok.key_expr) == key
            assert replies[0].ok.payload.to_bytes() == b"echo:hello:robot=3"
            via_querier = [reply.ok.payload.to_bytes() for reply in querier.get(payload=b"again") if reply.ok]
            assert via_querier == [b"echo:again:"]
            listener.undeclare()
            querier.undeclare()
    finally:
        assert stop(answering) == 0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_router_exits_0_on_signal_and_leaves_nothing(sig):
    port = free_port()
    proc = start_router(port)
    client = start_role("token", port, "--key", "fallin/test/alive/x")  # the router has a live client
    try:
        assert stop(proc, sig=sig) == 0  # stop() also asserts that the process group is gone
    finally:
        assert stop(client) == 0


def test_router_on_a_taken_port_exits_1():
    port = free_port()
    first = start_router(port)
    try:
        second = spawn(["-m", "fallin.tools.cli.commands.router", "--listen", f"tcp/127.0.0.1:{port}"])
        with pytest.raises(AssertionError, match="ended"):  # never says ready
            expect_line(second, "ready", TIMEOUT)
        assert second.wait(timeout=TIMEOUT) == 1
    finally:
        assert stop(first) == 0


def test_router_runs_as_a_module_with_help():
    proc = spawn(["-m", "fallin.tools.cli.commands.router", "--help"])
    usage = expect_line(proc, "usage:", TIMEOUT)
    assert "fallin.tools.cli.commands.router" in usage
    assert proc.wait(timeout=TIMEOUT) == 0


def test_pingpong_benchmark_smoke():
    bench = spawn(["-m", "fallin.tools.bench.pingpong", "--count", "20", "--warmup", "5", "--sizes", "200"])
    header = expect_line(bench, "payload B", 2 * TIMEOUT)
    assert "median us" in header and "p99 us" in header
    rows = [expect_line(bench, "      200", TIMEOUT) for _ in range(2)]  # express off, on
    assert [row.split()[1] for row in rows] == ["no", "yes"]
    assert bench.wait(timeout=TIMEOUT) == 0  # it ends by itself, having stopped its router, ping and pong
    assert stop(bench) == 0  # (checks that nothing of its process group is left)


def test_interrupted_benchmark_exits_and_leaves_nothing():
    bench = spawn(["-m", "fallin.tools.bench.pingpong", "--count", "1000000", "--warmup", "0", "--sizes", "200"])
    measuring = expect_line(bench, "measuring:", 2 * TIMEOUT)  # its router, pong and ping are all up
    children = [int(word.rstrip(",")) for word in measuring.split()[3::3]]
    assert len(children) == 3, measuring
    assert stop(bench, sig=signal.SIGINT) == 1  # interrupted: no table
    for pid in children:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
