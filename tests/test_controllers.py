"""The controller registry: a name picks the controller wherever parameters travel, and a bad name is an
error that names the key."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest
from zenoh_helpers import fallin

from fallin.agents.controllers import exchange, ladder
from fallin.agents.controllers import paper as controller
from fallin.agents.controllers import registry as controllers
from fallin.agents.params import ControllerParams
from fallin.agents.wire import ClaimReply, decode, encode, params_to_dict
from fallin.world import scenario as sc

ROOT = Path(__file__).resolve().parents[1]
BASE = {"name": "t", "robots": [{"id": 1, "x": 0.0}, {"id": 2, "x": 1.0}]}


def test_the_registry_holds_the_three_controllers_and_paper_is_the_default() -> None:
    assert set(controllers.CONTROLLERS) == {"paper", "exchange", "ladder"}
    assert controllers.get("paper").step is controller.step
    assert controllers.get("exchange").step is exchange.step
    assert controllers.get("ladder").step is ladder.step
    # The scenario asks each controller whether it can run from a start line; only the ladder has conditions.
    uneven = ([0.0, 1.0, 3.0], [math.pi / 2] * 3, True, ControllerParams(name="ladder"))
    assert controllers.get("paper").line_problems(*uneven) == controllers.get("exchange").line_problems(*uneven) == []
    assert controllers.get("ladder").line_problems is ladder.line_problems and ladder.line_problems(*uneven)
    assert ControllerParams().name == "paper"
    assert sc.load("paper-a").profile.controller.name == "paper"


def test_an_unknown_name_is_refused_naming_the_key() -> None:
    refusal = (
        r"controller\.name must be 'paper' or 'exchange' or 'ladder', an installed plugin \(fallin\.controllers: .*\) "
        r"or module:NAME, got 'nope'"
    )
    with pytest.raises(ValueError, match=f"^{refusal}$"):
        controllers.get("nope")  # the registry knows the names; the parameters only that there is one
    with pytest.raises(ValueError, match=r"controller\.name must be a controller's name, got ''"):
        ControllerParams(name="")
    with pytest.raises(sc.ScenarioError, match=refusal):
        sc.from_dict({**BASE, "controller": {"name": "nope"}})
    with pytest.raises(sc.ScenarioError, match=r"controller\.name must be a string, got 3"):
        sc.from_dict({**BASE, "controller": {"name": 3}})


def test_the_name_comes_from_the_scenario_file_or_the_override() -> None:
    assert sc.from_dict({**BASE, "controller": {"name": "exchange"}}).profile.controller.name == "exchange"
    assert sc.load("random", robots=3, controller="exchange").profile.controller.name == "exchange"
    with pytest.raises(sc.ScenarioError, match=r"controller\.name"):
        sc.load("random", robots=3, controller="nope")


def test_the_name_travels_in_the_claim_reply() -> None:
    params = replace(ControllerParams(), name="exchange")
    reply = decode(encode(ClaimReply(robot=2, run="r", seed=1, params=params_to_dict(params))), ClaimReply)
    assert reply.controller_params().name == "exchange"
    assert controllers.get(reply.controller_params().name) is controllers.CONTROLLERS["exchange"]


def test_sim_takes_the_controller_by_name() -> None:
    command = ["sim", "--scenario", "random", "--robots", "3", "--seed", "2"]
    ran = fallin(*command, "--controller", "exchange", "--max-time", "3", "--json")
    assert ran.returncode == 1, ran.stderr  # not converged in 3 s, but it ran the exchange controller
    assert json.loads(ran.stdout)["sim_time"] == pytest.approx(3.0)
    refused = fallin(*command, "--controller", "nope")
    assert refused.returncode == 2
    assert "controller.name must be 'paper' or 'exchange' or 'ladder', an installed plugin" in refused.stderr
    assert "or module:NAME, got 'nope'" in refused.stderr
