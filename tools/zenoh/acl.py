"""The zenoh access control of a swarm, as data: who may publish, receive, serve and declare what (the rules are
described in tools/cli/commands/acl.py, the `fallin acl` command), and the router and client configs that carry
them, with user/password authentication and optional mutual TLS (each user its own client certificate)."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fallin.agents.wire import ANY, MAX_ROBOTS, Keys, check_run
from fallin.agents.wire import Relative as R
from fallin.tools.zenoh.pki import Authority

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
    Grant(INGRESS, ("declare_liveliness_subscriber", "liveliness_query"), (R.alive_robot(), R.ALIVE_RECORDER)),
    Grant(EGRESS, ("put",), (R.cmd(),)),
    Grant(EGRESS, ("query",), (R.WORLD_CLAIM,)),
    Grant(EGRESS, ("liveliness_token",), (R.alive_robot(), R.ALIVE_RECORDER)),
    Grant(EGRESS, ("declare_subscriber", "declare_queryable"), (R.ALL,)),
]

RECORDER_GRANTS = [
    Grant(INGRESS, ("declare_subscriber",), (R.ALL,)),
    Grant(INGRESS, ("declare_liveliness_subscriber", "liveliness_query"), (R.ALIVE_ALL,)),
    Grant(INGRESS, ("liveliness_token",), (R.ALIVE_RECORDER,)),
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
    """The router's config: mode router, access control, the user/password dictionary, and TLS if given, with
    `enable_mtls`: a link opens only for a client whose certificate the CA (`root_ca_certificate`) signed."""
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
                "enable_mtls": True,
            }
        }
    return config


def client_config(
    user: str, password: str, tls: Mapping[str, str] | None = None, identity: tuple[str, str] | None = None
) -> dict[str, Any]:
    """A client's config: its user and password, and under TLS the CA that signed the router's certificate and
    the client's own `identity` (its certificate and key paths) for mutual TLS."""
    config: dict[str, Any] = {"transport": {"auth": {"usrpwd": {"user": user, "password": password}}}}
    if tls:
        link: dict[str, Any] = {"root_ca_certificate": tls["ca"]}
        if identity is not None:  # zenoh's client presents its certificate only with enable_mtls set too
            link["connect_certificate"], link["connect_private_key"] = identity
            link["enable_mtls"] = True
        config["transport"]["link"] = {"tls": link}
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


def _write(path: Path, text: str, secret: bool) -> None:
    """Write `text` to `path`; a secret file is created with mode 0600 from the start (never readable by others)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC
    fd = os.open(path, flags, 0o600 if secret else 0o644)
    with os.fdopen(fd, "w", encoding="utf-8") as stream:
        stream.write(text)
    if secret:
        os.chmod(path, 0o600)


def write_configs(
    out: Path,
    role_list: Sequence[Role],
    passwords: Mapping[str, str],
    config_dir: str,
    tls: Mapping[str, str] | None,
    header: str,
    authority: Authority | None = None,
) -> None:
    """The router's config, the credentials dictionary and one client config per role, into `out`; given the
    CA's `authority`, each role's client certificate and key too (`<user>.pem`, `<user>.key`, mode 0600)."""
    dictionary_path = f"{config_dir.rstrip('/')}/{DICTIONARY}"
    router_comment = f"{header}\nfallin router --listen tcp/0.0.0.0:7447 --zenoh-config {config_dir}/{ROUTER_FILE}"
    _write(out / ROUTER_FILE, _json5(router_config(role_list, dictionary_path, tls), router_comment), secret=False)
    _write(out / DICTIONARY, "".join(f"{user}:{passwords[user]}\n" for user in passwords), secret=True)
    for role in role_list:
        identity = None
        if authority is not None:
            cert, key = authority.issue(role.user)
            _write(out / cert_file(role), cert.decode(), secret=False)
            _write(out / key_file(role), key.decode(), secret=True)
            identity = (f"{config_dir.rstrip('/')}/{cert_file(role)}", f"{config_dir.rstrip('/')}/{key_file(role)}")
        comment = f"{header}\nuser {role.user}: pass with --zenoh-config {config_dir}/{role.file}"
        config = client_config(role.user, passwords[role.user], tls, identity)
        _write(out / role.file, _json5(config, comment), secret=True)


def cert_file(role: Role) -> str:
    """The file name of a role's client certificate."""
    return f"{role.user}.pem"


def key_file(role: Role) -> str:
    """The file name of a role's client key."""
    return f"{role.user}.key"
