"""Check a controller against the controller contract, as PettingZoo's api_test checks an environment:

    fallin controller-check NAME        (paper, an installed plugin's name, or module:NAME)

One line per rule goes to stdout, PASS or FAIL and why (a JSON list with --json): the memory survives a msgspec
copy, two runs on the same observations are equal, a step depends on its arguments only (purity), the module's
globals do not change (no module state), every command on adversarial observations is finite and within the wire
contract, and every status is a valid Status. A plugin must pass them all to be loaded by `fallin sim`, `run`,
`world`, `robot` and `sweep`.

Exit status: 0 when every rule passes, 1 when one fails, 2 when NAME does not load or is not a controller.
"""

from __future__ import annotations

import argparse
import json

from fallin.agents.controllers import plugins, registry
from fallin.agents.controllers.contract import checks, controller_of, owners
from fallin.tools.cli.errors import BadInput


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", metavar="NAME", help="a controller: built in, an installed plugin, or module:NAME")
    parser.add_argument("--json", action="store_true", help="print the results as one JSON list")


def run(args: argparse.Namespace) -> int:
    name = args.name
    try:
        if name in registry.CONTROLLERS:
            found, modules = registry.CONTROLLERS[name], []
        else:
            source, modules = plugins.resolve(name, tuple(registry.CONTROLLERS))
            try:
                found = controller_of(source)
            except ValueError as error:
                raise ValueError(f"controller {name!r} is not a controller: {error}") from None
    except ValueError as error:
        raise BadInput(str(error)) from None
    results = checks(found, owners(found, *modules), name)
    if args.json:
        print(json.dumps([{"rule": r.name, "passed": r.passed, "problem": r.problem} for r in results]))
    else:
        for result in results:
            print(f"PASS {result.name}" if result.passed else f"FAIL {result.name}: {result.problem}")
    return 0 if all(result.passed for result in results) else 1
