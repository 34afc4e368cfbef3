"""The controller contract, and the checks that hold a controller to it.

A controller is three pure functions (`initial_memory(robot, seed)`, `step(observation, memory, params) -> (command,
memory)`, `status(memory, tick)`), optionally a fourth (`line_problems(xs, headings, laser[, params])`), a Memory
that msgspec can copy, no module state, and the same result for the same inputs: that is what lets a lockstep run
behind zenoh end on the floats of the in-process one. `checks` runs a controller through each rule on a short
scripted run and on adversarial observations, as PettingZoo's `api_test` does for an environment; a plugin is loaded
only if it passes them all (agents/controllers/plugins.py), and `fallin controller-check` prints them."""

from __future__ import annotations

import inspect
import math
import pickle
import sys
import types
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import msgspec

from fallin.agents.params import ControllerParams
from fallin.agents.wire import Command, Fiducial, LaserScan, Observation, Status, decode, encode

FUNCTIONS = ("initial_memory", "step", "status")
"""What every controller defines; `line_problems` is optional."""


@dataclass(frozen=True)
class Controller:
    """The pure functions of one controller; its memory type is the controller's own."""

    initial_memory: Callable[[int, int], Any]
    step: Callable[[Observation, Any, ControllerParams], tuple[Command, Any]]
    status: Callable[[Any, int], Status]
    line_problems: Callable[[Sequence[float], Sequence[float], bool, ControllerParams], list[str]] = (
        lambda xs, headings, laser, params: []
    )
    """Why a start line (the robots' x and headings, whether they have a laser, and the controller's parameters:
    its tick, body and drive) cannot run this controller."""


def controller_of(source: Any) -> Controller:
    """`source` (a module, a class or any object with the functions, or a Controller) as a Controller; ValueError
    naming the first function it lacks."""
    if isinstance(source, Controller):
        return source
    for name in FUNCTIONS:
        if not callable(getattr(source, name, None)):
            raise ValueError(f"it has no function {name}() (a controller has {', '.join(FUNCTIONS)})")
    problems = getattr(source, "line_problems", None)
    extra = {"line_problems": _with_params(problems)} if callable(problems) else {}
    return Controller(source.initial_memory, source.step, source.status, **extra)


def _with_params(problems: Callable[..., list[str]]) -> Callable[..., list[str]]:
    """`line_problems` taking the parameters as its fourth argument, for one written with only three."""
    try:
        takes = len(inspect.signature(problems).parameters)
    except (TypeError, ValueError):
        takes = 4
    if takes >= 4:
        return problems
    return lambda xs, headings, laser, params: problems(xs, headings, laser)


def owners(controller: Controller, *extra: types.ModuleType) -> list[types.ModuleType]:
    """The modules that define the controller's functions (and `extra`): those whose globals must not change."""
    found = {id(m): m for m in extra}
    for function in (controller.initial_memory, controller.step, controller.status):
        module = sys.modules.get(getattr(function, "__module__", None) or "")
        if module is not None:
            found[id(module)] = module
    return list(found.values())


@dataclass(frozen=True)
class Check:
    """One rule of the contract and how a controller fared: `problem` is empty when it passed."""

    name: str
    problem: str = ""

    @property
    def passed(self) -> bool:
        return not self.problem


SCRIPT_TICKS = 40
TICK = 0.1


def scripted_observations(robot: int, ticks: int = SCRIPT_TICKS) -> list[Observation]:
    """A plausible run of observations for `robot` of three: its neighbours drift in and out of sight."""
    observations = []
    for tick in range(ticks):
        phase = 0.3 * tick + robot
        fiducials = tuple(
            Fiducial(id=other, range=1.0 + abs(math.sin(phase + other)), bearing=math.sin(phase - other))
            for other in (robot - 1, robot + 1)
            if 1 <= other <= 3 and (tick + other) % 5
        )
        laser = LaserScan(-math.pi / 2, math.pi / 8, 8.0, tuple(2.0 + math.cos(phase + i) for i in range(9)))
        y = 0.01 + 0.2 * math.sin(phase)
        observations.append(Observation(robot, tick, tick * TICK, y, math.sin(phase), fiducials, laser))
    return observations


def adversarial_observations(robot: int = 2) -> Iterator[Observation]:
    """Valid observations at the edges of the wire contract: nothing seen, everything at once, neighbours at zero
    range or very far, a scan all zero, all inf or of one beam, large coordinates and times."""
    near = (Fiducial(robot - 1, 0.0, 0.0), Fiducial(robot + 1, 0.0, math.pi))
    far = (Fiducial(robot - 1, 1e9, -math.pi), Fiducial(robot + 1, 1e9, 2 * math.pi))
    crowd = tuple(Fiducial(other, 0.5, 0.1 * other) for other in range(1, 40) if other != robot)
    scans = (
        None,
        LaserScan(-math.pi, math.pi / 90, 8.0, (0.0,) * 181),
        LaserScan(-math.pi, math.pi / 90, 8.0, (math.inf,) * 181),
        LaserScan(0.0, 0.0, 8.0, (0.3,)),
    )
    cases = [(0.0, 0.0, 0.0, ()), (5.0, 1e6, -math.pi, near), (50.0, -1e6, 2 * math.pi, far), (1e7, 0.0, 0.0, crowd)]
    for tick, (t, y, heading, fiducials) in enumerate(cases):
        for laser in scans:
            yield Observation(robot, tick, t, y, heading, fiducials, laser)


def checks(controller: Controller, modules: Sequence[types.ModuleType] = (), name: str = "") -> list[Check]:
    """Every rule of the contract, in order; `modules` are those whose globals must not change (no module state)."""
    params = ControllerParams(name=name or "paper")
    before = [_state(module) for module in modules]
    results = [
        _check("memory round trip", lambda: _round_trips(controller, params)),
        _check("determinism", lambda: _deterministic(controller, params)),
        _check("purity", lambda: _pure(controller, params)),
        _check("finite commands", lambda: _finite(controller, params)),
        _check("status", lambda: _statuses(controller, params)),
    ]
    changed = [f"{m.__name__}.{key}" for m, old in zip(modules, before, strict=True) for key in _changed(m, old)]
    state = f"module state changed during the checks: {', '.join(changed)}" if changed else ""
    results.insert(3, Check("no module state", state))
    return results


def _check(name: str, run: Callable[[], str]) -> Check:
    try:
        return Check(name, run())
    except Exception as error:  # a plugin may raise anything; it is reported, never propagated
        return Check(name, f"raised {type(error).__name__}: {error}")


def _run(controller: Controller, params: ControllerParams, robot: int, seed: int = 7) -> list[tuple[Any, Any]]:
    memory = controller.initial_memory(robot, seed)
    trace = []
    for obs in scripted_observations(robot):
        command, memory = controller.step(obs, memory, params)
        trace.append((command, memory))
    return trace


def _same(a: Any, b: Any) -> bool:
    return msgspec.msgpack.encode(a) == msgspec.msgpack.encode(b)


def _round_trips(controller: Controller, params: ControllerParams) -> str:
    problem = _copy_problem(controller.initial_memory(1, 7), 0)
    for tick, (_, memory) in enumerate([] if problem else _run(controller, params, 1), start=1):
        problem = problem or _copy_problem(memory, tick)
    return problem


def _copy_problem(memory: Any, tick: int) -> str:
    try:
        copy = msgspec.msgpack.decode(msgspec.msgpack.encode(memory), type=type(memory))
    except (msgspec.MsgspecError, TypeError, ValueError) as error:
        return f"msgspec cannot copy the memory ({type(memory).__name__}): {error}"
    if not _same(copy, memory) or copy != memory:
        return f"the memory after {tick} steps does not survive a msgspec copy: {memory!r} became {copy!r}"
    return ""


def _deterministic(controller: Controller, params: ControllerParams) -> str:
    first, second = _run(controller, params, 2), _run(controller, params, 2)
    for tick, (a, b) in enumerate(zip(first, second, strict=True)):
        if not _same(a, b):
            return f"two runs on the same observations differ at step {tick}: {a[0]} against {b[0]}"
    return ""


def _pure(controller: Controller, params: ControllerParams) -> str:
    """A step depends on its arguments only: robot 2's run is the same when robot 1's steps are interleaved, and
    no step changes the memory it was given."""
    alone = _run(controller, params, 2)
    memories = {robot: controller.initial_memory(robot, 7) for robot in (1, 2)}
    scripts = {robot: scripted_observations(robot) for robot in (1, 2)}
    for tick, (expected, _) in enumerate(alone):
        for robot in (1, 2):
            given = memories[robot]
            before = msgspec.msgpack.encode(given)
            command, memories[robot] = controller.step(scripts[robot][tick], given, params)
            if msgspec.msgpack.encode(given) != before:
                return f"step changed the memory it was given (robot {robot}, step {tick})"
            if robot == 2 and not _same(command, expected):
                return f"robot 2's command at step {tick} changes when robot 1 steps in between: hidden state"
    return ""


def _finite(controller: Controller, params: ControllerParams) -> str:
    for variant in (params, _holonomic(params)):
        for obs in adversarial_observations():
            memory = controller.initial_memory(obs.robot, 3)
            for _ in range(2):  # the first step of a memory, and one after it
                command, memory = controller.step(obs, memory, variant)
                problem = _bad_command(command, obs)
                if problem:
                    return f"{problem} for {_describe(obs)} (drive {variant.drive})"
    return ""


def _holonomic(params: ControllerParams) -> ControllerParams:
    return ControllerParams(**{**vars(params), "drive": "holonomic"})


def _bad_command(command: Any, obs: Observation) -> str:
    if not isinstance(command, Command):
        return f"step returned a {type(command).__name__}, not a Command"
    if not command.is_finite():
        return f"a non-finite command {command}"
    if (command.robot, command.tick) != (obs.robot, obs.tick):
        return f"a command for robot {command.robot} tick {command.tick}, not robot {obs.robot} tick {obs.tick}"
    try:
        decode(encode(command), Command)
    except ValueError as error:
        return f"a command outside the wire contract ({error})"
    return ""


def _describe(obs: Observation) -> str:
    laser = "no laser" if obs.laser is None else f"{len(obs.laser.ranges)} beams of {obs.laser.ranges[0]}"
    return f"t={obs.t:g} y={obs.y:g} heading={obs.heading:g}, {len(obs.fiducials)} fiducials, {laser}"


def _statuses(controller: Controller, params: ControllerParams) -> str:
    for tick, (_, memory) in enumerate(_run(controller, params, 2)):
        status = controller.status(memory, tick)
        if not isinstance(status, Status):
            return f"status returned a {type(status).__name__}, not a Status"
        try:
            decode(encode(status), Status)
        except ValueError as error:
            return f"a status outside the wire contract ({error})"
    return ""


def _state(module: types.ModuleType) -> dict[str, bytes]:
    """The module's data: every global that is not a module, class or function, pickled (else its repr)."""
    state = {}
    for key, value in vars(module).items():
        if key.startswith("__") or callable(value) or isinstance(value, types.ModuleType):
            continue
        try:
            state[key] = pickle.dumps(value)
        except Exception:  # an unpicklable value is compared by its repr
            state[key] = repr(value).encode()
    return state


def _changed(module: types.ModuleType, before: dict[str, bytes]) -> list[str]:
    after = _state(module)
    return sorted(key for key in before.keys() | after.keys() if before.get(key) != after.get(key))
