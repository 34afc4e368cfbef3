"""Which messages of a run a tool keeps: key expressions (`--keys`, `--exclude`) and a time window (`--start`,
`--end`), shared by `fallin record`, `fallin cat` and `fallin filter`.

A key expression is zenoh's (`*` one chunk, `**` any number). One that starts with `fallin/` is taken as it is;
any other is relative to the run, so `robot/*/cmd` means `fallin/RUN/robot/*/cmd` and `**/status` every status
channel. A key is kept when it matches some `--keys` expression (or none is given) and no `--exclude` one.

Times are seconds from the recording's first message (as `fallin analyze` and `fallin info` count them), so
`--start 10 --end 20` keeps the messages logged in [first + 10 s, first + 20 s].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import zenoh

from fallin.agents import wire


class SelectionError(ValueError):
    """A key expression or a time window that cannot be used; the message is one line naming it."""


def _absolute(run: str, expr: str) -> str:
    return expr if expr == wire.ROOT or expr.startswith(wire.ROOT + "/") else f"{wire.ROOT}/{run}/{expr}"


def _compile(run: str, exprs: Sequence[str], flag: str) -> tuple[zenoh.KeyExpr, ...]:
    out = []
    for expr in exprs:
        text = _absolute(run, expr.strip().strip("/"))
        try:
            out.append(zenoh.KeyExpr(text))
        except zenoh.ZError:
            raise SelectionError(f"{flag} {expr!r} is not a valid zenoh key expression ({text!r})") from None
    return tuple(out)


@dataclass(frozen=True)
class KeySelection:
    """The keys a tool keeps, for one run."""

    keys: tuple[zenoh.KeyExpr, ...] = ()
    exclude: tuple[zenoh.KeyExpr, ...] = ()

    @classmethod
    def parse(cls, run: str, keys: Sequence[str] = (), exclude: Sequence[str] = ()) -> KeySelection:
        """From the command line's expressions; SelectionError for one that is no key expression."""
        return cls(_compile(run, keys, "--keys"), _compile(run, exclude, "--exclude"))

    @property
    def everything(self) -> bool:
        return not self.keys and not self.exclude

    def __call__(self, key: str) -> bool:
        if self.everything:
            return True
        try:
            concrete = zenoh.KeyExpr(key)
        except zenoh.ZError:
            return False
        if self.keys and not any(expr.includes(concrete) for expr in self.keys):
            return False
        return not any(expr.includes(concrete) for expr in self.exclude)


@dataclass(frozen=True)
class TimeWindow:
    """[start, end] in seconds from the first message of a recording; None: open on that side."""

    start: float | None = None
    end: float | None = None

    def __post_init__(self) -> None:
        for name, value in (("--start", self.start), ("--end", self.end)):
            if value is not None and (not math.isfinite(value) or value < 0):
                raise SelectionError(f"{name} must be a number of seconds >= 0, got {value}")
        if self.start is not None and self.end is not None and self.end < self.start:
            raise SelectionError(f"--end {self.end:g} is before --start {self.start:g}")

    def bounds(self, first: int | None) -> tuple[int, int]:
        """The window as log times (ns), given the recording's first log time."""
        origin = first or 0
        low = origin + round(self.start * 1e9) if self.start is not None else -1
        high = origin + round(self.end * 1e9) if self.end is not None else 2**64
        return low, high
