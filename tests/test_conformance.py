"""`fallin conformance`: the rules judged on their own, and the checker run as a process on real robots."""

import json
import sys

import pytest
from zenoh_helpers import FALLIN, REPO_ROOT, fallin_child, free_port, stop

from fallin.agents.params import ControllerParams
from fallin.agents.wire import Command, Observation, WireError, decode
from fallin.tools.cli import main as cli
from fallin.tools.conformance.rules import RULES, Trace, bad_observations, judge

BROKEN = str(REPO_ROOT / "tests" / "robots" / "broken_robot.py")
ROBOT = [sys.executable, *FALLIN, "robot", "--run", "{run}"]
CHECK_TIMEOUT = 30.0


def conformance(*argv: str) -> tuple[int, list[str]]:
    """`fallin conformance --port P ARGV...` as a process: its exit status and its stdout lines."""
    proc = fallin_child("conformance", "--port", str(free_port()), *argv)
    try:
        status = proc.wait(timeout=CHECK_TIMEOUT)
    finally:
        stop(proc)  # nothing of its group (the robot) is left
    return status, proc.rest("out")


def failed(lines: list[str]) -> dict[str, str]:
    """Rule -> detail of the FAIL lines; every line is a PASS or FAIL line of a known rule, in RULES order."""
    assert [line.split(":")[0].split()[1] for line in lines] == list(RULES), lines
    assert all(line.startswith(("PASS ", "FAIL ")) for line in lines), lines
    return {line.split(":")[0].split()[1]: line.split(": ", 1)[1] for line in lines if line.startswith("FAIL")}


def test_every_bad_observation_breaks_the_contract():
    good = Observation(robot=2, tick=5, t=0.5, y=0.01, heading=1.5)
    cases = bad_observations(good, other_robot=3)
    assert len({label for label, _, _ in cases}) == len(cases) >= 12
    for label, payload, _ in cases:
        if label == "another robot's id":
            assert decode(payload, Observation).robot == 3
            continue
        with pytest.raises(WireError):
            decode(payload, Observation)


def _trace(**fields) -> Trace:
    return Trace(params=ControllerParams(), command_timeout=2.0, exit_timeout=5.0, **fields)


def test_a_robot_deaf_to_tick_0_fails_subscribe_first_and_is_told_why():
    commands = [(Command(robot=2, tick=t), t) for t in (1, 2)]
    trace = _trace(granted=2, claims=[None], claimed_at=0.0, token_at=0.1, published=[0, 1, 2], commands=commands)
    trace.obs_matched_at_token = False
    results = {r.rule: r for r in judge(trace)}
    assert not results["subscribe-first"].passed
    assert "subscribe to obs" in results["subscribe-first"].detail
    assert "no subscriber" in results["subscribe-first"].detail
    assert "no command for tick 0" in results["one-command-per-observation"].detail
    assert results["token"].passed and results["claim"].passed


def test_bad_usage_exits_2_with_one_line(capsys):
    assert cli.main(["conformance"]) == 2
    assert cli.main(["conformance", "--ticks", "3", "--", "true"]) == 2
    assert cli.main(["conformance", "--run", "a/b", "--", "true"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 3 and "no robot command" in err[0] and "--ticks" in err[1] and "run name" in err[2]


def test_a_command_that_cannot_start_exits_2():
    status, lines = conformance("--", str(REPO_ROOT / "no-such-robot"))
    assert (status, lines) == (2, [])


@pytest.mark.parametrize("profile", ["lifelike", "field"])
def test_fallin_robot_passes_every_rule(profile: str):
    # A generous command timeout: only a robot that does not answer waits for it, and a slow reply on a loaded
    # machine must not read as a late one. Under field the robot observes dead-reckoned y and heading on its own clock.
    status, lines = conformance("--json", "--profile", profile, "--command-timeout", "10", "--", *ROBOT)
    results = json.loads("\n".join(lines))
    assert [r["rule"] for r in results] == list(RULES)
    assert [r for r in results if not r["passed"]] == []
    assert status == 0
    by_rule = {r["rule"]: r["detail"] for r in results}
    assert "40 observations" in by_rule["one-command-per-observation"]
    assert "lateral 0 (unicycle drive)" in by_rule["params"]


def test_the_broken_robot_without_its_fault_passes():
    status, lines = conformance("--command-timeout", "10", "--", sys.executable, BROKEN, "--fault", "none")
    assert (failed(lines), status) == ({}, 0)


@pytest.mark.parametrize(
    ("fault", "rules", "words", "extra"),
    [
        ("wrong-tick", {"one-command-per-observation"}, "ticks not observed yet: 1, 2", []),
        ("skip", {"one-command-per-observation"}, "no command for tick 2", []),
        ("lateral", {"params"}, "lateral 0.1 on a unicycle drive", []),
        ("never-exit", {"exit"}, "still running 1 s after 'finished'", ["--exit-timeout", "1"]),
        (
            "crash-on-bad",
            {"bad-observations", "one-command-per-observation", "exit"},
            "exited with status 1 at tick 5",
            [],
        ),
    ],
)
def test_a_broken_robot_fails_the_rule_it_breaks(fault, rules, words, extra):
    # A generous command timeout (as above): only a robot that does not answer waits for it, and a slow reply
    # on a loaded machine must not read as a late one.
    timeout = "2" if fault == "skip" else "10"
    status, lines = conformance("--command-timeout", timeout, *extra, "--", sys.executable, BROKEN, "--fault", fault)
    failures = failed(lines)
    assert set(failures) == rules, lines
    first = "bad-observations" if fault == "crash-on-bad" else next(iter(rules))
    assert words in failures[first]
    assert status == 1


def test_a_token_before_the_claim_or_for_another_id_fails_the_token_rule():
    early = _trace(granted=2, claims=[2], claimed_at=1.0, token_at=0.5, tokens=[(0.5, "fallin/r/alive/robot/2", True)])
    assert "before the claim" in {r.rule: r.detail for r in judge(early)}["token"]
    tokens = [(1.1, "fallin/r/alive/robot/2", True), (1.2, "fallin/r/alive/robot/3", True)]
    other = _trace(granted=2, claims=[None], claimed_at=1.0, token_at=1.1, tokens=tokens)
    results = {r.rule: r for r in judge(other)}
    assert not results["token"].passed and "fallin/r/alive/robot/3" in results["token"].detail
