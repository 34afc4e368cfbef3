"""The `fallin` command: one entry point, one module per subcommand.

Each subcommand module (tools/cli/commands/) has `add_arguments(parser)` and `run(args) -> int` (the exit status:
0 success, 1 the run did not end sorted and converged). Errors it raises become one line on stderr and exit
status 2 (bad input) or 1 (a failure) here, and nowhere else (tools/cli/errors.py).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import os
import sys

from fallin.tools.cli.errors import reported

# subcommand -> (module, one-line help): the commands a user runs, then the benchmarks (listed apart in --help).
COMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("fallin.tools.cli.commands.sim", "run a scenario: world and every controller in one process"),
    "run": ("fallin.tools.cli.commands.run", "a whole distributed run: router, world and one process per robot"),
    "scenarios": ("fallin.tools.cli.commands.scenarios", "list the built-in scenarios"),
    "record": ("fallin.tools.cli.commands.record", "record a run's zenoh traffic into an MCAP file"),
    "info": ("fallin.tools.cli.commands.info", "summarize an MCAP recording: channels, counts, rates, metadata"),
    "cat": ("fallin.tools.cli.commands.cat", "print a recording's messages as JSON lines (keys, time window)"),
    "filter": (
        "fallin.tools.cli.commands.filter",
        "write a recording's chosen keys and time window into a new MCAP file",
    ),
    "replay": ("fallin.tools.cli.commands.replay", "republish an MCAP recording with its original pacing"),
    "analyze": (
        "fallin.tools.cli.commands.analyze",
        "analyze recorded runs: sorted, convergence, paths; the paper's Fig. 4 plots",
    ),
    "view": ("fallin.tools.cli.commands.view", "serve a run live to Foxglove over its WebSocket protocol"),
    "sweep": (
        "fallin.tools.cli.commands.sweep",
        "run a scenario over many seeds and settings, in worker processes or on Dask",
    ),
    "sensitivity": (
        "fallin.tools.cli.commands.sensitivity",
        "each controller's success and time against each field error's magnitude, in worker processes",
    ),
    "router": ("fallin.tools.cli.commands.router", "run the zenoh router every fallin process connects to"),
    "world": ("fallin.tools.cli.commands.world", "run the world of a distributed run (robots join over zenoh)"),
    "robot": ("fallin.tools.cli.commands.robot", "run one robot of a distributed run"),
    "acl": (
        "fallin.tools.cli.commands.acl",
        "generate zenoh access-control, user/password (and TLS) configs for a swarm",
    ),
    "conformance": (
        "fallin.tools.cli.commands.conformance",
        "check a robot process, in any language, against the wire contract",
    ),
    "controller-check": (
        "fallin.tools.cli.commands.controller_check",
        "check a controller (built in, a plugin, module:NAME) against the controller contract",
    ),
    "new-controller": (
        "fallin.tools.cli.commands.new_controller",
        "write a controller package of your own: one controller, its test and its entry point",
    ),
    "schemas": ("fallin.tools.cli.commands.schemas", "write the JSON Schema of every wire message into a directory"),
    "sorter": ("fallin.tools.cli.commands.sorter", "integrate the Toda / double-bracket sorter (Eq. 3-4, Fig. 2)"),
}
BENCHMARKS: dict[str, tuple[str, str]] = {
    "bench": (
        "fallin.tools.cli.commands.bench",
        "every benchmark in one table, each figure beside its baseline (--quick: CI)",
    ),
    "bench-pingpong": ("fallin.tools.bench.pingpong", "zenoh round-trip benchmark: router + ping + pong processes"),
    "bench-record": (
        "fallin.tools.bench.record",
        "recorder throughput benchmark: router + recorder + publisher processes",
    ),
}
SUBCOMMANDS: dict[str, tuple[str, str]] = {**COMMANDS, **BENCHMARKS}


def version() -> str:
    """The installed fallin's version, or the checkout's when it is run without being installed."""
    try:
        return importlib.metadata.version("fallin")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed)"


def build_parser(chosen: str | None = None) -> argparse.ArgumentParser:
    """The parser; only the `chosen` subcommand's module is imported, so each command loads what it needs."""
    width = max(map(len, BENCHMARKS)) + 2
    parser = argparse.ArgumentParser(
        prog="fallin",
        description="Robots that sort themselves by rank with the Brockett double-bracket flow.",
        epilog="benchmarks:\n" + "\n".join(f"  {name:<{width}}{text}" for name, (_, text) in BENCHMARKS.items()),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"fallin {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        listed = {"help": help_text} if name in COMMANDS else {}  # a parser added without help is not listed
        if name != chosen:
            sub.add_parser(name, **listed)
            continue
        module = importlib.import_module(module_name)
        command = sub.add_parser(
            name,
            **listed,
            description=(module.__doc__ or help_text).strip(),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(command)
        command.set_defaults(handler=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand; the one place where an error becomes a line on stderr and exit status 2 or 1."""
    argv = sys.argv[1:] if argv is None else argv
    chosen = next((arg for arg in argv if not arg.startswith("-")), None)
    args = build_parser(chosen).parse_args(argv)
    try:
        return reported(f"fallin {args.command}", lambda: int(args.handler(args)))
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader went away (`fallin ... | head`): stop quietly, as the Python docs advise.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
