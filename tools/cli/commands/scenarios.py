"""List the built-in scenarios: name, robots, start positions by rank, and what each reconstructs."""

from __future__ import annotations

import argparse

from fallin.world import scenario as scenarios


def add_arguments(parser: argparse.ArgumentParser) -> None:
    del parser


def run(args: argparse.Namespace) -> int:
    for name in scenarios.builtin_names():
        loaded = scenarios.load(name)
        xs = ", ".join(f"{spec.x:g}" for spec in loaded.robots)
        print(f"{name:10s} {loaded.n:3d} robots  x by rank = ({xs})  {loaded.description}")
    return 0
