"""Who may publish what: `fallin acl` configs on a real router, with real processes on 127.0.0.1.

* A process authenticated as robot-2 is refused by the router when it publishes robot 3's commands or status,
  the world's observations or world keys, declares robot 3's liveliness token, or subscribes to robot 3's
  observations; it may do each of these for robot 2 (the control that shows the refusals are the ACL's).
* A whole run with an impostor (`fallin robot --id 3` holding robot-2's credentials) and a process flooding robot
  3's command key ends exactly as `fallin sim`: robot 3 is unaffected, and the world never received one of them.
* A wrong password, an unknown user or no credentials at all: the session cannot open (the router refuses the
  link during the handshake; zenoh.open raises at once, `fallin robot` exits 1).
* Two runs on one router, one with per-id robot users and one with identical replicas sharing a robot user, both
  end as `fallin sim`, and neither sees the other's traffic.
* TLS: a router listening on tls/127.0.0.1 with a certificate of a CA made here with openssl; clients with the CA
  exchange messages (by name, tls/localhost, and by address); clients without it, or with another CA, cannot join.
* Mutual TLS (`fallin acl --tls-*`): each user gets a client certificate of the swarm's CA and the router requires
  one; a client with valid credentials but no certificate, or a certificate of another CA, cannot open a session.

"Never received" is shown without sleeping: the refused messages are followed, on the same session, by a fence
that is allowed. zenoh keeps the order of one session's messages through the router, so once the fence has
arrived, a refused message would have arrived before it.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import zenoh
from netns import NsProcess, stop_all
from zenoh_helpers import FALLIN, expect_line, fallin, fallin_child, free_port, spawn, stop

from fallin.agents.wire import Command, Keys, encode
from fallin.tools.zenoh import acl

REPO = Path(__file__).resolve().parent.parent
RUN = f"sec-{os.getpid()}"
ROBOTS = 4
TIMEOUT = 10.0
START_TIMEOUT = 30.0
"""Seconds for a process to come up (python, numpy, zenoh: slow on a loaded 2-core machine)."""
RUN_TIMEOUT = 120.0
# A quick run that converges (paper-a, lifelike, seed 1: about 240 ticks for 4 robots, 150 for 3).
SCENARIO = ["--scenario", "paper-a", "--profile", "lifelike", "--seed", "1"]

FLOOD = r"""
import argparse, sys, threading
import zenoh
from fallin.agents.wire import Command, encode
from fallin.tools.zenoh.config import add_zenoh_arguments
from fallin.tools.zenoh.session import open_session
from fallin.tools.zenoh.signals import stop_on_signals

parser = argparse.ArgumentParser()
parser.add_argument("--key", required=True)
parser.add_argument("--robot", type=int, required=True)
parser.add_argument("--blind", action="store_true", help="put without waiting for a matching subscriber")
add_zenoh_arguments(parser)
args = parser.parse_args()
with stop_on_signals() as stopped, open_session(args) as session:
    publisher = session.declare_publisher(args.key)
    matched = threading.Event()
    listener = publisher.declare_matching_listener(lambda status: status.matching and matched.set())
    if publisher.matching_status.matching or args.blind:
        matched.set()
    if not matched.wait(15):
        print("error: no subscriber matches", flush=True)
        sys.exit(3)
    print("ready", flush=True)
    sent = 0
    while not stopped.wait(0.002):  # valid commands for every tick 0..299, over and over, until stopped
        publisher.put(encode(Command(robot=args.robot, tick=sent % 300, linear=2.0, angular=1.0)))
        sent += 1
        if sent % 200 == 0:
            print(f"sent {sent}", flush=True)
    listener.undeclare()
"""
"""The attacker: publishes valid commands for --robot on --key every 2 ms until stopped, once a subscriber matches
(zenoh drops puts that no known subscriber wants; so "ready" means: authenticated, and it sees the world's
subscriber), or at once with --blind."""


def _sim(robots: int) -> dict[str, Any]:
    done = fallin("sim", *SCENARIO, "--robots", str(robots), "--json", timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def _make_acl(out: Path, *args: str) -> Path:
    done = fallin("acl", "--out", str(out), *args)
    assert done.returncode == 0, done.stderr
    return out


def _start_router(config: Path, listen: str) -> subprocess.Popen:
    proc = fallin_child("router", "--listen", listen, "--zenoh-config", str(config))
    try:
        expect_line(proc, "ready")
    except BaseException:
        stop(proc)
        raise
    return proc


def _config(endpoint: str, file: Path | None = None, **auth: str) -> zenoh.Config:
    """A client config: `file` (json5) if given, then client mode, `endpoint`, no scouting, and usrpwd `auth`."""
    config = zenoh.Config.from_file(str(file)) if file else zenoh.Config()
    config.insert_json5("mode", json.dumps("client"))
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    if auth:
        config.insert_json5("transport/auth/usrpwd", json.dumps(auth))
    return config


class Inbox:
    """Samples of a callback subscriber: (key, payload) in arrival order, and a wait for a given payload."""

    def __init__(self) -> None:
        self.items: list[tuple[str, bytes]] = []
        self._cond = threading.Condition()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self._cond:
            self.items.append((str(sample.key_expr), sample.payload.to_bytes()))
            self._cond.notify_all()

    def wait_for(self, payload: bytes, timeout: float = TIMEOUT) -> None:
        with self._cond:
            if not self._cond.wait_for(lambda: any(p == payload for _, p in self.items), timeout):
                raise AssertionError(f"{payload!r} never arrived; got {self.items}")

    def wait_until(self, predicate: Callable[[list[tuple[str, bytes]]], bool], timeout: float = TIMEOUT) -> None:
        with self._cond:
            if not self._cond.wait_for(lambda: predicate(self.items), timeout):
                raise AssertionError(f"still waiting; got {self.items}")

    def payloads(self) -> list[bytes]:
        with self._cond:
            return [payload for _, payload in self.items]


# --- the generated files --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def acl_dir(tmp_path_factory) -> Path:
    return _make_acl(tmp_path_factory.mktemp("acl"), "--run", RUN, "--robots", str(ROBOTS), "--robot-users", "both")


@pytest.fixture(scope="module")
def router(acl_dir):
    """A router with the generated access control and passwords, on 127.0.0.1; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = _start_router(acl_dir / "router.json5", endpoint)
    try:
        yield endpoint
    finally:
        assert stop(proc) == 0


@pytest.fixture
def sessions(acl_dir, router):
    """open(user) -> a client session with that user's generated config; all closed at the end."""
    opened: list[zenoh.Session] = []

    def open_as(user: str) -> zenoh.Session:
        session = zenoh.open(_config(router, acl_dir / f"{user}.json5"))
        opened.append(session)
        return session

    yield open_as
    for session in opened:
        session.close()


def test_acl_writes_a_router_config_and_one_client_config_per_user(acl_dir, tmp_path):
    users = ["world", "recorder", *(f"robot-{i}" for i in range(1, ROBOTS + 1)), "robot"]
    dictionary = dict(line.split(":", 1) for line in (acl_dir / "credentials.txt").read_text().splitlines())
    assert sorted(dictionary) == sorted(users)
    assert len(set(dictionary.values())) == len(users), "passwords must differ"
    for user in users:
        path = acl_dir / f"{user}.json5"
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, f"{path} holds a password: readable by its owner only"
        auth = json.loads(zenoh.Config.from_file(str(path)).get_json("transport/auth/usrpwd"))
        assert (auth["user"], auth["password"]) == (user, dictionary[user])
    assert stat.S_IMODE((acl_dir / "credentials.txt").stat().st_mode) == 0o600
    router_config = zenoh.Config.from_file(str(acl_dir / "router.json5"))
    assert json.loads(router_config.get_json("transport/auth/usrpwd/dictionary_file")) == str(
        (acl_dir / "credentials.txt").resolve()
    )
    control = json.loads(router_config.get_json("access_control"))
    assert control["enabled"] and control["default_permission"] == "deny"
    assert {subject["usernames"][0] for subject in control["subjects"]} == set(users)

    # Given passwords are used; unknown users, existing files and half a TLS setup are refused.
    given = tmp_path / "users.txt"
    given.write_text("# mine\nrobot-1:s3cret-one\n")
    out = _make_acl(tmp_path / "given", "--run", "x", "--robots", "2", "--users", str(given), "--config-dir", "/etc/f")
    assert "robot-1:s3cret-one\n" in (out / "credentials.txt").read_text()
    assert '"/etc/f/credentials.txt"' in (out / "router.json5").read_text()

    def status(out: Path, *args: str) -> int:
        return fallin("acl", "--out", str(out), "--run", "x", "--robots", "2", *args).returncode

    assert status(out) == 2, "the files exist"
    assert status(out, "--force") == 0
    given.write_text("robot-9:x\n")
    assert status(tmp_path / "u", "--users", str(given)) == 2, "robot 9 is no user of a 2-robot run"
    assert status(tmp_path / "t", "--tls-ca", "ca.pem") == 2, "TLS needs the certificate and key as well"
    assert fallin("acl", "--out", str(tmp_path / "b"), "--run", "no/slash", "--robots", "2").returncode == 2


def test_two_runs_get_users_of_their_own():
    names = [role.user for role in acl.roles(["a", "b"], 1, "both")]
    assert names == ["world@a", "recorder@a", "robot-1@a", "robot@a", "world@b", "recorder@b", "robot-1@b", "robot@b"]
    rules = acl.access_control(acl.roles(["a", "b"], 1, "per-id"))["rules"]
    for rule in rules:
        run = rule["id"].split("@")[1].split("/")[0]
        assert all(key.startswith(f"fallin/{run}/") for key in rule["key_exprs"]), rule


# --- who may publish what -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def open_router():
    """A router without access control or passwords (the control: there the forgeries do arrive)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = fallin_child("router", "--listen", endpoint)
    try:
        expect_line(proc, "ready")
        yield endpoint
    finally:
        assert stop(proc) == 0


@pytest.mark.parametrize("guarded", [True, False], ids=["acl: refused", "no acl (control): the forgeries arrive"])
def test_a_robot_may_publish_only_its_own_command_and_status(sessions, open_router, guarded):
    keys = Keys(RUN)
    opened: list[zenoh.Session] = []

    def open_as(user: str) -> zenoh.Session:
        if guarded:
            return sessions(user)
        opened.append(zenoh.open(_config(open_router)))
        return opened[-1]

    try:
        world, recorder, robot2 = open_as("world"), open_as("recorder"), open_as("robot-2")
        at_world, at_recorder = Inbox(), Inbox()
        world.declare_subscriber(keys.cmd_any, at_world)
        recorder.declare_subscriber(keys.all, at_recorder)
        # robot-2 must know both subscribers before it puts (the world's robot/*/cmd, the recorder's **)
        assert_matches(robot2.declare_publisher(keys.cmd(2)))
        assert_matches(robot2.declare_publisher(keys.status(2)))
        robot2.put(keys.cmd(3), b"forged robot 3 command")
        robot2.put(keys.status(3), b"forged robot 3 status")
        robot2.put(keys.cmd(2), b"fence 1")
        robot2.put(keys.status(2), b"fence 2")
        at_world.wait_for(b"fence 1")
        at_recorder.wait_for(b"fence 2")
        forged = [b"forged robot 3 command", b"forged robot 3 status"]
        if guarded:
            assert at_world.payloads() == [b"fence 1"]
            assert at_recorder.payloads() == [b"fence 1", b"fence 2"]
        else:
            assert at_world.payloads() == [forged[0], b"fence 1"]
            assert at_recorder.payloads() == [*forged, b"fence 1", b"fence 2"]
    finally:
        for session in opened:
            session.close()


def test_only_the_world_publishes_observations_and_world_keys(sessions):
    keys = Keys(RUN)
    world, robot2, robot3 = sessions("world"), sessions("robot-2"), sessions("robot-3")
    observer, recorder = sessions("recorder"), sessions("recorder")  # the recorder hears all, may publish nothing
    at_robot3, at_observer, recorder_fence = Inbox(), Inbox(), Inbox()
    robot3.declare_subscriber(keys.obs(3), at_robot3)
    robot3.declare_subscriber(keys.world_events, at_robot3)
    observer.declare_subscriber(keys.all, at_observer)
    token = robot3.liveliness().declare_token(keys.alive_robot(3))
    assert_matches(world.declare_publisher(keys.obs(3)))
    assert_matches(robot2.declare_publisher(keys.cmd(2)))
    for key in (keys.obs(3), keys.world_events, keys.world_state):
        robot2.put(key, b"spoofed by robot-2")
        recorder.put(key, b"spoofed by the recorder")
    recorder.put(keys.cmd(3), b"the recorder publishes nothing")
    # fences: robot-2 puts on its own key; the recorder (which may put nothing) asks for the robots' tokens
    robot2.put(keys.cmd(2), b"fence from robot-2")
    recorder.liveliness().declare_subscriber(keys.alive_robots, recorder_fence, history=True)
    at_observer.wait_for(b"fence from robot-2")
    recorder_fence.wait_until(lambda items: bool(items))
    # every spoof is decided by now: had one passed, it would be queued ahead of these
    world.put(keys.obs(3), b"the world's observation")
    world.put(keys.world_state, b"the world's state")
    at_robot3.wait_for(b"the world's observation")
    at_observer.wait_for(b"the world's state")
    assert at_robot3.payloads() == [b"the world's observation"]
    assert at_observer.payloads() == [b"fence from robot-2", b"the world's observation", b"the world's state"]
    token.undeclare()


def test_a_robot_receives_only_its_own_observations(sessions):
    keys = Keys(RUN)
    world, robot2 = sessions("world"), sessions("robot-2")
    stolen, own = Inbox(), Inbox()
    for key in (keys.obs(3), keys.obs_any, keys.all, "fallin/**", keys.world_state):
        robot2.declare_subscriber(key, stolen)
    robot2.declare_subscriber(keys.obs(2), own)  # the fence: declared after the others, on the same session
    publisher = world.declare_publisher(keys.obs(2))
    assert_matches(publisher)
    world.put(keys.obs(3), b"robot 3's observation")
    world.put(keys.world_state, b"ground truth")
    world.put(keys.obs(2), b"robot 2's observation")
    own.wait_for(b"robot 2's observation")
    assert own.payloads() == [b"robot 2's observation"]
    # The session hands what it receives to each of its subscribers that matches (its wildcards match robot 2's
    # observation too); nothing else reached it.
    assert set(stolen.payloads()) <= {b"robot 2's observation"}


def test_a_robot_cannot_declare_another_robots_liveliness_token(sessions):
    keys = Keys(RUN)
    world, robot2 = sessions("world"), sessions("robot-2")
    seen = Inbox()
    world.liveliness().declare_subscriber(keys.alive_robots, seen, history=True)
    impostor = robot2.liveliness().declare_token(keys.alive_robot(3))
    own = robot2.liveliness().declare_token(keys.alive_robot(2))  # the fence
    seen.wait_until(lambda items: bool(items))
    assert [key for key, _ in seen.items] == [keys.alive_robot(2)]
    impostor.undeclare()
    own.undeclare()


def assert_matches(publisher: zenoh.Publisher) -> None:
    """Wait until `publisher` knows a matching subscriber (zenoh drops puts nobody is known to want)."""
    matched = threading.Event()
    listener = publisher.declare_matching_listener(lambda status: status.matching and matched.set())
    try:
        if not (publisher.matching_status.matching or matched.wait(TIMEOUT)):
            raise AssertionError(f"no subscriber matches {publisher.key_expr}")
    finally:
        listener.undeclare()


# --- who may join ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "auth",
    [
        {"user": "robot-2", "password": "not-the-password"},
        {"user": "intruder", "password": "anything"},
        {},
    ],
    ids=["wrong password", "unknown user", "no credentials"],
)
def test_without_valid_credentials_the_session_cannot_open(acl_dir, router, auth):
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(_config(router, **auth))
    # the right password opens (so the refusal above is the authentication's)
    zenoh.open(_config(router, acl_dir / "robot-2.json5")).close()


def test_a_robot_process_with_a_wrong_password_exits_1(acl_dir, router, tmp_path):
    wrong = tmp_path / "wrong.json5"
    wrong.write_text('{ transport: { auth: { usrpwd: { user: "robot-2", password: "guess" } } } }')
    done = fallin("robot", "--run", RUN, "--id", "2", "--connect", router, "--zenoh-config", str(wrong))
    assert done.returncode == 1
    assert "cannot open a zenoh session" in done.stderr


# --- whole runs -----------------------------------------------------------------------------------------------


def _wait_world(world: NsProcess) -> dict[str, Any]:
    _, match = world.expect("stdout", r"^\{", RUN_TIMEOUT)
    assert world.wait(30) == 0, world.tail()
    return json.loads(match.string)


def _same_run(summary: dict[str, Any], alone: dict[str, Any]) -> None:
    assert summary["sorted"] and summary["converged"], summary
    assert summary["ticks"] == alone["ticks"]
    assert [(r["x"], r["y"]) for r in summary["robots"]] == [(r["x"], r["y"]) for r in alone["robots"]]
    assert summary["rejected_total"] == 0 and summary["late_commands"] == {} and summary["missed_ticks"] == {}
    assert summary["robots_lost"] == summary["robots_joined"] == 0


def _recorded_topics(path: Path) -> dict[str, int]:
    done = fallin("info", str(path), "--json")
    assert done.returncode == 0, done.stderr
    info = json.loads(done.stdout)
    assert info["complete"], info["status"]
    return {channel["topic"]: channel["count"] for channel in info["channels"]}


def test_a_run_with_an_impostor_and_a_flood_is_unaffected(acl_dir, router, tmp_path):
    alone = _sim(ROBOTS)
    keys = Keys(RUN)
    procs: list[NsProcess] = []

    def start(argv: list[str], name: str) -> NsProcess:
        procs.append(NsProcess(None, [*FALLIN, *argv, "--connect", router], {}, name))
        return procs[-1]

    def config(user: str) -> list[str]:
        return ["--zenoh-config", str(acl_dir / f"{user}.json5")]

    out = tmp_path / "run.mcap"
    try:
        recorder = start(["record", str(out), "--run", RUN, *config("recorder")], "recorder")
        recorder.expect("stderr", "ready", START_TIMEOUT)
        world = start(["world", *SCENARIO, "--robots", str(ROBOTS), "--run", RUN, "--json", *config("world")], "world")
        world.expect("stderr", "waiting for robots", START_TIMEOUT)
        # robot-2's credentials used to be robot 3, and to flood robot 3's command key
        impostor = start(["robot", "--run", RUN, "--id", "3", *config("robot-2")], "impostor")
        impostor.expect("stderr", "robot 3 ready", START_TIMEOUT)  # it got the id: claims are not ACL'd per id
        flood_argv = ["-c", FLOOD, "--key", keys.cmd(3), "--robot", "3", "--connect", router, *config("robot-2")]
        procs.append(NsProcess(None, flood_argv, {}, "flood"))
        flood = procs[-1]
        flood.expect("stdout", "^ready", START_TIMEOUT)  # authenticated, and it sees the world's subscriber
        for rid in range(1, ROBOTS + 1):
            start(["robot", "--run", RUN, "--id", str(rid), *config(f"robot-{rid}")], f"robot {rid}")
        world.expect("stderr", "started", RUN_TIMEOUT)
        flood.expect("stdout", "^sent", TIMEOUT)
        summary = _wait_world(world)
        _, sent = flood.expect("stdout", r"^sent (\d+)", TIMEOUT)  # still flooding after the run
        assert recorder.wait(30) == 0 and impostor.wait(30) == 0
    finally:
        problems = stop_all(procs)
    assert not problems, problems
    _same_run(summary, alone)
    counts = _recorded_topics(out)
    assert counts[keys.cmd(3)] == counts[keys.obs(3)] == summary["ticks"], "robot 3's commands: its own, only"
    assert int(sent.group(1)) >= 200


def test_two_runs_on_one_router_never_see_each_other(tmp_path):
    alone = _sim(3)
    runs = [f"{RUN}-a", f"{RUN}-b"]
    directory = _make_acl(tmp_path / "acl", *(arg for run in runs for arg in ("--run", run)), "--robots", "3",
                          "--robot-users", "both")  # fmt: skip
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router_proc = _start_router(directory / "router.json5", endpoint)
    procs: list[NsProcess] = []
    eavesdropper: zenoh.Session | None = None
    heard, heard_own = Inbox(), Inbox()

    def start(argv: list[str], user: str, name: str) -> NsProcess:
        config = ["--zenoh-config", str(directory / f"{user}.json5")]
        procs.append(NsProcess(None, [*FALLIN, *argv, "--connect", endpoint, *config], {}, name))
        return procs[-1]

    try:
        # run a's recorder credentials, subscribing to everything and to run b
        eavesdropper = zenoh.open(_config(endpoint, directory / f"recorder@{runs[0]}.json5"))
        for key in ("**", "fallin/**", f"fallin/{runs[1]}/**"):
            eavesdropper.declare_subscriber(key, heard)
        eavesdropper.declare_subscriber(f"fallin/{runs[0]}/world/state", heard_own)  # what it may hear
        recorders, worlds = [], []
        for run in runs:
            recorders.append(start(["record", str(tmp_path / f"{run}.mcap"), "--run", run], f"recorder@{run}", run))
            recorders[-1].expect("stderr", "ready", START_TIMEOUT)
            worlds.append(start(["world", *SCENARIO, "--robots", "3", "--run", run, "--json"], f"world@{run}", run))
        # a's robots have their own users and ids; b's are identical replicas sharing one user and claiming ids
        for rid in (1, 2, 3):
            start(["robot", "--run", runs[0], "--id", str(rid)], f"robot-{rid}@{runs[0]}", f"a robot {rid}")
            start(["robot", "--run", runs[1]], f"robot@{runs[1]}", f"b replica {rid}")
        # and run a's robot 1 pushes commands into run b (blind: it does not even learn of b's subscribers)
        flood = ["-c", FLOOD, "--key", Keys(runs[1]).cmd(1), "--robot", "1", "--blind", "--connect", endpoint]
        flood += ["--zenoh-config", str(directory / f"robot-1@{runs[0]}.json5")]
        procs.append(NsProcess(None, flood, {}, "cross-run flood"))
        procs[-1].expect("stdout", "^ready", START_TIMEOUT)
        summaries = [_wait_world(world) for world in worlds]
        for recorder in recorders:
            assert recorder.wait(30) == 0, recorder.tail()
    finally:
        problems = stop_all(procs)
        if eavesdropper is not None:
            eavesdropper.close()
        assert stop(router_proc) == 0
    assert not problems, problems
    for run, summary in zip(runs, summaries, strict=True):
        assert summary["run"] == run
        _same_run(summary, alone)
        topics = _recorded_topics(tmp_path / f"{run}.mcap")
        assert topics and all(topic.startswith(f"fallin/{run}/") for topic in topics), topics
    # (its wildcard subscribers also get what the session receives for run a: a session hands a sample to each of
    # its subscribers that matches)
    assert not [key for key, _ in heard.items if not key.startswith(f"fallin/{runs[0]}/")], "it heard run b"
    assert len(heard_own.items) == summaries[0]["ticks"]


# --- TLS ------------------------------------------------------------------------------------------------------


def _openssl(*args: str, cwd: Path) -> None:
    done = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0, f"openssl {' '.join(args)}: {done.stderr}"


def make_ca(directory: Path, name: str) -> tuple[Path, Path]:
    """A self-signed CA (certificate, key) in `directory`."""
    cert, key = directory / f"{name}.pem", directory / f"{name}.key"
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", str(key), "-out", str(cert), "-days", "2", "-subj", f"/CN={name}",
             "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign",
             cwd=directory)  # fmt: skip
    return cert, key


def make_server_cert(directory: Path, ca: tuple[Path, Path], names: str) -> tuple[Path, Path]:
    """A server certificate (and key) signed by `ca` for the subjectAltName `names` (e.g. DNS:localhost)."""
    cert, key, request = directory / "router.pem", directory / "router.key", directory / "router.csr"
    extensions = directory / "router.ext"
    extensions.write_text(
        f"subjectAltName={names}\nbasicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\n"
        "extendedKeyUsage=serverAuth\n"
    )
    _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", str(key),
             "-out", str(request), "-subj", "/CN=localhost", cwd=directory)  # fmt: skip
    _openssl("x509", "-req", "-in", str(request), "-CA", str(ca[0]), "-CAkey", str(ca[1]), "-CAcreateserial",
             "-out", str(cert), "-days", "2", "-extfile", str(extensions), cwd=directory)  # fmt: skip
    return cert, key


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")
    directory = tmp_path_factory.mktemp("pki")
    ca = make_ca(directory, "fallin-test-ca")
    other_ca = make_ca(directory, "some-other-ca")
    cert, key = make_server_cert(directory, ca, "DNS:localhost,IP:127.0.0.1")
    return {"dir": directory, "ca": ca[0], "ca_key": ca[1], "other_ca": other_ca[0], "other_ca_key": other_ca[1],
            "cert": cert, "key": key}  # fmt: skip


@pytest.fixture(scope="module")
def tls_router(pki):
    config = pki["dir"] / "router-tls.json5"
    tls = {"listen_certificate": str(pki["cert"]), "listen_private_key": str(pki["key"])}
    config.write_text(json.dumps({"transport": {"link": {"tls": tls}}}))
    port = free_port()
    proc = _start_router(config, f"tls/127.0.0.1:{port}")
    try:
        yield port
    finally:
        assert stop(proc) == 0


def _client_file(directory: Path, name: str, ca: Path) -> Path:
    path = directory / name
    path.write_text(json.dumps({"transport": {"link": {"tls": {"root_ca_certificate": str(ca)}}}}))
    return path


def test_tls_clients_with_the_ca_exchange_messages(pki, tls_router):
    client = _client_file(pki["dir"], "client-tls.json5", pki["ca"])
    config = ["--zenoh-config", str(client), "--key", "fallin/tls-test/data", "--count", "50"]
    # by name (the certificate's DNS name) and by address (its IP name)
    sub = spawn(["tests/zenoh_helpers.py", "sub", "--connect", f"tls/localhost:{tls_router}", *config])
    pub = None
    try:
        expect_line(sub, "ready")
        pub = spawn(["tests/zenoh_helpers.py", "pub", "--connect", f"tls/127.0.0.1:{tls_router}", *config])
        expect_line(pub, "ready")
        assert expect_line(sub, "received") == "received 50 in_order=True timestamped=True"
    finally:
        for proc in (pub, sub):
            if proc is not None:
                assert stop(proc) == 0


@pytest.mark.parametrize("ca", ["none", "other_ca"], ids=["no CA", "another CA"])
def test_tls_clients_without_the_ca_cannot_join(pki, tls_router, ca):
    file = None if ca == "none" else _client_file(pki["dir"], "other-ca.json5", pki[ca])
    for endpoint in (f"tls/localhost:{tls_router}", f"tls/127.0.0.1:{tls_router}"):
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            zenoh.open(_config(endpoint, file))
    with pytest.raises(zenoh.ZError, match="Unable to connect"):  # and plain TCP gets nowhere either
        zenoh.open(_config(f"tcp/127.0.0.1:{tls_router}"))
    args = ["--zenoh-config", str(file)] if file else []
    done = fallin("robot", "--run", "tls-test", "--connect", f"tls/localhost:{tls_router}", *args)
    assert done.returncode == 1 and "cannot open a zenoh session" in done.stderr


def _mtls_acl(pki, out: Path) -> Path:
    return _make_acl(out, "--run", RUN, "--robots", "2", "--tls-ca", str(pki["ca"]), "--tls-ca-key",
                     str(pki["ca_key"]), "--tls-cert", str(pki["cert"]), "--tls-key", str(pki["key"]))  # fmt: skip


@pytest.fixture(scope="module")
def mtls(pki, tmp_path_factory):
    """A router with `fallin acl`'s mutual-TLS config: (the acl directory, the endpoint to connect to)."""
    directory = _mtls_acl(pki, tmp_path_factory.mktemp("mtls") / "acl")
    port = free_port()
    proc = _start_router(directory / "router.json5", f"tls/127.0.0.1:{port}")
    try:
        yield directory, f"tls/localhost:{port}"
    finally:
        assert stop(proc) == 0


def test_acl_issues_each_user_a_client_certificate_of_the_ca(pki, mtls):
    directory, _ = mtls
    router = json.loads((directory / "router.json5").read_text().split("\n", 2)[2])
    assert router["transport"]["link"]["tls"]["enable_mtls"] is True
    world = json.loads((directory / "world.json5").read_text().split("\n", 2)[2])["transport"]["link"]["tls"]
    assert world["enable_mtls"] is True
    assert world["connect_certificate"] == str(directory.resolve() / "world.pem")
    assert world["connect_private_key"] == str(directory.resolve() / "world.key")
    assert stat.S_IMODE((directory / "world.key").stat().st_mode) == 0o600
    checked = subprocess.run(["openssl", "verify", "-CAfile", str(pki["ca"]), str(directory / "robot-2.pem")],
                             capture_output=True, text=True, check=False)  # fmt: skip
    assert checked.returncode == 0, checked.stderr
    subject = subprocess.run(["openssl", "x509", "-noout", "-subject", "-in", str(directory / "robot-2.pem")],
                             capture_output=True, text=True, check=True).stdout  # fmt: skip
    assert "CN=robot-2" in subject.replace(" ", "")


def test_acl_and_passwords_over_mutual_tls(pki, mtls, tmp_path):
    directory, endpoint = mtls
    opened: list[zenoh.Session] = []

    def open_as(user: str) -> zenoh.Session:
        opened.append(zenoh.open(_config(endpoint, directory / f"{user}.json5")))
        return opened[-1]

    try:
        keys = Keys(RUN)
        world, robot1 = open_as("world"), open_as("robot-1")
        inbox = Inbox()
        world.declare_subscriber(keys.cmd_any, inbox)
        publisher = robot1.declare_publisher(keys.cmd(1))
        assert_matches(publisher)
        robot1.put(keys.cmd(2), b"not mine")
        publisher.put(encode(Command(robot=1, tick=0)))
        inbox.wait_for(encode(Command(robot=1, tick=0)))
        assert inbox.payloads() == [encode(Command(robot=1, tick=0))]
    finally:
        for session in opened:
            session.close()


def _without_certificate(directory: Path, user: str, out: Path, identity: tuple[Path, Path] | None) -> Path:
    """`user`'s own config (valid user and password, the right CA) with its client certificate removed, or
    replaced by `identity` (certificate, key)."""
    text = (directory / f"{user}.json5").read_text()
    config = json.loads(text.split("\n", 2)[2])
    tls = config["transport"]["link"]["tls"]
    del tls["connect_certificate"], tls["connect_private_key"], tls["enable_mtls"]
    if identity is not None:
        tls["connect_certificate"], tls["connect_private_key"] = (str(path) for path in identity)
        tls["enable_mtls"] = True
    out.write_text(json.dumps(config))
    return out


@pytest.mark.parametrize("certificate", ["none", "another CA"])
def test_valid_credentials_without_a_certificate_of_the_ca_cannot_open_a_session(pki, mtls, tmp_path, certificate):
    directory, endpoint = mtls
    identity = None
    if certificate == "another CA":
        other = _mtls_acl({**pki, "ca": pki["other_ca"], "ca_key": pki["other_ca_key"]}, tmp_path / "other")
        identity = (other / "world.pem", other / "world.key")
    file = _without_certificate(directory, "world", tmp_path / "world.json5", identity)
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(_config(endpoint, file))
    done = fallin("robot", "--run", RUN, "--id", "1", "--connect", endpoint, "--zenoh-config",
                  str(_without_certificate(directory, "robot-1", tmp_path / "robot-1.json5", identity)))  # fmt: skip
    assert done.returncode == 1 and "cannot open a zenoh session" in done.stderr
    # the control: the same user with its own certificate gets in
    zenoh.open(_config(endpoint, directory / "world.json5")).close()


def test_the_ca_and_a_certificate_without_a_password_are_not_enough(mtls, tmp_path):
    directory, endpoint = mtls
    config = json.loads((directory / "world.json5").read_text().split("\n", 2)[2])
    del config["transport"]["auth"]
    (tmp_path / "no-password.json5").write_text(json.dumps(config))
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(_config(endpoint, tmp_path / "no-password.json5"))


def test_acl_refuses_half_a_tls_setup_and_a_key_that_is_not_the_cas(pki, tmp_path):
    def status(*args: str) -> subprocess.CompletedProcess[str]:
        return fallin("acl", "--out", str(tmp_path / "t"), "--run", "x", "--robots", "2", *args)

    tls = ["--tls-ca", str(pki["ca"]), "--tls-cert", str(pki["cert"]), "--tls-key", str(pki["key"])]
    done = status(*tls)
    assert done.returncode == 2 and "TLS needs all of --tls-ca, --tls-ca-key" in done.stderr
    done = status(*tls, "--tls-ca-key", str(pki["other_ca_key"]))
    assert done.returncode == 2 and "the CA key is not the key of the CA certificate" in done.stderr
    assert done.stderr.count("\n") == 1
