"""The `fallin` command: one entry point, one module per subcommand.

Each subcommand module has `add_arguments(parser)` and `run(args) -> int` (the exit status: 0 success,
1 the run did not end sorted and converged, 2 bad input).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "sorter": ("tools.sorter_cmd", "integrate the Toda / double-bracket sorter (Eq. 3-4, Fig. 2)"),
    "sim": ("tools.sim", "run a scenario: world and every controller in one process"),
    "scenarios": ("tools.scenarios_cmd", "list the built-in scenarios"),
    "router": ("tools.router", "run the zenoh router every fallin process connects to"),
    "world": ("tools.world_cmd", "run the world of a distributed run (robots join over zenoh)"),
    "robot": ("tools.robot_cmd", "run one robot of a distributed run"),
    "run": ("tools.run", "a whole distributed run: router, world and one process per robot"),
    "bench-pingpong": ("tools.bench_pingpong", "zenoh round-trip benchmark: router + ping + pong processes"),
    "record": ("tools.record_cmd", "record a run's zenoh traffic into an MCAP file"),
    "info": ("tools.info_cmd", "summarize an MCAP recording: channels, counts, rates, metadata"),
    "replay": ("tools.replay_cmd", "republish an MCAP recording with its original pacing"),
    "analyze": ("tools.analyze_cmd", "analyze recorded runs: sorted, convergence, paths; the paper's Fig. 4 plots"),
    "bench-record": ("tools.bench_record", "recorder throughput benchmark: router + recorder + publisher processes"),
    "view": ("tools.view_cmd", "serve a run live to Foxglove over its WebSocket protocol"),
    "acl": ("tools.acl", "generate zenoh access-control, user/password (and TLS) configs for a swarm"),
    "conformance": ("tools.conformance_cmd", "check a robot process, in any language, against the wire contract"),
    "schemas": ("tools.schemas_cmd", "write the JSON Schema of every wire message into a directory"),
}


def build_parser(chosen: str | None = None) -> argparse.ArgumentParser:
    """The parser; only the `chosen` subcommand's module is imported, so each command loads what it needs."""
    parser = argparse.ArgumentParser(
        prog="fallin", description="Robots that sort themselves by rank with the Brockett double-bracket flow."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        if name != chosen:
            sub.add_parser(name, help=help_text)
            continue
        module = importlib.import_module(module_name)
        command = sub.add_parser(
            name,
            help=help_text,
            description=(module.__doc__ or help_text).strip(),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(command)
        command.set_defaults(handler=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    chosen = next((arg for arg in argv if not arg.startswith("-")), None)
    args = build_parser(chosen).parse_args(argv)
    try:
        return int(args.handler(args))
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader went away (`fallin ... | head`): stop quietly, as the Python docs advise.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
