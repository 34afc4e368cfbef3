"""Write a controller package of your own, ready to edit, test and install:

    fallin new-controller DIR [--name PACKAGE]

DIR gets pyproject.toml (with the `fallin.controllers` entry point), PACKAGE/controller.py (a controller that
sorts paper-a in the ideal profile), tests/test_controller.py and a README of the next commands. PACKAGE defaults
to DIR's name. DIR must not exist, or be empty.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from fallin.tools.cli.errors import BadInput, Failed
from fallin.tools.plugins import template


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("directory", metavar="DIR", help="where to write the package (new, or empty)")
    parser.add_argument("--name", help="the Python package's name (default: DIR's name)")


def run(args: argparse.Namespace) -> int:
    directory = Path(args.directory)
    try:
        package = template.package_name(args.name or directory.resolve().name)
    except ValueError as error:
        raise BadInput(str(error)) from None
    try:
        written = template.write(directory, package)
    except FileExistsError as error:
        raise BadInput(str(error)) from None
    except OSError as error:
        raise Failed(f"cannot write {error.filename}: {error.strerror}") from None
    for path in written:
        print(f"wrote {path}")
    print(f"next: cd {directory} && fallin controller-check {package}.controller: && python -m pytest")
    return 0
