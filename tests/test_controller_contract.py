"""The controller contract's checks (agents/controllers/contract.py), in-process: the built-in controllers pass
every rule, and each rule fails, naming why, for a controller made to break just it."""

from __future__ import annotations

import math
import types

import pytest

from fallin.agents.controllers import contract, registry
from fallin.agents.params import ControllerParams
from fallin.agents.wire import Command, Status


def passing(**changes) -> types.SimpleNamespace:
    """A controller that passes every rule (it stands still), with `changes` to break one."""
    functions = {
        "initial_memory": lambda robot, seed: {"robot": robot, "steps": 0},
        "step": lambda obs, memory, params: (Command(obs.robot, obs.tick), {**memory, "steps": memory["steps"] + 1}),
        "status": lambda memory, tick: Status(robot=memory["robot"], tick=tick, role="alone", state="still"),
    }
    return types.SimpleNamespace(**{**functions, **changes})


def problems(source, modules=()) -> dict[str, str]:
    return {check.name: check.problem for check in contract.checks(contract.controller_of(source), modules)}


@pytest.mark.parametrize("name", sorted(registry.CONTROLLERS))
def test_the_built_in_controllers_pass_every_rule(name):
    found = registry.CONTROLLERS[name]
    assert problems(found, contract.owners(found)) == dict.fromkeys(
        ["memory round trip", "determinism", "purity", "no module state", "finite commands", "status"], ""
    )


def test_a_controller_that_passes_passes():
    assert not any(problems(passing()).values())


def test_hidden_state_that_changes_the_commands_fails_determinism_and_purity():
    calls = []

    def step(obs, memory, params):
        calls.append(obs.tick)
        return Command(obs.robot, obs.tick, linear=0.001 * len(calls)), memory

    found = problems(passing(step=step))
    assert found["determinism"].startswith("two runs on the same observations differ at step 0")
    assert "hidden state" in found["purity"]


def test_a_step_that_changes_the_memory_it_was_given_fails_purity():
    def step(obs, memory, params):
        memory["steps"] += 1
        return Command(obs.robot, obs.tick), memory

    assert problems(passing(step=step))["purity"] == "step changed the memory it was given (robot 1, step 0)"


def test_a_memory_msgspec_cannot_copy_fails_the_round_trip():
    found = problems(passing(initial_memory=lambda robot, seed: object(), status=lambda m, t: Status(1, t, "a", "b")))
    assert found["memory round trip"].startswith("msgspec cannot copy the memory (object)")


def test_module_state_is_caught_even_when_the_commands_do_not_show_it():
    module = types.ModuleType("counting")
    module.COUNT = [0]

    def step(obs, memory, params):
        module.COUNT[0] += 1
        return Command(obs.robot, obs.tick), memory

    found = problems(passing(step=step), [module])
    assert found["no module state"] == "module state changed during the checks: counting.COUNT"
    assert found["determinism"] == found["purity"] == ""


@pytest.mark.parametrize(
    ("step", "problem"),
    [
        (lambda obs, m, p: (Command(obs.robot, obs.tick, linear=math.inf), m), "a non-finite command"),
        (lambda obs, m, p: ((0.0, 0.0, 0.0), m), "step returned a tuple, not a Command"),
        (lambda obs, m, p: (Command(obs.robot, obs.tick + 1), m), "a command for robot 2 tick 1, not robot 2 tick 0"),
        (lambda obs, m, p: (Command(obs.robot, obs.tick, linear=1e3), m), "a command outside the wire contract"),
        (lambda obs, m, p: (Command(obs.robot, obs.tick, linear=1 / obs.t), m), "raised ZeroDivisionError"),
    ],
    ids=["inf", "not-a-command", "wrong-tick", "too-fast", "raises"],
)
def test_commands_on_adversarial_observations_must_be_finite_commands_within_the_contract(step, problem):
    assert problems(passing(step=step))["finite commands"].startswith(problem)


STILL = """
from fallin.agents.wire import Command, Status

SPEED = {speed}


def initial_memory(robot, seed):
    return robot


def step(obs, memory, params):
    return Command(obs.robot, obs.tick, linear=SPEED), memory


def status(memory, tick):
    return Status(robot=memory, tick=tick, role="alone", state="still")
"""


def test_a_plugin_is_checked_once_and_refused_in_one_line(tmp_path, monkeypatch):
    (tmp_path / "still.py").write_text(STILL.format(speed="0.0"))
    (tmp_path / "runaway.py").write_text(STILL.format(speed="float('nan')"))
    monkeypatch.syspath_prepend(str(tmp_path))
    assert registry.get("still:") is registry.get("still:")  # loaded and checked once per process
    with pytest.raises(ValueError, match=r"^controller 'still:nothing' does not load: still has no attribute 'nothin"):
        registry.get("still:nothing")
    with pytest.raises(ValueError, match=r"^controller 'runaway:' breaks the contract: finite commands: a non-fin"):
        registry.get("runaway:")
    with pytest.raises(ValueError, match=r"^controller ':x' does not load: no module before the ':'$"):
        registry.get(":x")


def test_a_line_problems_of_three_arguments_is_given_no_parameters() -> None:
    # The scenario passes the controller's parameters as a fourth argument; a plugin written for three still loads.
    module = types.SimpleNamespace(
        initial_memory=lambda robot, seed: None,
        step=lambda obs, memory, params: (None, memory),
        status=lambda memory, tick: None,
        line_problems=lambda xs, headings, laser: ["three"] if laser else [],
    )
    assert contract.controller_of(module).line_problems([0.0], [0.0], True, ControllerParams()) == ["three"]
    assert (
        contract.controller_of(types.SimpleNamespace(**{**vars(module), "line_problems": None})).line_problems(
            [0.0], [0.0], True, ControllerParams()
        )
        == []
    )
