"""The zenoh key expressions of a run: `Keys` for absolute keys, `Relative` for the same keys relative to
"fallin/<run>/" (what an access-control rule or a recording topic needs). Nothing else spells a key."""

from __future__ import annotations

import re
from dataclasses import dataclass

from fallin.agents.wire.contract import MAX_ROBOTS, ROOT, RUN_PATTERN, WireError, kind, show

_RUN_RE = re.compile(RUN_PATTERN)
_ID_RE = re.compile(r"[1-9][0-9]{0,3}")
ANY = "*"
"""In place of a robot id: every robot."""


def check_run(run: str) -> str:
    """`run` if it is a valid run name (RUN_PATTERN), else WireError."""
    if not isinstance(run, str) or not _RUN_RE.fullmatch(run):
        raise WireError(f"run name must match {RUN_PATTERN} (letters, digits, '_', '.', '-'), got {show(run)}")
    return run


def check_robot_id(robot_id: int) -> int:
    """`robot_id` if it is a valid robot id (an int in 1..MAX_ROBOTS), else WireError."""
    if isinstance(robot_id, bool) or not isinstance(robot_id, int):
        raise WireError(f"robot id must be an integer, got {kind(robot_id)} {show(robot_id)}")
    if not 1 <= robot_id <= MAX_ROBOTS:
        raise WireError(f"robot id must be in [1, {MAX_ROBOTS}], got {robot_id}")
    return robot_id


def _robot_chunk(robot_id: int | str) -> str:
    return ANY if robot_id == ANY else str(check_robot_id(robot_id))  # type: ignore[arg-type]


class Relative:
    """Key expressions relative to "fallin/<run>/". A robot id may be `ANY` ("*")."""

    ALL = "**"
    WORLD_STATE = "world/state"
    WORLD_EVENTS = "world/events"
    WORLD_CLAIM = "world/claim"
    ALIVE_WORLD = "alive/world"
    ALIVE_RECORDER = "alive/recorder"
    """Liveliness token of a recorder, once it is subscribed (a world started with --wait-recorder waits for it)."""
    ALIVE_ALL = "alive/**"
    SCENE = "foxglove/scene"
    """The Foxglove scene channel of a recording and of the live view (no zenoh traffic)."""
    LOG = "foxglove/log"
    """The live view's Foxglove log channel (no zenoh traffic)."""
    ALIVE = "alive"
    """The recorder's channel of liveliness changes (no zenoh traffic)."""
    PING = "ping"
    PONG = "pong"
    """The zenoh round-trip benchmark's two keys."""

    @staticmethod
    def obs(robot_id: int | str = ANY) -> str:
        return f"robot/{_robot_chunk(robot_id)}/obs"

    @staticmethod
    def cmd(robot_id: int | str = ANY) -> str:
        return f"robot/{_robot_chunk(robot_id)}/cmd"

    @staticmethod
    def status(robot_id: int | str = ANY) -> str:
        return f"robot/{_robot_chunk(robot_id)}/status"

    @staticmethod
    def alive_robot(robot_id: int | str = ANY) -> str:
        return f"alive/robot/{_robot_chunk(robot_id)}"


_ROBOT_KINDS = {"obs": "obs", "cmd": "cmd", "status": "status"}
_WORLD_KINDS = {"state": "world_state", "events": "event", "claim": "claim_reply"}


@dataclass(frozen=True)
class Keys:
    """The zenoh key expressions of one run, all under "fallin/<run>"."""

    run: str

    def __post_init__(self) -> None:
        check_run(self.run)

    @property
    def prefix(self) -> str:
        """The root of this run: "fallin/<run>"."""
        return f"{ROOT}/{self.run}"

    def absolute(self, relative: str) -> str:
        """The key of this run for a key relative to "fallin/<run>/" (one of `Relative`)."""
        return f"{self.prefix}/{relative}"

    def relative(self, key: object) -> str | None:
        """`key` relative to "fallin/<run>/", or None if it is not under this run."""
        text = str(key)  # also takes a zenoh.KeyExpr
        start = self.prefix + "/"
        return text[len(start) :] if text.startswith(start) else None

    @property
    def all(self) -> str:
        """Everything of this run: "fallin/<run>/**"."""
        return self.absolute(Relative.ALL)

    def obs(self, robot_id: int) -> str:
        """Observations for a robot (world -> robot)."""
        return self.absolute(Relative.obs(check_robot_id(robot_id)))

    def cmd(self, robot_id: int) -> str:
        """Commands from a robot (robot -> world)."""
        return self.absolute(Relative.cmd(check_robot_id(robot_id)))

    def status(self, robot_id: int) -> str:
        """Status reports from a robot."""
        return self.absolute(Relative.status(check_robot_id(robot_id)))

    @property
    def obs_any(self) -> str:
        return self.absolute(Relative.obs())

    @property
    def cmd_any(self) -> str:
        return self.absolute(Relative.cmd())

    @property
    def status_any(self) -> str:
        return self.absolute(Relative.status())

    @property
    def world_state(self) -> str:
        """Ground truth after each tick (`WorldState`)."""
        return self.absolute(Relative.WORLD_STATE)

    @property
    def world_events(self) -> str:
        """Run events (`Event`)."""
        return self.absolute(Relative.WORLD_EVENTS)

    @property
    def world_claim(self) -> str:
        """The world's queryable for ids: the query carries a `ClaimRequest`, the reply a `ClaimReply`."""
        return self.absolute(Relative.WORLD_CLAIM)

    @property
    def alive_world(self) -> str:
        """Liveliness token of the world server."""
        return self.absolute(Relative.ALIVE_WORLD)

    @property
    def alive_recorder(self) -> str:
        """Liveliness token of a recorder of the run (declared once it is subscribed)."""
        return self.absolute(Relative.ALIVE_RECORDER)

    def alive_robot(self, robot_id: int) -> str:
        """Liveliness token of one robot."""
        return self.absolute(Relative.alive_robot(check_robot_id(robot_id)))

    @property
    def alive_robots(self) -> str:
        return self.absolute(Relative.alive_robot())

    @property
    def alive_all(self) -> str:
        """Every liveliness token of this run: "fallin/<run>/alive/**"."""
        return self.absolute(Relative.ALIVE_ALL)

    @property
    def scene(self) -> str:
        """The recording's Foxglove scene topic."""
        return self.absolute(Relative.SCENE)

    @property
    def foxglove_log(self) -> str:
        """The live view's Foxglove log topic."""
        return self.absolute(Relative.LOG)

    @property
    def alive_channel(self) -> str:
        """The recording's topic of liveliness changes."""
        return self.absolute(Relative.ALIVE)

    def robot_of(self, key: str) -> int | None:
        """The robot id in a per-robot key of this run (obs, cmd, status, alive/robot), else None."""
        parts = self._parts(key)
        if parts is None:
            return None
        if len(parts) == 3 and parts[0] == "robot" and parts[2] in _ROBOT_KINDS:
            return _parse_id(parts[1])
        if len(parts) == 3 and parts[:2] == ["alive", "robot"]:
            return _parse_id(parts[2])
        return None

    def channel_kind(self, key: str) -> str | None:
        """The type name (a key of SCHEMAS) of the messages on a key of this run, else None. A '*' in place of
        the robot id is accepted. Liveliness keys carry no message: None (see `is_alive`)."""
        parts = self._parts(key)
        if parts is None or len(parts) not in (2, 3):
            return None
        if len(parts) == 3 and parts[0] == "robot" and (parts[1] == ANY or _parse_id(parts[1]) is not None):
            return _ROBOT_KINDS.get(parts[2])
        if len(parts) == 2 and parts[0] == "world":
            return _WORLD_KINDS.get(parts[1])
        return None

    def is_alive(self, key: str) -> bool:
        """Whether `key` is a liveliness key of this run (the world's, or a robot's)."""
        parts = self._parts(key)
        if parts == ["alive", "world"]:
            return True
        if parts is None or len(parts) != 3 or parts[:2] != ["alive", "robot"]:
            return False
        return parts[2] == ANY or _parse_id(parts[2]) is not None

    def _parts(self, key: object) -> list[str] | None:
        """The chunks of `key` after "fallin/<run>/", or None if it is not under this run."""
        rest = self.relative(key)
        return None if rest is None else rest.split("/")


def _parse_id(chunk: str) -> int | None:
    if not _ID_RE.fullmatch(chunk):
        return None
    value = int(chunk)
    return value if value <= MAX_ROBOTS else None
