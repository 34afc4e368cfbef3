"""Generate the zenoh configs that lock a swarm down: who may publish what, who may hear what, and who may join.

    fallin acl --run R --robots N --out DIR [--robot-users per-id|shared|both] [--users FILE]
               [--config-dir PATH] [--tls-ca CA.pem --tls-cert CERT.pem --tls-key KEY.pem] [--force]

writes into DIR:

* `router.json5`: the router's config. `access_control` with default_permission "deny" and explicit allow rules
  (below), and user/password authentication (`transport/auth/usrpwd/dictionary_file`): a session whose user and
  password are not in the dictionary cannot open a link to the router at all.
* `credentials.txt`: that dictionary, `user:password` per line (mode 0600).
* one client config per role, to pass with --zenoh-config (or FALLIN_ZENOH_CONFIG): `world.json5`,
  `recorder.json5`, and `robot-<i>.json5` (per-id users) and/or `robot.json5` (one shared robot user). Each holds
  its user and password (mode 0600), and the TLS root certificate when --tls-ca is given.

What each user may do, for run R (keys as in agents/wire.py; ingress = from the user into the router, egress = from
the router to the user; everything else is denied):

* `world`: publishes `robot/*/obs`, `world/state` and `world/events`; receives `robot/*/cmd`; serves the
  queryable `world/claim` and replies on it; holds the token `alive/world` and watches `alive/robot/*`.
* `robot-<i>`: publishes `robot/<i>/cmd` and `robot/<i>/status` only; receives `robot/<i>/obs` and
  `world/events` only; queries `world/claim`; holds the token `alive/robot/<i>` and watches `alive/world`.
* `robot` (shared): the same with any id in place of <i>.
* `recorder`: publishes nothing; receives everything of the run (`**`) and watches `alive/**`.

Every user also learns which subscribers and queryables of the run exist (egress declarations; zenoh's publishers
and queriers need them to know that someone listens), but never their data unless a line above allows it.

Per-id or shared robot users (--robot-users): with per-id users, robot 2's credentials give rights on robot 2's keys
only, so a robot that is compromised (or buggy) cannot drive, or eavesdrop on, another robot, and the router (not
just the world's payload checks) enforces it. The price is that each robot process needs its own credentials and
must claim its own id (`fallin robot --id 2 --zenoh-config robot-2.json5`): identical replicas (`docker compose
--scale robot=8`) cannot carry per-replica secrets. A shared `robot` user fits identical replicas that claim ids
from the world, but then any robot may publish any robot's commands and read any robot's observations: the ACL
still keeps robots off the world's keys and the other runs, and the world still rejects a command whose body names
another robot than its key (`id_mismatch`). `both` writes both kinds.

Several runs on one router: repeat --run. Each user then exists once per run, named `<role>@<run>` (e.g.
`robot-3@exp1`), with rights on that run's keys only, so the runs cannot see or disturb each other.

Passwords are generated (`secrets.token_urlsafe`), unless --users FILE gives `user:password` lines for some users
(the names as written into the files). --config-dir is where DIR will be seen by the processes that read the
configs (zenoh reads the dictionary file at that path); default: DIR's absolute path. For docker compose, write
into docker/zenoh and pass `--config-dir /etc/fallin` (the compose file mounts ZENOH_CONFIG_DIR there); the files
with passwords are created mode 0600, so hand them to the image's user: `chown -R 10001:10001 docker/zenoh`.

TLS (--tls-ca/--tls-cert/--tls-key, paths as the processes see them): the router gets its certificate and key
(`transport/link/tls/listen_certificate`, `listen_private_key`), every client the CA (`root_ca_certificate`); listen
on `tls/0.0.0.0:7447` and connect to `tls/<router host name>:7447`, a name that the certificate carries.

Exit status: 0 written, 2 bad arguments, an unreadable --users file, or DIR holds the files already (--force).
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.wire import ANY, MAX_ROBOTS, Keys, WireError, check_run
from agents.wire import Relative as R

ROBOT_USERS = ("per-id", "shared", "both")
DICTIONARY = "credentials.txt"
ROUTER_FILE = "router.json5"

INGRESS, EGRESS = "ingress", "egress"


@dataclass(frozen=True)
class Grant:
    """`messages` allowed in `flow` on `key_exprs` (relative to fallin/<run>/)."""

    flow: str
    messages: tuple[str, ...]
    key_exprs: tuple[str, ...]


def _robot_grants(rid: int | str) -> list[Grant]:
    """The rights of a robot on the keys of robot `rid` (3, or ANY for a shared robot user)."""
    return [
        Grant(INGRESS, ("put",), (R.cmd(rid), R.status(rid))),
        Grant(INGRESS, ("declare_subscriber",), (R.obs(rid), R.WORLD_EVENTS)),
        Grant(INGRESS, ("query",), (R.WORLD_CLAIM,)),
        Grant(INGRESS, ("liveliness_token",), (R.alive_robot(rid),)),
        Grant(INGRESS, ("declare_liveliness_subscriber", "liveliness_query"), (R.ALIVE_WORLD,)),
        Grant(EGRESS, ("put",), (R.obs(rid), R.WORLD_EVENTS)),
        Grant(EGRESS, ("reply",), (R.WORLD_CLAIM,)),
        Grant(EGRESS, ("liveliness_token",), (R.ALIVE_WORLD,)),
        Grant(EGRESS, ("declare_subscriber", "declare_queryable"), (R.ALL,)),
    ]


WORLD_GRANTS = [
    Grant(INGRESS, ("put",), (R.obs(), R.WORLD_STATE, R.WORLD_EVENTS)),
    Grant(INGRESS, ("declare_subscriber",), (R.cmd(),)),
    Grant(INGRESS, ("declare_queryable", "reply"), (R.WORLD_CLAIM,)),
    Grant(INGRESS, ("liveliness_token",), (R.ALIVE_WORLD,)),
    Grant(INGRESS, ("declare_liveliness_subscriber", "liveliness_query"), (R.alive_robot(),)),
    Grant(EGRESS, ("put",), (R.cmd(),)),
    Grant(EGRESS, ("query",), (R.WORLD_CLAIM,)),
    Grant(EGRESS, ("liveliness_token",), (R.alive_robot(),)),
    Grant(EGRESS, ("declare_subscriber", "declare_queryable"), (R.ALL,)),
]

RECORDER_GRANTS = [
    Grant(INGRESS, ("declare_subscriber",), (R.ALL,)),
    Grant(INGRESS, ("declare_liveliness_subscriber", "liveliness_query"), (R.ALIVE_ALL,)),
    Grant(EGRESS, ("put",), (R.ALL,)),
    Grant(EGRESS, ("liveliness_token",), (R.ALIVE_ALL,)),
    Grant(EGRESS, ("declare_subscriber", "declare_queryable"), (R.ALL,)),
]


@dataclass(frozen=True)
class Role:
    """One user: its name, the file of its client config, and its grants in run `run`."""

    user: str
    file: str
    run: str
    grants: tuple[Grant, ...]


def roles(runs: Sequence[str], robots: int, robot_users: str = "per-id") -> list[Role]:
    """The users of `runs` (each with robots 1..`robots`). With one run the users are `world`, `recorder`,
    `robot-<i>` and/or `robot`; with several, `<role>@<run>`."""
    if robot_users not in ROBOT_USERS:
        raise ValueError(f"robot users must be one of {', '.join(ROBOT_USERS)}, got {robot_users!r}")
    if not 1 <= robots <= MAX_ROBOTS:
        raise ValueError(f"--robots must be in [1, {MAX_ROBOTS}], got {robots}")
    if not runs:
        raise ValueError("at least one run")
    if len(set(runs)) != len(runs):
        raise ValueError(f"a run is named twice: {', '.join(runs)}")
    out = []
    for run in runs:
        check_run(run)
        suffix = f"@{run}" if len(runs) > 1 else ""
        out.append(Role(f"world{suffix}", f"world{suffix}.json5", run, tuple(WORLD_GRANTS)))
        out.append(Role(f"recorder{suffix}", f"recorder{suffix}.json5", run, tuple(RECORDER_GRANTS)))
        if robot_users in ("per-id", "both"):
            for rid in range(1, robots + 1):
                name = f"robot-{rid}{suffix}"
                out.append(Role(name, f"{name}.json5", run, tuple(_robot_grants(rid))))
        if robot_users in ("shared", "both"):
            out.append(Role(f"robot{suffix}", f"robot{suffix}.json5", run, tuple(_robot_grants(ANY))))
    return out


def access_control(role_list: Iterable[Role]) -> dict[str, Any]:
    """The router's `access_control` section: default deny, one subject and one policy per user."""
    rules, subjects, policies = [], [], []
    for role in role_list:
        keys = Keys(role.run)
        rule_ids = []
        for index, grant in enumerate(role.grants):
            rule_id = f"{role.user}/{grant.flow}/{index}"
            rule_ids.append(rule_id)
            rules.append(
                {
                    "id": rule_id,
                    "permission": "allow",
                    "flows": [grant.flow],
                    "messages": list(grant.messages),
                    "key_exprs": [keys.absolute(key) for key in grant.key_exprs],
                }
            )
        subjects.append({"id": f"user {role.user}", "usernames": [role.user]})
        policies.append({"id": f"policy {role.user}", "rules": rule_ids, "subjects": [f"user {role.user}"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def router_config(
    role_list: Sequence[Role], dictionary_path: str, tls: Mapping[str, str] | None = None
) -> dict[str, Any]:
    """The router's config: mode router, access control, the user/password dictionary, and TLS if given."""
    config: dict[str, Any] = {
        "mode": "router",
        "access_control": access_control(role_list),
        "transport": {"auth": {"usrpwd": {"dictionary_file": dictionary_path}}},
    }
    if tls:
        config["transport"]["link"] = {
            "tls": {
                "root_ca_certificate": tls["ca"],
                "listen_certificate": tls["cert"],
                "listen_private_key": tls["key"],
            }
        }
    return config


def client_config(user: str, password: str, tls: Mapping[str, str] | None = None) -> dict[str, Any]:
    """A client's config: its user and password (and the CA that signed the router's certificate)."""
    config: dict[str, Any] = {"transport": {"auth": {"usrpwd": {"user": user, "password": password}}}}
    if tls:
        config["transport"]["link"] = {"tls": {"root_ca_certificate": tls["ca"]}}
    return config


def read_users(path: Path) -> dict[str, str]:
    """`user:password` lines ('#' comments and blank lines skipped). Raises ValueError naming the line."""
    users: dict[str, str] = {}
    for number, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        user, sep, password = line.partition(":")
        if not sep or not user or not password:
            raise ValueError(f"{path}:{number}: want user:password, got {raw!r}")
        if user in users:
            raise ValueError(f"{path}:{number}: user {user!r} given twice")
        users[user] = password
    return users


def _dump(value: Any, indent: int = 0, width: int = 116) -> str:
    """JSON with nested containers kept on one line while they fit in `width` columns."""
    flat = json.dumps(value)
    if not isinstance(value, dict | list) or len(flat) + indent <= width or not value:
        return flat
    pad, inner = " " * indent, " " * (indent + 2)
    if isinstance(value, list):
        items = [inner + _dump(item, indent + 2, width) for item in value]
        return "[\n" + ",\n".join(items) + "\n" + pad + "]"
    items = [f"{inner}{json.dumps(key)}: {_dump(item, indent + 2, width)}" for key, item in value.items()]
    return "{\n" + ",\n".join(items) + "\n" + pad + "}"


def _json5(data: dict[str, Any], comment: str) -> str:
    lines = "".join(f"// {text}\n" for text in comment.splitlines())
    return lines + _dump(data) + "\n"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run", action="append", required=True, help="the run's name; repeat for several runs")
    parser.add_argument("--robots", type=int, required=True, help="the robots of each run are 1..N")
    parser.add_argument("--out", required=True, metavar="DIR", help="the directory to write the configs into")
    parser.add_argument(
        "--robot-users",
        choices=ROBOT_USERS,
        default="per-id",
        help="per-id: a user robot-<i> per robot, rights on its own keys only (default); shared: one user 'robot' "
        "for identical replicas that claim their ids; both",
    )
    parser.add_argument("--users", metavar="FILE", help="user:password lines to use instead of generated passwords")
    parser.add_argument(
        "--config-dir",
        metavar="PATH",
        help="where the processes see DIR (the router reads the dictionary there); default: DIR's absolute path",
    )
    parser.add_argument("--tls-ca", metavar="CA.pem", help="TLS: the CA certificate (path as the processes see it)")
    parser.add_argument("--tls-cert", metavar="CERT.pem", help="TLS: the router's certificate")
    parser.add_argument("--tls-key", metavar="KEY.pem", help="TLS: the router's private key")
    parser.add_argument("--force", action="store_true", help="overwrite files that exist")


def _say(text: str) -> None:
    print(f"fallin acl: {text}", file=sys.stderr)


def _write(path: Path, text: str, secret: bool) -> None:
    """Write `text` to `path`; a secret file is created with mode 0600 from the start (never readable by others)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC
    fd = os.open(path, flags, 0o600 if secret else 0o644)
    with os.fdopen(fd, "w", encoding="utf-8") as stream:
        stream.write(text)
    if secret:
        os.chmod(path, 0o600)


def run(args: argparse.Namespace) -> int:
    try:
        role_list = roles(args.run, args.robots, args.robot_users)
    except (ValueError, WireError) as error:
        _say(str(error))
        return 2
    tls_given = [args.tls_ca, args.tls_cert, args.tls_key]
    if any(tls_given) and not all(tls_given):
        _say("TLS needs all of --tls-ca, --tls-cert and --tls-key")
        return 2
    tls = {"ca": args.tls_ca, "cert": args.tls_cert, "key": args.tls_key} if all(tls_given) else None
    given: dict[str, str] = {}
    if args.users:
        try:
            given = read_users(Path(args.users))
        except OSError as error:
            _say(f"cannot read {args.users}: {error.strerror or error}")
            return 2
        except ValueError as error:
            _say(str(error))
            return 2
        unknown = sorted(set(given) - {role.user for role in role_list})
        if unknown:
            _say(f"{args.users} names users this swarm does not have: {', '.join(unknown)}")
            return 2

    out = Path(args.out)
    files = [ROUTER_FILE, DICTIONARY, *(role.file for role in role_list)]
    if out.exists() and not out.is_dir():
        _say(f"{out} is not a directory")
        return 2
    existing = [name for name in files if (out / name).exists()]
    if existing and not args.force:
        _say(f"{out} already holds {', '.join(existing)} (pass --force to overwrite)")
        return 2
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        _say(f"cannot create {out}: {error.strerror or error}")
        return 2
    config_dir = args.config_dir or str(out.resolve())
    dictionary_path = f"{config_dir.rstrip('/')}/{DICTIONARY}"
    passwords = {role.user: given.get(role.user) or secrets.token_urlsafe(18) for role in role_list}
    runs = ", ".join(args.run)
    header = f"generated by `fallin acl` for run(s) {runs}, robots 1..{args.robots}"
    try:
        _write(
            out / ROUTER_FILE,
            _json5(
                router_config(role_list, dictionary_path, tls),
                f"{header}\nfallin router --listen tcp/0.0.0.0:7447 --zenoh-config {config_dir}/{ROUTER_FILE}",
            ),
            secret=False,
        )
        _write(out / DICTIONARY, "".join(f"{user}:{passwords[user]}\n" for user in passwords), secret=True)
        for role in role_list:
            _write(
                out / role.file,
                _json5(
                    client_config(role.user, passwords[role.user], tls),
                    f"{header}\nuser {role.user}: pass with --zenoh-config {config_dir}/{role.file}",
                ),
                secret=True,
            )
    except OSError as error:
        _say(f"cannot write into {out}: {error.strerror or error}")
        return 2
    print(f"wrote {len(files)} files into {out} (the processes see them in {config_dir}):")
    print(f"  {ROUTER_FILE:24s} the router: access control, user/password dictionary{', TLS' if tls else ''}")
    print(f"  {DICTIONARY:24s} user:password of every user (mode 0600)")
    for role in role_list:
        print(f"  {role.file:24s} user {role.user} (run {role.run})")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.acl", description=(__doc__ or "").strip())
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
