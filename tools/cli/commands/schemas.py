"""Write the JSON Schema (draft 2020-12) of every wire message into a directory, one file per message type:

    fallin schemas --out docs/schemas

gives docs/schemas/obs.schema.json, cmd.schema.json, ... (the schemas of `fallin.agents.wire.SCHEMAS`, the same ones a
recording stores beside its channels), so that a robot written in another language can generate its types from
them. The repository holds the files this command writes (docs/schemas/); tests/test_schemas_cmd.py keeps them
equal to the code's.

An existing file is refused unless --force, and nothing is written then. Exit status 0, or 2 for an unusable
--out (its parent missing, a file, a file in the way) with one line saying why.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fallin.agents.wire import SCHEMAS
from fallin.tools.cli.errors import BadInput
from fallin.tools.cli.outputs import add_force_argument, check_outputs, removed_on_failure

SUFFIX = ".schema.json"


def rendered() -> dict[str, str]:
    """File name -> text, for every message type: the schema as indented JSON and a final newline."""
    return {f"{name}{SUFFIX}": json.dumps(schema, indent=2) + "\n" for name, schema in SCHEMAS.items()}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR", help="the directory (made if missing)")
    add_force_argument(parser, "schema files")


def _check(out: Path, files: dict[str, str], force: bool) -> None:
    """BadInput saying why the files cannot be written into `out`, checked before anything is made."""
    if out.exists() and not out.is_dir():
        raise BadInput(f"--out {out} is not a directory")
    if not out.exists() and not out.parent.is_dir():
        raise BadInput(f"--out {out}: its parent directory {out.parent} does not exist")
    if out.is_dir():
        check_outputs(*(out / name for name in files), force=force)


def run(args: argparse.Namespace) -> int:
    out, files = Path(args.out), rendered()
    _check(out, files, args.force)
    try:
        out.mkdir(exist_ok=True)
        for name, text in files.items():
            with removed_on_failure(out / name) as target:
                target.write_text(text, encoding="utf-8")
    except OSError as error:
        raise BadInput(f"cannot write into {out}: {error.strerror or error}") from None
    print(f"wrote {len(files)} schemas into {out}: {', '.join(files)}")
    return 0
