"""Every benchmark of fallin in one table, each figure beside a baseline measured in the same run (see
tools/bench/suite.py): the in-process world at n = 10, 100, 1000, the sensors, the codec, lockstep across
processes and its round trip, the recorder, a robot process's memory and the world server at n = 1000.
--quick runs a few ticks of each (CI's smoke test); --json prints the report as JSON."""

from __future__ import annotations

import argparse

from fallin.tools.bench import suite


def add_arguments(parser: argparse.ArgumentParser) -> None:
    suite.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    return suite.run(args)
