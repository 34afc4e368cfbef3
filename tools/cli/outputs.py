"""The one policy for every file a command writes (sim/run --record, record, analyze --plot, sweep --out/--plot,
sensitivity --out/--plot/--table, world/run --stats, acl --out, schemas --out): checked before anything starts,
an existing file is refused unless --force, a file is never written onto one of the command's inputs, and a file
that a failed write leaves behind is removed rather than left half-written."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
from collections.abc import Iterable, Iterator
from pathlib import Path

from fallin.tools.cli.errors import BadInput

PathLike = str | os.PathLike[str]


def add_force_argument(parser: argparse.ArgumentParser, what: str = "output files") -> None:
    parser.add_argument("--force", action="store_true", help=f"overwrite {what} that exist")


def _same_file(a: Path, b: Path) -> bool:
    with contextlib.suppress(OSError):
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    return a.resolve() == b.resolve()


def check_outputs(*paths: PathLike | None, force: bool, inputs: Iterable[PathLike] = ()) -> list[Path]:
    """The given output paths (None: not asked for) as Paths, or BadInput naming the first that cannot be written:
    a directory, a missing or unwritable parent directory, an existing file without `force`, one of `inputs`, or
    an output named twice."""
    sources = [Path(source) for source in inputs]
    checked: list[Path] = []
    for given in paths:
        if given is None:
            continue
        out = Path(given)
        if out.is_dir():
            raise BadInput(f"{out} is a directory")
        parent = out.parent
        if not parent.is_dir():
            raise BadInput(f"cannot write {out}: no directory {parent}")
        for source in sources:
            if _same_file(out, source):
                raise BadInput(f"refusing to write {out}: it is the input {source}")
        if any(_same_file(out, other) for other in checked):
            raise BadInput(f"{out} is named twice as an output")
        if (out.exists() or out.is_symlink()) and not force:
            raise BadInput(f"{out} exists (pass --force to overwrite it)")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise BadInput(f"cannot write {out}: directory {parent} is not writable")
        checked.append(out)
    return checked


def _identity(path: Path) -> tuple[int, int, int, int] | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


@contextlib.contextmanager
def removed_on_failure(path: PathLike) -> Iterator[Path]:
    """Yields `path`; if the block raises after creating or changing the file there, the file is removed (it
    holds a half-written output, nothing useful). A file the block did not touch is left alone."""
    out = Path(path)
    before = _identity(out)
    try:
        yield out
    except BaseException:
        if _identity(out) != before:
            with contextlib.suppress(OSError):
                out.unlink()
        raise


def write_json(path: PathLike, document: object) -> None:
    """Write `document` as indented JSON to `path`, removing the file if the write fails half way."""
    with removed_on_failure(path), open(path, "w") as out:
        json.dump(document, out, indent=1)
