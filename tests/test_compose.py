"""docker/compose.yaml, docker/.env and docker/Dockerfile, checked without Docker: the compose file parses, has the
four services, every service's command (after ${VAR} substitution from .env) is a valid `fallin` invocation, the
robot replicas carry no id, the start order rests on healthchecks, the image is built once from a base image that
can be chosen, with pinned dependencies, and runs as a non-root user with ENTRYPOINT fallin. (docker/swarm_check.py
runs the same files on a real engine.)

The helpers here (`read_env`, `interpolate`, `resolved_compose`) are also what tests/test_swarm_netns.py uses to
start the same commands in network namespaces.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest
from packaging.requirements import Requirement  # pytest's own dependency

yaml = pytest.importorskip("yaml", reason="pyyaml parses docker/compose.yaml (pip install -e '.[test]')")

from fallin.agents.wire import check_run  # noqa: E402
from fallin.tools.cli import main as cli  # noqa: E402
from fallin.tools.zenoh.config import ENV_CONNECT, ENV_ZENOH_CONFIG, effective_settings  # noqa: E402
from fallin.world import scenario as scenarios  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
DOCKER = REPO / "docker"
COMPOSE = DOCKER / "compose.yaml"
PUBLISH = DOCKER / "publish.yaml"
CONSTRAINTS = DOCKER / "constraints.txt"
ENV_FILE = DOCKER / ".env"
DOCKERFILE = DOCKER / "Dockerfile"
SERVICES = {"router", "world", "recorder", "robot"}
RUN_VARIABLES = ("SCENARIO", "SEED", "PROFILE", "CONTROLLER", "CLOCK", "RUN", "ROBOTS")


# --- compose's .env and ${VAR} interpolation -------------------------------------------------------------------


def read_env(path: Path = ENV_FILE) -> dict[str, str]:
    """KEY=VALUE lines as docker compose reads an env file: '#' lines and blank lines skipped, optional quotes
    removed, ' #' starting a comment after an unquoted value."""
    values: dict[str, str] = {}
    for number, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        key, sep, value = line.partition("=")
        key = key.strip().removeprefix("export ").strip()
        if not sep or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", key):
            raise ValueError(f"{path}:{number}: not KEY=VALUE: {raw!r}")
        value = value.strip()
        if len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"":
            value = value[1:-1]
        else:
            value = re.split(r"\s+#", value, maxsplit=1)[0].rstrip()
        values[key] = value
    return values


_VAR = re.compile(r"\$(?:\$|\{(?P<braced>[^}]*)\}|(?P<plain>[A-Za-z_][A-Za-z0-9_]*))")


class InterpolationError(ValueError):
    pass


def interpolate(text: str, env: Mapping[str, str]) -> str:
    """`text` with compose's variable syntax substituted from `env`: $$, $VAR, ${VAR}, ${VAR:-default},
    ${VAR-default}, ${VAR:?error}, ${VAR?error}, ${VAR:+alt}, ${VAR+alt}."""

    def one(match: re.Match) -> str:
        if match.group(0) == "$$":
            return "$"
        if match.group("plain") is not None:
            return env.get(match.group("plain"), "")
        body = match.group("braced")
        found = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)(?:(:?[-?+])(.*))?", body, re.S)
        if not found:
            raise InterpolationError(f"bad variable ${{{body}}} in {text!r}")
        name, op, arg = found.group(1), found.group(2), found.group(3) or ""
        is_set = name in env
        value = env.get(name, "")
        usable = is_set and (value != "" or not (op or "").startswith(":"))
        if op in (":-", "-"):
            return value if usable else arg
        if op in (":?", "?"):
            if not usable:
                raise InterpolationError(f"{name}: {arg}")
            return value
        if op in (":+", "+"):
            return arg if usable else ""
        return value

    return _VAR.sub(one, text)


def _interpolate_tree(value: Any, env: Mapping[str, str]) -> Any:
    if isinstance(value, str):
        return interpolate(value, env)
    if isinstance(value, list):
        return [_interpolate_tree(item, env) for item in value]
    if isinstance(value, dict):
        return {key: _interpolate_tree(item, env) for key, item in value.items()}
    return value


def compose_env(overrides: Mapping[str, str] | None = None) -> dict[str, str]:
    """The variables compose interpolates with: docker/.env, then `overrides` (as the shell's would win)."""
    return {**read_env(), **(overrides or {})}


def resolved_compose(overrides: Mapping[str, str] | None = None, path: Path = COMPOSE) -> dict[str, Any]:
    """docker/compose.yaml (or `path`) with YAML merge keys applied and every ${VAR} substituted."""
    with path.open(encoding="utf-8") as stream:
        raw = yaml.safe_load(stream)
    return _interpolate_tree(raw, compose_env(overrides))


def command_argv(service: Mapping[str, Any]) -> list[str]:
    """The service's command as an argv (exec form as is, a string split like a shell)."""
    command = service["command"]
    return shlex.split(command) if isinstance(command, str) else [str(item) for item in command]


def environment(service: Mapping[str, Any]) -> dict[str, str]:
    """The service's environment as a dict (either of compose's two forms)."""
    env = service.get("environment") or {}
    if isinstance(env, list):
        pairs = (item.partition("=") for item in env)
        return {key: value for key, _, value in pairs}
    return {key: "" if value is None else str(value) for key, value in env.items()}


def parse_fallin(argv: list[str]) -> argparse.Namespace:
    """argv parsed by fallin's own parser (what ENTRYPOINT ["fallin"] + command runs); fails the test if argparse
    rejects it."""
    chosen = next((arg for arg in argv if not arg.startswith("-")), None)
    assert chosen in cli.SUBCOMMANDS, f"{argv}: {chosen!r} is no fallin subcommand"
    try:
        return cli.build_parser(chosen).parse_args(argv)
    except SystemExit as exit_:
        raise AssertionError(f"fallin rejects {argv} (exit {exit_.code})") from None


def healthcheck_argv(service: Mapping[str, Any]) -> list[str]:
    test = service["healthcheck"]["test"]
    if isinstance(test, str):
        return ["/bin/sh", "-c", test]
    assert test[0] in ("CMD", "CMD-SHELL"), test
    return list(test[1:]) if test[0] == "CMD" else ["/bin/sh", "-c", test[1]]


def dockerfile_instructions(path: Path = DOCKERFILE) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) pairs, continuation lines joined, comments dropped."""
    out, pending = [], ""
    for raw in path.read_text(encoding="utf-8").splitlines():
        line = raw.strip()
        if not pending and (not line or line.startswith("#")):
            continue
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        line, pending = pending + line, ""
        word, _, rest = line.partition(" ")
        out.append((word.upper(), rest.strip()))
    return out


# --- the compose file -----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    return resolved_compose()


@pytest.fixture(scope="module")
def env() -> dict[str, str]:
    return read_env()


def test_env_file_documents_the_run_variables():
    lines = ENV_FILE.read_text(encoding="utf-8").splitlines()
    values = read_env()
    for name in RUN_VARIABLES:
        assert values.get(name), f"docker/.env gives no default for {name}"
        index = next(i for i, line in enumerate(lines) if line.startswith(f"{name}="))
        assert lines[index - 1].startswith("#"), f"docker/.env: {name} has no comment above it"
    check_run(values["RUN"])
    # The default run is a real one: the scenario loads with that many robots, and compose's replicas match it.
    loaded = scenarios.load(
        values["SCENARIO"],
        profile=values["PROFILE"],
        robots=int(values["ROBOTS"]),
        seed=int(values["SEED"]),
        controller=values["CONTROLLER"],
    )
    assert len(loaded.robots) == int(values["ROBOTS"])


def test_compose_has_the_four_services(compose):
    assert set(compose["services"]) == SERVICES


@pytest.mark.parametrize("name", sorted(SERVICES))
def test_every_command_is_a_valid_fallin_invocation(compose, name):
    args = parse_fallin(command_argv(compose["services"][name]))
    assert args.command == name if name != "recorder" else args.command == "record"


def test_commands_carry_the_env_values(compose, env):
    services = compose["services"]
    world = parse_fallin(command_argv(services["world"]))
    assert (world.scenario, world.profile, world.clock, world.run) == (
        env["SCENARIO"],
        env["PROFILE"],
        env["CLOCK"],
        env["RUN"],
    )
    assert (world.seed, world.robots, world.controller) == (int(env["SEED"]), int(env["ROBOTS"]), env["CONTROLLER"])
    assert world.json, "the world prints its summary as JSON, so `docker compose logs world` can be parsed"
    assert world.start_timeout >= 60, "replicas come up slowly; the world must wait for them"
    recorder = parse_fallin(command_argv(services["recorder"]))
    assert recorder.run == env["RUN"]
    assert recorder.output == f"/data/{env['RUN']}.mcap"
    assert any(volume.endswith(":/data") for volume in services["recorder"]["volumes"]), "the recording is lost"
    assert "recordings" in compose["volumes"]
    assert parse_fallin(command_argv(services["robot"])).run == env["RUN"]


def test_router_listens_where_the_others_connect(compose, monkeypatch):
    services = compose["services"]
    router = parse_fallin(command_argv(services["router"]))
    assert router.listen == ["tcp/0.0.0.0:7447"], "the router must listen on every interface of its container"
    for name in ("world", "recorder", "robot"):
        variables = environment(services[name])
        assert variables[ENV_CONNECT] == "tcp/router:7447", f"{name} does not connect to the router service"
        # The variables as fallin reads them: zenoh accepts the endpoint, and an empty config file name means none.
        for key in list(os.environ):
            if key.startswith("FALLIN_"):
                monkeypatch.delenv(key)
        for key, value in variables.items():
            monkeypatch.setenv(key, value)
        settings = effective_settings(parse_fallin(command_argv(services[name])))
        assert settings.connect == ("tcp/router:7447",) and settings.mode == "client"
        assert settings.config_file is None
    assert environment(services["router"])[ENV_ZENOH_CONFIG] == ""


def test_the_router_is_published_only_when_asked(compose):
    assert all("ports" not in service for service in compose["services"].values()), "a host port can be taken"
    published = resolved_compose(path=PUBLISH)["services"]["router"]["ports"]
    assert published == ["127.0.0.1:7447:7447"], "docker/publish.yaml publishes on this host only by default"
    assert resolved_compose({"ROUTER_PUBLISH": "0.0.0.0:7447"}, PUBLISH)["services"]["router"]["ports"] == [
        "0.0.0.0:7447:7447"
    ]


def test_the_config_mount_is_not_the_docker_directory(compose, env):
    for name, service in compose["services"].items():
        (config,) = [volume for volume in service["volumes"] if volume.endswith(":/etc/fallin:ro")]
        mounted = (DOCKER / config.split(":")[0]).resolve()
        assert mounted != DOCKER and mounted.is_dir(), f"{name} mounts {mounted}"
        assert not (mounted / ".env").exists()


def test_robot_replicas_carry_no_id(compose, env):
    robot = compose["services"]["robot"]
    argv = command_argv(robot)
    args = parse_fallin(argv)
    assert args.id is None and not any(arg == "--id" or arg.startswith("--id=") for arg in argv)
    assert not any("ID" in key.upper() and key.startswith("FALLIN") for key in environment(robot))
    assert str(robot["deploy"]["replicas"]) == env["ROBOTS"]
    assert str(robot["restart"]).startswith("on-failure")
    # A restarted container takes its old id back: the id file is in the container's own filesystem.
    assert args.id_file is not None and not str(args.id_file).startswith(("/data", "/etc/fallin"))
    # What would break `--scale robot=N`: a fixed container name or a fixed published host port.
    assert "container_name" not in robot and "ports" not in robot and "hostname" not in robot


def test_start_order_rests_on_healthchecks(compose):
    services = compose["services"]
    assert healthcheck_argv(services["router"])
    assert "7447" in " ".join(healthcheck_argv(services["router"]))
    for name in ("world", "recorder", "robot"):
        depends = services[name]["depends_on"]
        assert depends["router"]["condition"] == "service_healthy", f"{name} may start before the router listens"
    assert services["world"]["depends_on"]["recorder"]["condition"] == "service_healthy"
    assert services["robot"]["depends_on"]["world"]["condition"] in ("service_started", "service_healthy")
    recorder = parse_fallin(command_argv(services["recorder"]))
    assert recorder.output in healthcheck_argv(services["recorder"])
    # The world and the recorder end with the run; restarting them would start (or record) a second run.
    assert str(services["world"].get("restart", "no")) == "no"
    assert str(services["recorder"].get("restart", "no")) == "no"


def test_start_order_is_router_recorder_world_robots(compose):
    assert start_order(compose) == ["router", "recorder", "world", "robot"]


def start_order(compose: Mapping[str, Any]) -> list[str]:
    """The services in an order that honours depends_on (compose's own start order)."""
    services = compose["services"]
    order: list[str] = []

    def visit(name: str, path: tuple[str, ...]) -> None:
        assert name not in path, f"depends_on cycle: {' -> '.join((*path, name))}"
        if name in order:
            return
        for dependency in sorted(services[name].get("depends_on") or {}):
            visit(dependency, (*path, name))
        order.append(name)

    for name in sorted(services, key=lambda n: (len(services[n].get("depends_on") or {}), n)):
        visit(name, ())
    return order


def test_a_missing_variable_is_an_error_not_an_empty_argument():
    with pytest.raises(InterpolationError, match="RUN"):
        resolved_compose({"RUN": ""})
    assert interpolate("a$$b ${X:-d} ${Y-e} ${Z:+f}", {"Y": "", "Z": "1"}) == "a$b d  f"


def test_every_service_uses_the_one_image_built_once(compose):
    images = {service["image"] for service in compose["services"].values()}
    assert images == {"fallin:local"}
    builds = {name: service["build"] for name, service in compose["services"].items() if "build" in service}
    assert builds == {
        "router": {"context": "..", "dockerfile": "docker/Dockerfile", "args": {"BASE_IMAGE": "python:3.11-slim"}}
    }, "every service that builds makes the image again (and leaves the one before dangling)"
    assert (COMPOSE.parent / ".." / "docker" / "Dockerfile").resolve() == DOCKERFILE
    with_base = resolved_compose({"BASE_IMAGE": "fallin-base:bookworm"})
    assert with_base["services"]["router"]["build"]["args"] == {"BASE_IMAGE": "fallin-base:bookworm"}


# --- the Dockerfile ---------------------------------------------------------------------------------------------


def test_dockerfile_runs_fallin_as_a_user_without_privileges():
    instructions = dockerfile_instructions()
    froms = [args for word, args in instructions if word == "FROM"]
    assert froms == ["${BASE_IMAGE}"], "the base image is a build argument"
    assert instructions[0] == ("ARG", "BASE_IMAGE=python:3.11-slim")
    users = [args for word, args in instructions if word == "USER"]
    assert users and users[-1] not in ("root", "0") and not users[-1].startswith(("root:", "0:"))
    last_user = max(i for i, (word, _) in enumerate(instructions) if word == "USER")
    assert all(word != "RUN" for word, _ in instructions[last_user:]), "a RUN after USER would need root"
    entrypoints = [args for word, args in instructions if word == "ENTRYPOINT"]
    assert len(entrypoints) == 1 and json.loads(entrypoints[0]) == ["fallin"]


def test_dockerfile_installs_the_project_from_the_repository():
    instructions = dockerfile_instructions()
    copied = set()
    for word, args in instructions:
        if word == "COPY":
            *sources, _ = args.split()
            copied.update(source.rstrip("/") for source in sources if not source.startswith("--"))
    project = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    folders = project["tool"]["setuptools"]["package-dir"].values()  # fallin.agents is agents/, ...
    needed = {"pyproject.toml", project["project"]["readme"], *folders}
    assert needed <= copied, f"the image lacks {needed - copied}"
    assert all((REPO / source).exists() for source in copied)
    runs = " ".join(args for word, args in instructions if word == "RUN")
    assert re.search(r"pip install (\S+ )*\.(\s|$)", runs), "the project is not pip-installed"


def test_dockerfile_pins_every_dependency():
    """docker/constraints.txt pins the runtime dependencies (and the build backend) that pyproject.toml asks for, at
    versions that satisfy it, and the Dockerfile installs with it."""
    pins = {}
    for line in CONSTRAINTS.read_text(encoding="utf-8").splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, version = line.partition("==")
            assert version, f"docker/constraints.txt: {line!r} is not NAME==VERSION"
            pins[re.sub(r"[-_.]+", "-", name).lower()] = version
    project = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    wanted = [*project["project"]["dependencies"], *project["build-system"]["requires"]]
    for text in wanted:
        requirement = Requirement(text)
        name = re.sub(r"[-_.]+", "-", requirement.name).lower()
        assert name in pins, f"docker/constraints.txt does not pin {name}"
        assert requirement.specifier.contains(pins[name]), f"{name}=={pins[name]} does not satisfy {text}"
    runs = [args for word, args in dockerfile_instructions() if word == "RUN"]
    assert any("PIP_CONSTRAINT=" in run and "pip install ." in run for run in runs)
