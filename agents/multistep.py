"""Adams-Bashforth multistep weights, shared by the sorter (agents/sorter.py) and the controller's flow step
(agents/controller.py). Plain Python: a robot process loads no numpy."""

from __future__ import annotations

ADAMS_BASHFORTH: dict[int, tuple[float, ...]] = {
    1: (1.0,),
    2: (1.5, -0.5),
    3: (23 / 12, -16 / 12, 5 / 12),
    4: (55 / 24, -59 / 24, 37 / 24, -9 / 24),
}


def adams_bashforth(rates: tuple, order: int):
    """The Adams-Bashforth combination of `rates` (newest first) at `order`, or at len(rates) while fewer are
    known (the start-up: Euler, then AB2, ...). Works on floats and on arrays alike."""
    weights = ADAMS_BASHFORTH[min(order, len(rates))]
    total = weights[0] * rates[0]
    for weight, rate in zip(weights[1:], rates[1:], strict=False):
        total = total + weight * rate
    return total
