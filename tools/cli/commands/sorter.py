"""Integrate the Brockett sorter (the Toda lattice, Eq. 3-4) from diagonal b and off-diagonal a, and print
the final diagonal, which the flow sorts into descending order. The paper's Fig. 2 is
`fallin sorter 3,1,6,2 --offdiag 0.001 --dt 0.005 --steps 3500 --integrator euler`; it ends at
b = (6.088, 2.976, 1.999, 0.937). Integrator "euler" is the paper's forward Euler; "qr" is the exact,
spectrum-preserving solution, whose diagonal converges to the eigenvalues of H(0). A list that starts with a
minus sign goes last, after "--" (`fallin sorter --json -- -1,2,0.5`), or, for --offdiag, after "="
(`--offdiag=-0.001,0.002`).
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from fallin.tools.cli.errors import BadInput, Failed
from fallin.tools.experiments import sorter


class _BadInput(BadInput, ValueError):
    pass


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the sorter's arguments to `parser`."""
    parser.add_argument("b", metavar="B", help="comma-separated values to sort, e.g. 3,1,6,2")
    parser.add_argument(
        "--offdiag",
        default="0.001",
        metavar="A",
        help="off-diagonal a: one value for all n-1 entries, or a comma list of n-1 (or n, the last ignored, "
        "as in Fig. 2) values (default 0.001)",
    )
    parser.add_argument("--dt", default="0.005", help="step size, > 0 (default 0.005)")
    parser.add_argument("--steps", default="3500", help="number of steps, >= 0 (default 3500)")
    parser.add_argument(
        "--integrator",
        choices=sorter.INTEGRATORS,
        default="euler",
        help="euler: the paper's forward Euler; qr: exact and spectrum-preserving (default euler)",
    )
    parser.add_argument("--json", action="store_true", help='print {"b": [...], "a": [...]} and nothing else')


def _numbers(text: object, name: str) -> list[float]:
    text = str(text)
    items = [item.strip() for item in text.split(",")]
    if items == [""]:
        raise _BadInput(f"{name} is empty: give comma-separated numbers")
    values = []
    for item in items:
        if not item:
            raise _BadInput(f"{name} has an empty entry in {text!r}")
        try:
            value = float(item)
        except ValueError:
            raise _BadInput(f"{name}: {item!r} is not a number") from None
        if not math.isfinite(value):
            raise _BadInput(f"{name}: {item!r} is not finite")
        values.append(value)
    return values


def _dt(text: object) -> float:
    try:
        value = float(str(text).strip())
    except ValueError:
        raise _BadInput(f"--dt: {text!r} is not a number") from None
    if not math.isfinite(value) or value <= 0.0:
        raise _BadInput(f"--dt must be finite and > 0, got {text!r}")
    return value


def _steps(text: object) -> int:
    try:
        value = int(str(text).strip())
    except ValueError:
        raise _BadInput(f"--steps: {text!r} is not an integer") from None
    if value < 0:
        raise _BadInput(f"--steps must be >= 0, got {text!r}")
    return value


def run(args: argparse.Namespace) -> int:
    """Run the subcommand: 0 on success, 1 if the integration diverged, 2 on bad input."""
    try:
        b0 = _numbers(args.b, "B")
        offdiag = _numbers(args.offdiag, "--offdiag")
        n = len(b0)
        if len(offdiag) not in (1, n - 1, n):
            raise _BadInput(f"--offdiag needs 1 value or n-1 = {n - 1} (or n = {n}) values, got {len(offdiag)}")
        a0: float | list[float] = offdiag[0] if len(offdiag) == 1 else offdiag
        dt = _dt(args.dt)
        steps = _steps(args.steps)
        b, a = sorter.integrate(b0, a0, dt=dt, steps=steps, integrator=args.integrator)
    except ValueError as exc:  # _BadInput, and the sorter's own checks (lengths, integrator)
        raise BadInput(str(exc)) from None
    if not (np.all(np.isfinite(b)) and np.all(np.isfinite(a))):
        raise Failed(f"the {args.integrator} integration diverged (non-finite values); try a smaller --dt")
    if args.json:
        print(json.dumps({"b": b.tolist(), "a": a.tolist()}))
        return 0
    print(f"{args.integrator}, n = {n}, dt = {dt:g}, {steps} steps (t = {dt * steps:g})")
    print("k      " + " ".join(f"{k:>10d}" for k in range(1, n + 1)))
    print("b(0)   " + " ".join(f"{v:10.3f}" for v in b0))
    print("b(end) " + " ".join(f"{v:10.3f}" for v in b))
    if args.integrator == "qr":
        eig = np.linalg.eigvalsh(sorter.tridiagonal(b0, a0))[::-1]
        print("eig H0 " + " ".join(f"{v:10.3f}" for v in eig))
        print(f"largest |b_k - eig_k|: {float(np.max(np.abs(b - eig))):.3g}")
    if n > 1:
        print(f"largest |a_k| at the end: {float(np.max(np.abs(a))):.3g}")
    return 0
