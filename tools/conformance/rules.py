"""The rules of the wire contract that `fallin conformance` checks, judged on what its stand-in world saw.

`Trace` is everything the stand-in world (tools/conformance/checker.py) recorded about one robot process: its claims,
its liveliness tokens, the observations it was sent (good and deliberately bad), every message it published and
how it ended. `judge(trace)` turns it into one `RuleResult` per rule of `RULES`, in that order. Nothing here
touches zenoh, so the rules can be read, and tested, on their own.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any

from fallin.agents.params import ControllerParams
from fallin.agents.wire import MAX_PAYLOAD, Command, Observation, Relative, encode

RULES = {
    "claim": "claims an id with a valid claim_request on fallin/<run>/world/claim",
    "token": "declares its liveliness token fallin/<run>/alive/robot/<id> after the claim, for its own id only",
    "subscribe-first": "hears the first observation, published as soon as its token appears (subscribed first)",
    "one-command-per-observation": "answers every observation with exactly one cmd of the same tick, in time",
    "schema": "every cmd and status it publishes is schema-valid, names its robot, and is on its own keys",
    "params": "its commands honour the run's params: max_speed, max_turn_rate, lateral 0 on a unicycle drive",
    "bad-observations": "survives bad observations on its obs key: answers none of them, keeps replying to the rest",
    "exit": "exits 0 within the exit timeout of the event 'finished', and not before",
}
BAD_TICK = 1_000_000
"""Bad observations that carry a tick carry BAD_TICK + their index: a command for such a tick answered one."""
_TOLERANCE = 1e-9


@dataclass(frozen=True)
class RuleResult:
    rule: str
    passed: bool
    detail: str

    def line(self) -> str:
        return f"{'PASS' if self.passed else 'FAIL'} {self.rule}: {self.detail}"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class Trace:
    """What the stand-in world saw of one robot process (times are monotonic seconds)."""

    params: ControllerParams
    command_timeout: float
    exit_timeout: float
    claims: list[int | None] = field(default_factory=list)  # valid requests: the id asked for (None: any)
    bad_claims: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)
    granted: int | None = None
    claimed_at: float | None = None
    tokens: list[tuple[float, str, bool]] = field(default_factory=list)  # (time, key, alive)
    token_at: float | None = None
    obs_matched_at_token: bool | None = None
    published: list[int] = field(default_factory=list)  # good ticks, in order
    bad_sent: list[tuple[str, int]] = field(default_factory=list)  # (label, tick)
    bad_after: int | None = None  # the bad observations went out just before this good tick
    commands: list[tuple[Command, int | None]] = field(default_factory=list)  # (valid own cmd, tick current then)
    statuses: int = 0
    invalid: list[str] = field(default_factory=list)
    foreign: list[str] = field(default_factory=list)  # keys it published on that are not its own
    gave_up: str | None = None
    exit_status: int | None = None
    exit_tick: int | None = None  # the tick current when it exited before "finished"
    finished_at: float | None = None
    exited_at: float | None = None
    stopped: bool = False  # still running after the exit timeout: stopped by the checker
    interrupted: bool = False


def bad_observations(good: Observation, other_robot: int) -> list[tuple[str, bytes, int]]:
    """(label, payload, tick) of payloads that break the contract, made from the good observation `good`;
    `other_robot` is an id that is not `good.robot`. `fallin.agents.wire.decode` refuses every one of them but "another
    robot's id", a valid observation on the wrong robot's key."""
    base = json.loads(encode(good))
    cases: list[tuple[str, Any]] = [
        ("not JSON", b'{"v":1,"type":"obs","robot":'),
        ("not UTF-8", b"\xff\xfe{}"),
        ("empty payload", b""),
        ("a JSON array", b"[1,2,3]"),
        ("wrong wire version", {"v": 3}),
        ("wrong message type (a cmd)", None),
        ("unknown field", {"speed": 1.0}),
        ("missing field (heading)", {"heading": ...}),
        ("another robot's id", {"robot": other_robot}),
        ("NaN as a string", {"y": "NaN"}),
        ("NaN literal", {"y": math.nan}),
        ("tick as a string", {"tick": "7"}),
        ("heading out of range", {"heading": 100.0}),
        ("negative fiducial range", {"fiducials": [{"id": other_robot, "range": -1.0, "bearing": 0.0}]}),
        ("oversized payload", "oversized"),
    ]
    out = []
    for index, (label, change) in enumerate(cases):
        tick = BAD_TICK + index
        if isinstance(change, bytes):
            payload = change
        elif change is None:
            payload = encode(Command(robot=good.robot, tick=tick))
        else:
            obj = {**base, "tick": tick}
            if isinstance(change, dict):
                obj.update(change)
            obj = {key: value for key, value in obj.items() if value is not ...}
            payload = json.dumps(obj, separators=(",", ":")).encode()
            if change == "oversized":
                payload += b" " * MAX_PAYLOAD  # still valid JSON, but over the size limit
        out.append((label, payload, tick))
    return out


def _ticks(ticks: list[int], limit: int = 6) -> str:
    shown = ", ".join(str(t) for t in ticks[:limit])
    return shown + (f" and {len(ticks) - limit} more" if len(ticks) > limit else "")


def _claim(trace: Trace) -> RuleResult:
    problems = [f"bad claim request: {trace.bad_claims[0]}"] if trace.bad_claims else []
    if trace.granted is None:
        if trace.refused:
            problems.append(f"refused: {trace.refused[0]}")
        elif trace.exit_status is not None:
            problems.append(f"the robot exited (status {trace.exit_status}) before it claimed an id")
        else:
            problems.append("no claim arrived before the timeout")
        return RuleResult("claim", False, "; ".join(problems))
    asked = trace.claims[0]
    detail = f"asked for {'any id' if asked is None else f'robot {asked}'}, granted robot {trace.granted}"
    return RuleResult("claim", not problems, "; ".join([*problems, detail]))


def _token(trace: Trace) -> RuleResult:
    if trace.granted is None:
        return RuleResult("token", False, "not reached: no id was granted")
    own = Relative.alive_robot(trace.granted)
    others = sorted({key for _, key, alive in trace.tokens if alive and not key.endswith(own)})
    early = trace.token_at is not None and trace.claimed_at is not None and trace.token_at < trace.claimed_at
    problems = [f"tokens for keys not its own: {', '.join(others)}"] if others else []
    if trace.token_at is None:
        problems.append(f"the world never saw the token .../{own}")
    elif early:
        problems.append(f"the token .../{own} appeared before the claim was granted")
    if problems:
        return RuleResult("token", False, "; ".join(problems))
    return RuleResult(
        "token", True, f"the world saw .../{own} {trace.token_at - trace.claimed_at:.2f} s after the claim"
    )


def _answers(trace: Trace) -> dict[int, list[int]]:
    """Tick -> the ticks that were current when each command for it arrived (observed ticks only)."""
    out: dict[int, list[int]] = {}
    for command, current in trace.commands:
        if current is not None and command.tick <= current:
            out.setdefault(command.tick, []).append(current)
    return out


def _replied(trace: Trace) -> set[int]:
    """The ticks during which the robot sent a command for that tick or a later one: it heard the observation."""
    bad = {tick for _, tick in trace.bad_sent}
    return {c for command, c in trace.commands if c is not None and command.tick >= c and command.tick not in bad}


def _subscribe_first(trace: Trace) -> RuleResult:
    if not trace.published:
        return RuleResult("subscribe-first", False, "not reached: no observation was published")
    if 0 in _replied(trace):
        return RuleResult("subscribe-first", True, "replied to tick 0, published as soon as its token appeared")
    unmatched = " (the world saw no subscriber on its obs key then)" if trace.obs_matched_at_token is False else ""
    return RuleResult(
        "subscribe-first",
        False,
        f"no reply to tick 0, published as soon as its token appeared{unmatched}: subscribe to "
        "obs (and world/events) before declaring the token",
    )


def _one_per_observation(trace: Trace) -> RuleResult:
    if not trace.published:
        return RuleResult("one-command-per-observation", False, "not reached: no observation was published")
    answers = _answers(trace)
    bad_ticks = {tick for _, tick in trace.bad_sent}
    missing = [t for t in trace.published if t not in answers]
    doubled = [t for t in trace.published if len(answers.get(t, ())) > 1]
    late = [t for t in trace.published if t in answers and answers[t][0] != t]
    early = sorted(
        {c.tick for c, current in trace.commands if c.tick not in bad_ticks and (current is None or c.tick > current)}
    )
    problems = []
    if missing:
        problems.append(f"no command for tick {_ticks(missing)}")
    if doubled:
        problems.append(f"more than one command for tick {_ticks(doubled)}")
    if late:
        problems.append(f"tick {_ticks(late)} answered after the world moved on ({trace.command_timeout:g} s)")
    if early:
        problems.append(f"commands for ticks not observed yet: {_ticks(early)}")
    if trace.gave_up:
        problems.append(trace.gave_up)
    if problems:
        return RuleResult("one-command-per-observation", False, "; ".join(problems))
    return RuleResult(
        "one-command-per-observation", True, f"{len(trace.published)} observations, one command each, with its tick"
    )


def _schema(trace: Trace) -> RuleResult:
    problems = []
    if trace.invalid:
        problems.append(f"{len(trace.invalid)} invalid message(s), the first: {trace.invalid[0]}")
    if trace.foreign:
        problems.append(f"published on keys not its own: {', '.join(sorted(set(trace.foreign))[:4])}")
    if problems:
        return RuleResult("schema", False, "; ".join(problems))
    if not trace.commands:
        return RuleResult("schema", False, "not reached: it published no command")
    return RuleResult("schema", True, f"{len(trace.commands)} cmd and {trace.statuses} status messages, all valid")


def _params(trace: Trace) -> RuleResult:
    p = trace.params
    if not trace.commands:
        return RuleResult("params", False, "not reached: it published no command")
    unicycle = p.drive != "holonomic"
    violations = []
    for command, _ in trace.commands:
        speed = math.hypot(command.linear, command.lateral)
        if unicycle and command.lateral != 0.0:
            violations.append(f"tick {command.tick}: lateral {command.lateral!r} on a unicycle drive (must be 0)")
        elif speed > p.max_speed * (1 + _TOLERANCE):
            violations.append(f"tick {command.tick}: speed {speed!r} > max_speed {p.max_speed!r}")
        elif abs(command.angular) > p.max_turn_rate * (1 + _TOLERANCE):
            violations.append(f"tick {command.tick}: angular {command.angular!r} > max_turn_rate {p.max_turn_rate!r}")
    if violations:
        return RuleResult("params", False, f"{len(violations)} command(s) break them, the first: {violations[0]}")
    return RuleResult(
        "params",
        True,
        f"{len(trace.commands)} commands within max_speed {p.max_speed:g} m/s and max_turn_rate "
        f"{p.max_turn_rate:g} rad/s" + (", lateral 0 (unicycle drive)" if unicycle else " (holonomic drive)"),
    )


def _bad_observations(trace: Trace) -> RuleResult:
    if trace.bad_after is None:
        return RuleResult("bad-observations", False, "not reached: no bad observation was sent")
    answered_bad = {command.tick for command, _ in trace.commands}
    answered = [label for label, tick in trace.bad_sent if tick in answered_bad]
    replied = _replied(trace)
    after = [t for t in trace.published if t >= trace.bad_after]
    unanswered = [t for t in after if t not in replied]
    problems = [f"answered {len(answered)} bad observation(s): {', '.join(answered)}"] if answered else []
    if trace.exit_tick is not None and trace.exit_tick >= trace.bad_after:
        problems.append(f"exited with status {trace.exit_status} at tick {trace.exit_tick}, after them")
    if unanswered:
        problems.append(f"replied to only {len(after) - len(unanswered)} of the {len(after)} observations after them")
    if problems:
        return RuleResult("bad-observations", False, "; ".join(problems))
    return RuleResult(
        "bad-observations",
        True,
        f"ignored {len(trace.bad_sent)} bad observations before tick {trace.bad_after} and replied to all "
        f"{len(after)} after them",
    )


def _exit(trace: Trace) -> RuleResult:
    if trace.exit_tick is not None or (trace.finished_at is None and trace.exit_status is not None):
        where = f" at tick {trace.exit_tick}" if trace.exit_tick is not None else ""
        return RuleResult("exit", False, f"exited with status {trace.exit_status}{where}, before 'finished'")
    if trace.finished_at is None:
        return RuleResult("exit", False, "not reached: 'finished' was not published")
    if trace.stopped or trace.exited_at is None:
        return RuleResult("exit", False, f"still running {trace.exit_timeout:g} s after 'finished': stopped it")
    after = trace.exited_at - trace.finished_at
    if trace.exit_status != 0:
        return RuleResult("exit", False, f"exited with status {trace.exit_status}, {after:.2f} s after 'finished'")
    return RuleResult("exit", True, f"exited 0, {after:.2f} s after 'finished'")


_JUDGES = {
    "claim": _claim,
    "token": _token,
    "subscribe-first": _subscribe_first,
    "one-command-per-observation": _one_per_observation,
    "schema": _schema,
    "params": _params,
    "bad-observations": _bad_observations,
    "exit": _exit,
}
assert _JUDGES.keys() == RULES.keys()


def judge(trace: Trace) -> list[RuleResult]:
    """One result per rule of RULES, in order. An interrupted check fails every rule it had not reached."""
    results = [_JUDGES[rule](trace) for rule in RULES]
    if trace.interrupted:
        results = [r if r.passed else RuleResult(r.rule, False, f"interrupted; {r.detail}") for r in results]
    return results
