"""The Brockett sorter: the symmetric tridiagonal Toda lattice / double-bracket flow (Eq. 1-4 of the paper).

The sorter
----------
H is the symmetric tridiagonal matrix with diagonal b_1..b_n and off-diagonal a_1..a_{n-1} (Eq. 2). The
double-bracket flow dH/dt = [H, [H, N]] with N = diag(1, ..., n) is, for such an H, the Toda lattice in
Flaschka form (Eq. 3-4):

    da_k/dt = a_k (b_{k+1} - b_k),          k = 1..n-1
    db_k/dt = 2 (a_k^2 - a_{k-1}^2),        k = 1..n,   a_0 = a_n = 0.

Written as a Lax pair this is dL/dt = [B, L] with L = H and B = L_+ - L_- (strictly upper minus strictly lower
part of L). The flow is isospectral and, when every a_k != 0, drives H to a diagonal matrix whose diagonal is
the spectrum of H(0) in DESCENDING order: b_1 ends largest. Small a_k keep the eigenvalues close to the
initial b, so the diagonal ends close to the initial b sorted.

Two integrators:

* ``"euler"``: the paper's forward Euler, b(t+1) = b + dt db/dt, a(t+1) = a + dt da/dt. It does not preserve
  the spectrum exactly; Fig. 2 (b0 = (3, 1, 6, 2), a0 = 0.001, dt = 0.005, 3500 steps) ends at
  (6.088, 2.976, 1.999, 0.937) while the eigenvalues of H(0) are (6.000, 3.000, 2.000, 1.000).
* ``"qr"``: the exact solution of the Toda lattice (Symes): L(t) = Q(t)^T L(0) Q(t) where exp(t L(0)) = Q(t) R(t)
  with R having a positive diagonal. Each step factors exp(dt L) (built from eigh of L, eigenvalues shifted by
  their maximum, which scales exp by a positive number and leaves Q unchanged) and sets L <- Q^T L Q. It is
  spectrum-preserving up to rounding for any dt. A step whose dt (lambda_max - lambda_min) exceeds
  ``_QR_MAX_SPREAD`` is split into equal sub-steps (the exact flow composes, so only rounding changes): with a
  much larger exponent exp(dt L) is too ill-conditioned for its Q to be resolved and Q^T L Q loses its
  tridiagonal shape.

* ``"ab2"``, ``"ab3"``, ``"ab4"``: Adams-Bashforth of order 2-4, the schemes the ideal profile's robots can run
  (each sends the combination of its last K desired velocities, e.g. 1.5 v_k - 0.5 v_(k-1), over a
  zero-order-hold tick), so a world run can be checked against them exactly. Each starts with the lower orders
  while it has fewer than K past rates (Euler, then AB2, ...): the flow starts slowly from a small
  off-diagonal, so the start-up costs nothing measurable. The spectrum drifts by O(dt^K): 32 robots at
  dt = 0.005 end 13 cm off their set with AB2, 1 cm with AB4. AB3 is no better than AB2 on this flow
  (measured): its error constant on the flow's oscillating modes is as large.

Every integrator takes a gain schedule (`gain_min`, `gain_rate`: `fallin.agents.controllers.multistep.flow_gain`), the
one the ideal robots multiply their flow velocities by. A gain common to all of H's entries only retimes the flow; it
keeps a fixed-step scheme off the stiff first phase of a wide spectrum (docs/controllers.md).

Robots
------
Robots are ranked 1..n and the goal is x_1 < x_2 < ... < x_n (rank 1 leftmost). Because the sorter puts the
largest value in b_1, rank r is mapped to sorter index k = n + 1 - r (the index is reversed):

    x_r  <->  b_{n+1-r}                      r = 1..n
    y'_r <->  a_{n+1-r}                      r = 2..n,   y' = y - y0 + epsilon

The rank-1 robot corresponds to b_n, which has no a of its own: its y' is 0 and it stays on the line (Eq. 9).
In rank terms the controller (Eq. 5-9, with the square that Eq. 5 is missing restored) of robot r is

    dx_r/dt  = 2 (y'_r^2 - y'_{r+1}^2)       (y'_{n+1} := 0, y'_1 := 0)
    dy'_r/dt = y'_r (x_{r-1} - x_r)          r >= 2

so robot r needs its own y', the y' of the robot ranked after it and the horizontal distance to the robot ranked
before it. The flow ends with x sorted ascending by rank, at positions close to the initial set of x when y'(0)
is small.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from fallin.agents.controllers.multistep import ADAMS_BASHFORTH, adams_bashforth, flow_gain  # noqa: F401 - also the sorter's API

INTEGRATORS = ("euler", "qr", "ab2", "ab3", "ab4")

# Adams-Bashforth weights by order, newest rate first: x += dt * sum(w_i f_(k-i)).
# Largest dt * (lambda_max - lambda_min) done as one QR factorisation; larger steps are split. At 12 the
# discarded fill-in of Q^T L Q is still ~1e-15, at 36 ~1e-12, at 120 the result is garbage; 4 leaves margin.
_QR_MAX_SPREAD = 4.0

# A step of the flow by dt at a gain (the flow's rates times the gain, see
# `fallin.agents.controllers.multistep.flow_gain`).
Step = Callable[[np.ndarray, np.ndarray, float, float], tuple[np.ndarray, np.ndarray]]


# ----------------------------------------------------------------------------------------------- validation


def _as_vector(values: ArrayLike, name: str) -> np.ndarray:
    try:
        array = np.array(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a sequence of real numbers, got {values!r}") from exc
    if array.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array.tolist()}")
    return array


def _as_b(b0: ArrayLike) -> np.ndarray:
    b = _as_vector(b0, "b0")
    if b.size < 1:
        raise ValueError("b0 must hold at least one value")
    return b


def _as_a(a0: ArrayLike, n: int) -> np.ndarray:
    """a0 as n-1 off-diagonal values: a scalar is broadcast; length n-1 is taken as is; length n drops the last.

    Length n is accepted because the paper's Fig. 2 lists a(0) = (.001, .001, .001, .001) for n = 4: the n-th
    value has no place in H (Eq. 2 has n-1 off-diagonal entries, and Eq. 4 needs a_n = 0), so it is ignored.
    """
    if np.ndim(a0) == 0:
        try:
            value = float(a0)  # type: ignore[arg-type]
        except (TypeError, ValueError) as exc:
            raise ValueError(f"a0 must be a real number or a sequence of them, got {a0!r}") from exc
        if not math.isfinite(value):
            raise ValueError(f"a0 must be finite, got {value}")
        return np.full(n - 1, value)
    a = _as_vector(a0, "a0")
    if a.size == n:
        return a[: n - 1].copy()
    if a.size != n - 1:
        raise ValueError(f"a0 must be a scalar or hold n-1 = {n - 1} (or n = {n}) values, got {a.size}")
    return a


def _check_pair(b: ArrayLike, a: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    b_arr = _as_b(b)
    a_arr = _as_vector(a, "a")
    if a_arr.size != b_arr.size - 1:
        raise ValueError(f"a must hold len(b) - 1 = {b_arr.size - 1} values, got {a_arr.size}")
    return b_arr, a_arr


def _check_run(dt: float, steps: int, integrator: str) -> tuple[float, int, Step]:
    try:
        dt_value = float(dt)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"dt must be a real number, got {dt!r}") from exc
    if not math.isfinite(dt_value) or dt_value <= 0.0:
        raise ValueError(f"dt must be finite and > 0, got {dt!r}")
    steps_value = _check_count(steps, "steps", 0)
    if integrator == "euler":
        return dt_value, steps_value, _euler_step
    if integrator == "qr":
        return dt_value, steps_value, _qr_step
    if integrator in ("ab2", "ab3", "ab4"):
        return dt_value, steps_value, _adams_bashforth_stepper(int(integrator[2:]))
    raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}; got {integrator!r}")


def _check_every(every: int) -> int:
    return _check_count(every, "every", 1)


def _gains(gain_min: float, gain_rate: float, dt: float) -> Callable[[int], float]:
    """The gain at each step index, after checking the schedule (as ControllerParams checks it)."""
    for name, value in (("gain_min", gain_min), ("gain_rate", gain_rate)):
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ValueError(f"{name} must be a finite number, got {value!r}")
    if not 0.0 < gain_min <= 1.0:
        raise ValueError(f"gain_min must be in (0, 1], got {gain_min!r}")
    if gain_rate < 0.0:
        raise ValueError(f"gain_rate must be >= 0, got {gain_rate!r}")
    if gain_min == 1.0:
        return lambda _: 1.0
    return lambda i: flow_gain(i * dt, gain_min, gain_rate)


def _check_count(value: int, name: str, minimum: int) -> int:
    message = f"{name} must be an integer >= {minimum}, got {value!r}"
    if isinstance(value, bool):
        raise ValueError(message)
    try:
        count = operator.index(value)
    except TypeError as exc:
        raise ValueError(message) from exc
    if count < minimum:
        raise ValueError(message)
    return count


# ------------------------------------------------------------------------------------------------ the flow


def tridiagonal(b: ArrayLike, a: ArrayLike) -> np.ndarray:
    """The symmetric tridiagonal matrix H with diagonal b and off-diagonal a (Eq. 2); a as a0 of `integrate`."""
    b_arr = _as_b(b)
    a_arr = _as_a(a, b_arr.size)
    return np.diag(b_arr) + np.diag(a_arr, 1) + np.diag(a_arr, -1)


def toda_rates(b: ArrayLike, a: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(db/dt, da/dt) of Eq. 3-4 at diagonal b (n values) and off-diagonal a (n-1 values)."""
    b_arr, a_arr = _check_pair(b, a)
    return _rates(b_arr, a_arr)


def _rates(b: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a2 = a * a
    zero = np.zeros(1)
    db = 2.0 * (np.concatenate((a2, zero)) - np.concatenate((zero, a2)))
    da = a * (b[1:] - b[:-1])
    return db, da


def _euler_step(b: np.ndarray, a: np.ndarray, dt: float, gain: float) -> tuple[np.ndarray, np.ndarray]:
    db, da = _rates(b, a)
    return b + dt * gain * db, a + dt * gain * da


def _adams_bashforth_stepper(order: int) -> Step:
    """Adams-Bashforth of `order` with its start-up (see `adams_bashforth`): the scheme the ideal profile's
    robots run (controller integration "abK"), so the two can be compared exactly."""
    history: list[tuple[np.ndarray, np.ndarray]] = []

    def step(b: np.ndarray, a: np.ndarray, dt: float, gain: float) -> tuple[np.ndarray, np.ndarray]:
        db, da = _rates(b, a)
        history.insert(0, (gain * db, gain * da))
        del history[order:]
        db = adams_bashforth(tuple(rate[0] for rate in history), order)
        da = adams_bashforth(tuple(rate[1] for rate in history), order)
        return b + dt * db, a + dt * da

    return step


def _qr_step(b: np.ndarray, a: np.ndarray, dt: float, gain: float) -> tuple[np.ndarray, np.ndarray]:
    """The exact flow over dt at `gain`, which is the exact flow over gain * dt."""
    if b.size == 1:
        return b.copy(), a.copy()
    dt = gain * dt
    # Gershgorin bound on lambda_max - lambda_min: cheap, and never below the true spread.
    radius = np.concatenate((np.abs(a), np.zeros(1))) + np.concatenate((np.zeros(1), np.abs(a)))
    spread = float(np.max(b + radius) - np.min(b - radius))
    pieces = max(1, math.ceil(dt * spread / _QR_MAX_SPREAD))
    h = dt / pieces
    for _ in range(pieces):
        b, a = _qr_substep(b, a, h)
    return b, a


def _qr_substep(b: np.ndarray, a: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact Toda flow for time h: exp(h L) = Q R (diag R > 0), L <- Q^T L Q = R L R^-1.

    The diagonal comes from Q^T L Q; the off-diagonal from R L R^-1, whose (k+1, k) entry is exactly
    a_k r_{k+1} / r_k. That product keeps a tiny a_k to full relative precision, where reading it off
    Q^T L Q would round it to zero and decouple the matrix for good (a sort that never finishes)."""
    lmat = np.diag(b) + np.diag(a, 1) + np.diag(a, -1)
    lam, vec = np.linalg.eigh(lmat)
    expo = (vec * np.exp(h * (lam - lam[-1]))) @ vec.T
    q, r = np.linalg.qr(expo)
    signs = np.where(np.diag(r) < 0.0, -1.0, 1.0)
    q = q * signs
    r_diag = np.diag(r) * signs
    m = q.T @ lmat @ q
    return np.diag(m).copy(), a * (r_diag[1:] / r_diag[:-1])


def integrate(
    b0: ArrayLike,
    a0: ArrayLike,
    *,
    dt: float,
    steps: int,
    integrator: str = "euler",
    gain_min: float = 1.0,
    gain_rate: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Run the sorter for `steps` steps of size `dt` and return the final (b, a).

    b0: the n >= 1 values to sort. a0: the off-diagonal, a scalar (broadcast to n-1 entries) or n-1 values, or
    n values of which the last is ignored (the paper's Fig. 2 lists n of them; H has only n-1). integrator:
    "euler" (the paper's forward Euler), "qr" (exact, spectrum-preserving) or "ab2"/"ab3"/"ab4" (Adams-Bashforth
    of that order). gain_min, gain_rate: the flow runs at gain min(1, gain_min + gain_rate t), t = step * dt
    (the controller's flow_gain_min and flow_gain_rate). A diverging Euler run (dt too large) returns non-finite
    values rather than raising.
    """
    _, steps_value, _ = _check_run(dt, steps, integrator)
    _, b_hist, a_hist = trajectory(
        b0,
        a0,
        dt=dt,
        steps=steps_value,
        integrator=integrator,
        every=max(steps_value, 1),
        gain_min=gain_min,
        gain_rate=gain_rate,
    )
    return b_hist[-1].copy(), a_hist[-1].copy()


def trajectory(
    b0: ArrayLike,
    a0: ArrayLike,
    *,
    dt: float,
    steps: int,
    integrator: str = "euler",
    every: int = 1,
    gain_min: float = 1.0,
    gain_rate: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the sorter and return (times, b history, a history) for plotting.

    Row 0 is the initial state at time 0; then every `every`-th step; the final step is always included.
    b history has shape (rows, n), a history (rows, n-1). Arguments as for `integrate`.
    """
    b = _as_b(b0)
    a = _as_a(a0, b.size)
    dt_value, steps_value, step = _check_run(dt, steps, integrator)
    every_value = _check_every(every)
    gains = _gains(gain_min, gain_rate, dt_value)
    recorded = list(range(0, steps_value + 1, every_value))
    if recorded[-1] != steps_value:
        recorded.append(steps_value)
    b_hist = np.empty((len(recorded), b.size))
    a_hist = np.empty((len(recorded), a.size))
    b_hist[0], a_hist[0] = b, a
    row = 1
    with np.errstate(over="ignore", invalid="ignore"):
        for i in range(1, steps_value + 1):
            b, a = step(b, a, dt_value, gains(i - 1))
            if row < len(recorded) and recorded[row] == i:
                b_hist[row], a_hist[row] = b, a
                row += 1
    times = np.asarray(recorded, dtype=float) * dt_value
    return times, b_hist, a_hist


# ---------------------------------------------------------------------------------------------- the robots


def robots_to_sorter(x_by_rank: ArrayLike, yp_by_rank: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Robot state by rank (x_r, y'_r for r = 1..n) to the sorter's (b, a): b_k = x_{n+1-k}, a_k = y'_{n+1-k}.

    yp_by_rank is a scalar (the same y' for ranks 2..n) or n values; the rank-1 entry is ignored, because that
    robot corresponds to b_n, which has no a of its own (it stays on the line, Eq. 9).
    """
    x = _as_vector(x_by_rank, "x_by_rank")
    if x.size < 1:
        raise ValueError("x_by_rank must hold at least one value")
    n = x.size
    if np.ndim(yp_by_rank) == 0:
        a = _as_a(yp_by_rank, n)
    else:
        yp = _as_vector(yp_by_rank, "yp_by_rank")
        if yp.size != n:
            raise ValueError(f"yp_by_rank must be a scalar or hold n = {n} values (one per rank), got {yp.size}")
        a = yp[1:][::-1].copy()
    return x[::-1].copy(), a


def sorter_to_robots(b: ArrayLike, a: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The sorter's (b, a) to robot state by rank: x_r = b_{n+1-r}, y'_r = a_{n+1-r} for r >= 2, y'_1 = 0."""
    b_arr, a_arr = _check_pair(b, a)
    return b_arr[::-1].copy(), np.concatenate((np.zeros(1), a_arr[::-1]))


def robot_flow(
    x0_by_rank: ArrayLike,
    yp0_by_rank: ArrayLike,
    *,
    dt: float,
    steps: int,
    integrator: str = "euler",
    gain_min: float = 1.0,
    gain_rate: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Run the ideal robot controller (Eq. 5-9 in rank terms) and return the final (x, y') by rank."""
    b0, a0 = robots_to_sorter(x0_by_rank, yp0_by_rank)
    b, a = integrate(b0, a0, dt=dt, steps=steps, integrator=integrator, gain_min=gain_min, gain_rate=gain_rate)
    return sorter_to_robots(b, a)


def robot_flow_trajectory(
    x0_by_rank: ArrayLike,
    yp0_by_rank: ArrayLike,
    *,
    dt: float,
    steps: int,
    integrator: str = "euler",
    every: int = 1,
    gain_min: float = 1.0,
    gain_rate: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """As `robot_flow`, returning (times, x history by rank, y' history by rank); row 0 is the initial state.

    Column r-1 of each history is rank r; the rank-1 column of the y' history is all zeros.
    """
    b0, a0 = robots_to_sorter(x0_by_rank, yp0_by_rank)
    times, b_hist, a_hist = trajectory(
        b0, a0, dt=dt, steps=steps, integrator=integrator, every=every, gain_min=gain_min, gain_rate=gain_rate
    )
    yp_hist = np.concatenate((np.zeros((len(times), 1)), a_hist[:, ::-1]), axis=1)
    return times, b_hist[:, ::-1].copy(), yp_hist
