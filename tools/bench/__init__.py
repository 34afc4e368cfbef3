"""The benchmarks, each run as `python -m fallin.tools.bench.<name>` (docs/commands.md lists them), and what
they share."""

from __future__ import annotations

import argparse


def parser(name: str, doc: str | None) -> argparse.ArgumentParser:
    """The argument parser of `python -m fallin.tools.bench.<name>`, with the module's docstring `doc` as its help."""
    return argparse.ArgumentParser(
        prog=f"python -m fallin.tools.bench.{name}",
        description=(doc or "").strip(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
