"""Generate the zenoh configs that lock a swarm down: who may publish what, who may hear what, and who may join.

    fallin acl --run R --robots N --out DIR [--robot-users per-id|shared|both] [--users FILE]
               [--config-dir PATH] [--tls-ca CA.pem --tls-ca-key CA.key --tls-cert CERT.pem --tls-key KEY.pem]
               [--force]

writes into DIR:

* `router.json5`: the router's config. `access_control` with default_permission "deny" and explicit allow rules
  (below), and user/password authentication (`transport/auth/usrpwd/dictionary_file`): a session whose user and
  password are not in the dictionary cannot open a link to the router at all.
* `credentials.txt`: that dictionary, `user:password` per line (mode 0600).
* one client config per role, to pass with --zenoh-config (or FALLIN_ZENOH_CONFIG): `world.json5`,
  `recorder.json5`, and `robot-<i>.json5` (per-id users) and/or `robot.json5` (one shared robot user). Each holds
  its user and password (mode 0600), and under TLS the root certificate and the user's own client certificate.
* under TLS, `<user>.pem` and `<user>.key` (mode 0600): each user's client certificate (its common name the user),
  signed here by the CA with --tls-ca-key, and its key.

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

Mutual TLS (--tls-ca/--tls-cert/--tls-key, paths as the processes see them; --tls-ca-key, the CA's private key,
read here and never copied into DIR; --tls-ca is read here too): the router gets its certificate and key
(`transport/link/tls/listen_certificate`, `listen_private_key`) and `enable_mtls`, every client the CA
(`root_ca_certificate`) and its own certificate and key (`connect_certificate`, `connect_private_key`); listen on
`tls/0.0.0.0:7447` and connect to `tls/<router host name>:7447`, a name that the router's certificate carries.
Each layer stops something of its own: TLS keeps the traffic from being read or changed on the way and a client
from talking to a false router; the client certificate keeps every process that the CA did not sign from opening
a link at all (so a leaked password alone gets nobody in); the password names the user, and the ACL bounds what
that user may do.

Exit status: 0 written, 2 bad arguments, an unreadable --users file, or DIR holds the files already (--force).
"""

from __future__ import annotations

import argparse
import secrets
from pathlib import Path

from fallin.tools.cli.errors import BadInput
from fallin.tools.cli.outputs import add_force_argument, check_outputs
from fallin.tools.zenoh.acl import (
    DICTIONARY,
    ROBOT_USERS,
    ROUTER_FILE,
    Role,
    cert_file,
    key_file,
    read_users,
    roles,
    write_configs,
)
from fallin.tools.zenoh.pki import Authority, PkiError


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
    parser.add_argument(
        "--tls-ca-key", metavar="CA.key", help="TLS: the CA's private key, read here to sign each user's certificate"
    )
    parser.add_argument("--tls-cert", metavar="CERT.pem", help="TLS: the router's certificate")
    parser.add_argument("--tls-key", metavar="KEY.pem", help="TLS: the router's private key")
    add_force_argument(parser, "files")


def _tls(args: argparse.Namespace) -> tuple[dict[str, str], Authority] | tuple[None, None]:
    """The TLS paths for the configs, and the CA that signs the client certificates (read here)."""
    given = [args.tls_ca, args.tls_ca_key, args.tls_cert, args.tls_key]
    if not any(given):
        return None, None
    if not all(given):
        raise BadInput("TLS needs all of --tls-ca, --tls-ca-key, --tls-cert and --tls-key")
    pems = []
    for flag, path in (("--tls-ca", args.tls_ca), ("--tls-ca-key", args.tls_ca_key)):
        try:
            pems.append(Path(path).read_bytes())
        except OSError as error:
            raise BadInput(f"{flag}: cannot read {path} here: {error.strerror or error}") from None
    try:
        authority = Authority.load(*pems)
    except PkiError as error:
        raise BadInput(f"--tls-ca {args.tls_ca}, --tls-ca-key {args.tls_ca_key}: {error}") from None
    return {"ca": args.tls_ca, "cert": args.tls_cert, "key": args.tls_key}, authority


def _given_passwords(args: argparse.Namespace, role_list: list[Role]) -> dict[str, str]:
    if not args.users:
        return {}
    try:
        given = read_users(Path(args.users))
    except OSError as error:
        raise BadInput(f"cannot read {args.users}: {error.strerror or error}") from None
    except ValueError as error:
        raise BadInput(str(error)) from None
    unknown = sorted(set(given) - {role.user for role in role_list})
    if unknown:
        raise BadInput(f"{args.users} names users this swarm does not have: {', '.join(unknown)}")
    return given


def _prepare(out: Path, files: list[str], force: bool, inputs: list[str]) -> None:
    """`out` made, none of `files` in it unless `force`, and none of them one of the `inputs`."""
    if out.exists() and not out.is_dir():
        raise BadInput(f"{out} is not a directory")
    if out.is_dir():
        check_outputs(*(out / name for name in files), force=force, inputs=inputs)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise BadInput(f"cannot create {out}: {error.strerror or error}") from None


def run(args: argparse.Namespace) -> int:
    try:
        role_list = roles(args.run, args.robots, args.robot_users)
    except ValueError as error:
        raise BadInput(str(error)) from None
    tls, authority = _tls(args)
    given = _given_passwords(args, role_list)
    out = Path(args.out)
    files = [ROUTER_FILE, DICTIONARY, *(role.file for role in role_list)]
    if authority is not None:
        files += [name for role in role_list for name in (cert_file(role), key_file(role))]
    inputs = [path for path in (args.users, args.tls_ca, args.tls_ca_key) if path]
    _prepare(out, files, args.force, inputs)
    config_dir = args.config_dir or str(out.resolve())
    passwords = {role.user: given.get(role.user) or secrets.token_urlsafe(18) for role in role_list}
    header = f"generated by `fallin acl` for run(s) {', '.join(args.run)}, robots 1..{args.robots}"
    try:
        write_configs(out, role_list, passwords, config_dir, tls, header, authority)
    except OSError as error:
        raise BadInput(f"cannot write into {out}: {error.strerror or error}") from None
    print(f"wrote {len(files)} files into {out} (the processes see them in {config_dir}):")
    print(f"  {ROUTER_FILE:24s} the router: access control, user/password dictionary{', mutual TLS' if tls else ''}")
    print(f"  {DICTIONARY:24s} user:password of every user (mode 0600)")
    for role in role_list:
        print(f"  {role.file:24s} user {role.user} (run {role.run})")
    if authority is not None:
        print(f"  {'<user>.pem, <user>.key':24s} each user's client certificate, signed by {args.tls_ca}, and its key")
    return 0
