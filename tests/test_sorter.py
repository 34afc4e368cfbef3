"""The Brockett sorter (tools/experiments/sorter.py) and the `fallin sorter` subcommand
(tools/cli/commands/sorter.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from zenoh_helpers import fallin

from fallin.tools.cli import main as cli
from fallin.tools.experiments import sorter
from fallin.world import scenario as sc

ROOT = Path(__file__).resolve().parents[1]

FIG2_B0 = [3.0, 1.0, 6.0, 2.0]
FIG2_A0 = [0.001, 0.001, 0.001, 0.001]  # as listed in the paper: n values, the last has no place in H
FIG2_B = [6.088, 2.976, 1.999, 0.937]
FIG2_ARGS = ["sorter", "3,1,6,2", "--offdiag", "0.001", "--dt", "0.005", "--steps", "3500", "--integrator", "euler"]

FAST = settings(max_examples=25, deadline=None)


def eig_desc(b: np.ndarray | list[float], a: np.ndarray | list[float] | float) -> np.ndarray:
    return np.linalg.eigvalsh(sorter.tridiagonal(b, a))[::-1]


@st.composite
def separated_cases(draw: st.DrawFn, n_min: int = 2, n_max: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Distinct b at least 0.6 apart (a shuffled, jittered grid) and small non-zero a of either sign."""
    n = draw(st.integers(n_min, n_max))
    order = draw(st.permutations(list(range(n))))
    jitter = draw(st.lists(st.floats(-0.2, 0.2), min_size=n, max_size=n))
    offset = draw(st.floats(-5.0, 5.0))
    size = draw(st.lists(st.floats(0.01, 0.1), min_size=n - 1, max_size=n - 1))
    sign = draw(st.lists(st.sampled_from([-1.0, 1.0]), min_size=n - 1, max_size=n - 1))
    b = np.asarray(order, dtype=float) + np.asarray(jitter) + offset
    return b, np.asarray(size) * np.asarray(sign)


# ---------------------------------------------------------------------------------------------------- Fig. 2


def test_fig2_function() -> None:
    b, a = sorter.integrate(FIG2_B0, FIG2_A0, dt=0.005, steps=3500, integrator="euler")
    assert np.round(b, 3).tolist() == FIG2_B
    # Same with a scalar a0 and with n-1 values: the n-th value of Fig. 2 is ignored.
    for a0 in (0.001, FIG2_A0[:3]):
        b2, a2 = sorter.integrate(FIG2_B0, a0, dt=0.005, steps=3500)
        assert np.array_equal(b, b2) and np.array_equal(a, a2)
    assert a.shape == (3,)


def test_fig2_cli_in_process(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main([*FIG2_ARGS, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"b", "a"}
    assert np.round(out["b"], 3).tolist() == FIG2_B
    b, a = sorter.integrate(FIG2_B0, 0.001, dt=0.005, steps=3500)
    assert out["b"] == b.tolist() and out["a"] == a.tolist()  # full precision survives the JSON


def test_fig2_cli_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(FIG2_ARGS) == 0
    assert "6.088      2.976      1.999      0.937" in capsys.readouterr().out
    assert cli.main(["sorter", "3,1,6,2", "--integrator", "qr", "--dt", "0.5", "--steps", "120"]) == 0
    out = capsys.readouterr().out
    assert "eig H0" in out and "largest |b_k - eig_k|" in out


def test_fig2_cli_subprocess() -> None:
    proc = fallin(*FIG2_ARGS, "--json", timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert np.round(json.loads(proc.stdout)["b"], 3).tolist() == FIG2_B


# ------------------------------------------------------------------------------------------------------- qr


def test_qr_fig2_reaches_eigenvalues() -> None:
    e = eig_desc(FIG2_B0, FIG2_A0)
    b, a = sorter.integrate(FIG2_B0, FIG2_A0, dt=0.05, steps=1200, integrator="qr")
    assert np.max(np.abs(b - e)) < 1e-9
    assert np.max(np.abs(a)) < 1e-9
    # One huge step is the same exact flow (split internally into well-conditioned pieces).
    b1, _ = sorter.integrate(FIG2_B0, FIG2_A0, dt=60.0, steps=1, integrator="qr")
    assert np.max(np.abs(b1 - e)) < 1e-9


@FAST
@given(separated_cases())
def test_qr_random_reaches_eigenvalues(case: tuple[np.ndarray, np.ndarray]) -> None:
    b0, a0 = case
    e = eig_desc(b0, a0)
    b, _ = sorter.integrate(b0, a0, dt=2.0, steps=100, integrator="qr")
    assert np.max(np.abs(b - e)) < 1e-9
    assert np.all(np.diff(b) < 0)


@pytest.mark.parametrize("case", ["fig2", "random"])
def test_qr_spectrum_kept_every_step(case: str) -> None:
    if case == "fig2":
        b0, a0 = np.asarray(FIG2_B0), np.full(3, 0.001)
    else:
        rng = np.random.default_rng(7)
        b0, a0 = rng.normal(0.0, 3.0, 9), rng.normal(0.0, 1.0, 8)
    e0 = eig_desc(b0, a0)
    _, b_hist, a_hist = sorter.trajectory(b0, a0, dt=0.05, steps=800, integrator="qr")
    scale = np.max(np.abs(e0))
    worst = max(np.max(np.abs(eig_desc(b, a) - e0)) for b, a in zip(b_hist, a_hist, strict=True)) / scale
    assert worst < 1e-10


def test_euler_tiny_dt_matches_qr() -> None:
    rng = np.random.default_rng(3)
    b0, a0 = rng.normal(0.0, 1.0, 6), rng.uniform(0.2, 0.6, 5)
    bq, aq = sorter.integrate(b0, a0, dt=0.05, steps=1, integrator="qr")
    assert np.max(np.abs(bq - b0)) > 0.01  # the state does move over this time
    be, ae = sorter.integrate(b0, a0, dt=2e-6, steps=25000, integrator="euler")
    assert max(np.max(np.abs(be - bq)), np.max(np.abs(ae - aq))) < 1e-6
    # Euler is first order: halving dt halves the gap, so the two solve the same equations.
    be2, _ = sorter.integrate(b0, a0, dt=4e-6, steps=12500, integrator="euler")
    ratio = np.max(np.abs(be2 - bq)) / np.max(np.abs(be - bq))
    assert 1.8 < ratio < 2.2
    # and qr composes: many small steps equal one step of their total length.
    bq10, aq10 = sorter.integrate(b0, a0, dt=0.005, steps=10, integrator="qr")
    assert np.max(np.abs(bq10 - bq)) < 1e-12 and np.max(np.abs(aq10 - aq)) < 1e-12


def test_adams_bashforth_weights_start_up_and_order() -> None:
    for order, weights in sorter.ADAMS_BASHFORTH.items():
        assert sum(weights) == pytest.approx(1.0) and len(weights) == order  # consistent: f constant is exact
    # While fewer rates are known the lower orders stand in: Euler, then AB2, ...
    assert sorter.adams_bashforth((2.0,), 4) == 2.0
    assert sorter.adams_bashforth((2.0, 1.0), 4) == 1.5 * 2.0 - 0.5 * 1.0
    assert sorter.adams_bashforth((3.0, 2.0, 1.0, 0.0), 4) == pytest.approx(55 / 8 - 59 / 12 + 37 / 24)
    # From a small off-diagonal, as the robots start, the start-up costs nothing: halving dt divides AB4's
    # error at t = 4 s by about 2^4 or more (31 measured), and AB4 beats AB2 at the same dt by far (65x).
    b0, a0 = np.array([3.0, 1.0, 6.0, 2.0]), np.full(3, 1e-3)
    exact, _ = sorter.integrate(b0, a0, dt=0.001, steps=4000, integrator="qr")
    error = {}
    for integrator in ("ab2", "ab4"):
        for dt in (0.02, 0.01):
            b, _ = sorter.integrate(b0, a0, dt=dt, steps=round(4.0 / dt), integrator=integrator)
            error[integrator, dt] = np.max(np.abs(b - exact))
    assert error["ab4", 0.02] / error["ab4", 0.01] > 12.0
    assert error["ab4", 0.01] < error["ab2", 0.01] / 20.0


def test_ab4_keeps_the_set_of_twenty_four_robots_where_ab2_drifts() -> None:
    # The ideal profile's robots at its 5 ms tick: 24 robots in a random order end within 3 mm of their
    # initial set with AB4 (1-2.7 mm measured on three orders), where AB2 ends 3-5 cm off.
    x0 = np.random.default_rng(2).permutation(24).astype(float)
    b0, a0 = sorter.robots_to_sorter(x0, 0.01)
    drift = {}
    for integrator in ("ab2", "ab4"):
        b, _ = sorter.integrate(b0, a0, dt=0.005, steps=40000, integrator=integrator)
        assert np.all(np.diff(b) < 0)  # sorted (descending in the sorter's index)
        drift[integrator] = np.max(np.abs(np.sort(b) - np.sort(b0)))
    assert drift["ab4"] < 0.005 < 0.03 < drift["ab2"]


def test_a_flow_gain_only_retimes_the_exact_flow() -> None:
    # A gain common to every robot multiplies all rates alike, so the exact flow at a ramped gain over N steps
    # is the exact flow over the flow time the gains add up to.
    b0, a0, dt, steps = np.array(FIG2_B0), 0.5, 0.01, 300
    b, a = sorter.integrate(b0, a0, dt=dt, steps=steps, integrator="qr", gain_min=0.2, gain_rate=0.5)
    flow_time = sum(sorter.flow_gain(i * dt, 0.2, 0.5) * dt for i in range(steps))
    assert 0.2 * steps * dt < flow_time < steps * dt
    b_exact, a_exact = sorter.integrate(b0, a0, dt=flow_time, steps=1, integrator="qr")
    np.testing.assert_allclose(b, b_exact, atol=1e-9)
    np.testing.assert_allclose(a, a_exact, atol=1e-9)
    b_fast, _ = sorter.integrate(b0, a0, dt=dt, steps=steps, integrator="qr")
    assert np.max(np.abs(b_fast - b)) > 0.1


@settings(max_examples=6, deadline=None)
@given(n=st.integers(2, 64), seed=st.integers(0, 10**6))
@example(n=64, seed=1)
@example(n=64, seed=3)
def test_the_ideal_profile_keeps_the_set_to_a_centimetre_up_to_64_robots(n: int, seed: int) -> None:
    # The robots' own scheme (AB4 on the default 5 ms tick), at the gain the scenario starts it at. At gain 1,
    # 32 robots end 0.9-1.6 cm off, 48 robots 19-25 cm and 64 robots 1-1.6 m, not all sorted (seeds 1-3); with
    # the gain 0.02 cm at 32, 0.09 cm at 48 and at most 0.57 cm at 64 over seeds 1-20 (docs/controllers.md).
    scenario = sc.load("random", robots=n, seed=seed, profile="ideal")
    controller, tick = scenario.profile.controller, scenario.profile.world.tick
    x0 = [r.x for r in scenario.robots]
    x, yp = sorter.robot_flow(
        x0,
        scenario.initial_offset + scenario.epsilon,
        dt=tick,
        steps=round(600.0 / tick),
        integrator=controller.integration,
        gain_min=controller.flow_gain_min,
        gain_rate=controller.flow_gain_rate,
    )
    assert np.all(np.diff(x) > 0), x
    assert np.max(np.abs(x - np.sort(x0))) < 0.01
    assert np.max(np.abs(yp)) < 1e-3


def test_rates_and_small_cases() -> None:
    db, da = sorter.toda_rates([3.0, 1.0, 6.0], [0.5, -2.0])
    assert np.allclose(db, [2 * 0.25, 2 * (4.0 - 0.25), -2 * 4.0])
    assert np.allclose(da, [0.5 * (1.0 - 3.0), -2.0 * (6.0 - 1.0)])
    assert np.isclose(db.sum(), 0.0)  # the trace is conserved
    for integrator in sorter.INTEGRATORS:
        b, a = sorter.integrate([5.0], 0.3, dt=0.1, steps=10, integrator=integrator)
        assert b.tolist() == [5.0] and a.shape == (0,)
        b, a = sorter.integrate([1.0, 2.0], 0.1, dt=0.1, steps=0, integrator=integrator)
        assert b.tolist() == [1.0, 2.0] and a.tolist() == [0.1]
    # A zero coupling splits H into blocks that sort on their own; qr keeps the zero and the signs of a.
    b, a = sorter.integrate([1.0, 2.0, 3.0, 4.0], [0.01, 0.0, -0.01], dt=2.0, steps=50, integrator="qr")
    assert a[1] == 0.0 and a[2] <= 0.0
    assert np.allclose(b, [2.0, 1.0, 4.0, 3.0], atol=1e-3)


def test_trajectory_rows() -> None:
    times, b_hist, a_hist = sorter.trajectory(FIG2_B0, 0.001, dt=0.005, steps=3500, every=1000)
    assert times.tolist() == pytest.approx([0.0, 5.0, 10.0, 15.0, 17.5])
    assert b_hist.shape == (5, 4) and a_hist.shape == (5, 3)
    assert b_hist[0].tolist() == FIG2_B0 and np.all(a_hist[0] == 0.001)
    assert np.round(b_hist[-1], 3).tolist() == FIG2_B


# ---------------------------------------------------------------------------------------------------- robots


@FAST
@given(st.integers(1, 10).flatmap(lambda n: st.tuples(*[st.tuples(st.floats(-50, 50), st.floats(-5, 5))] * n)))
def test_robot_mapping_round_trips(pairs: tuple[tuple[float, float], ...]) -> None:
    x = np.array([p[0] for p in pairs])
    yp = np.array([p[1] for p in pairs])
    yp[0] = 0.0  # rank 1 has no y' of its own
    b, a = sorter.robots_to_sorter(x, yp)
    n = x.size
    assert b.shape == (n,) and a.shape == (n - 1,)
    for r in range(1, n + 1):
        assert b[n - r] == x[r - 1]  # x_r <-> b_{n+1-r}
        if r >= 2:
            assert a[n - r] == yp[r - 1]  # y'_r <-> a_{n+1-r}
    x2, yp2 = sorter.sorter_to_robots(b, a)
    assert np.array_equal(x2, x) and np.array_equal(yp2, yp)
    assert np.array_equal(np.concatenate(sorter.robots_to_sorter(x2, yp2)), np.concatenate((b, a)))


def test_robot_mapping_rank_one_and_controller() -> None:
    # Rank 1's y' is ignored (it has no a), and sorter_to_robots reports it as 0.
    b, a = sorter.robots_to_sorter([1.0, 2.0, 3.0], [9.0, 0.2, 0.3])
    assert b.tolist() == [3.0, 2.0, 1.0] and a.tolist() == [0.3, 0.2]
    assert sorter.sorter_to_robots(b, a)[1].tolist() == [0.0, 0.2, 0.3]
    # The sorter's rates, read by rank, are the controller of the module docstring.
    rng = np.random.default_rng(11)
    n = 7
    x, yp = rng.normal(0, 3, n), rng.normal(0, 1, n)
    yp[0] = 0.0
    db, da = sorter.toda_rates(*sorter.robots_to_sorter(x, yp))
    dx, dyp = sorter.sorter_to_robots(db, da)
    ypx = np.concatenate((yp, [0.0]))  # y'_{n+1} := 0
    for r in range(1, n + 1):
        assert dx[r - 1] == pytest.approx(2 * (ypx[r - 1] ** 2 - ypx[r] ** 2))
        if r >= 2:
            assert dyp[r - 1] == pytest.approx(yp[r - 1] * (x[r - 2] - x[r - 1]))


def test_robot_flow_trajectory_sorts_ascending() -> None:
    x0, yp0 = [2.0, 6.0, 1.0, 3.0], 0.001  # Fig. 2 by rank
    times, x_hist, yp_hist = sorter.robot_flow_trajectory(x0, yp0, dt=0.005, steps=3500)
    assert times.shape == (3501,) and x_hist.shape == (3501, 4) and yp_hist.shape == (3501, 4)
    assert x_hist[0].tolist() == x0 and yp_hist[0].tolist() == [0.0, 0.001, 0.001, 0.001]
    assert np.all(yp_hist[:, 0] == 0.0)
    assert np.all(np.diff(x_hist[-1]) > 0)
    assert np.round(x_hist[-1], 3).tolist() == FIG2_B[::-1]
    x, yp = sorter.robot_flow(x0, yp0, dt=0.005, steps=3500)
    assert np.array_equal(x, x_hist[-1]) and np.array_equal(yp, yp_hist[-1])


@FAST
@given(st.integers(2, 10).flatmap(lambda n: st.tuples(st.permutations(list(range(n))), st.floats(0.005, 0.05))))
def test_robot_flow_sorts_permutations(case: tuple[list[int], float]) -> None:
    order, y = case
    x0 = np.asarray(order, dtype=float)  # robots 1 m apart, in a random order
    yp0 = np.full(x0.size, y)
    x, yp = sorter.robot_flow(x0, yp0, dt=3.0, steps=100, integrator="qr")
    assert np.all(np.diff(x) > 0)
    assert np.max(np.abs(x - np.sort(x0))) < 0.05
    assert np.max(np.abs(yp)) < 1e-6


# ------------------------------------------------------------------------------------------------ bad input


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"b0": []}, "at least one"),
        ({"b0": [1.0, float("nan")]}, "finite"),
        ({"b0": [1.0, float("inf")]}, "finite"),
        ({"b0": [[1.0, 2.0]]}, "one-dimensional"),
        ({"b0": ["x", 1.0]}, "real numbers"),
        ({"a0": [0.1, 0.2, 0.3, 0.4, 0.5]}, "n-1 = 3"),
        ({"a0": [0.1, float("nan"), 0.1]}, "finite"),
        ({"a0": float("inf")}, "finite"),
        ({"a0": "x"}, "real number"),
        ({"dt": 0.0}, "dt must be finite and > 0"),
        ({"dt": -0.1}, "dt must be finite and > 0"),
        ({"dt": float("nan")}, "dt must be finite and > 0"),
        ({"steps": -1}, "steps must be an integer >= 0"),
        ({"steps": 1.5}, "steps must be an integer >= 0"),
        ({"steps": True}, "steps must be an integer >= 0"),
        ({"integrator": "isospectral"}, "integrator must be one of euler, qr"),
    ],
)
def test_bad_inputs_raise(kwargs: dict[str, object], message: str) -> None:
    args: dict[str, object] = {"b0": FIG2_B0, "a0": 0.001, "dt": 0.005, "steps": 10, "integrator": "euler"}
    args.update(kwargs)
    for function in (sorter.integrate, sorter.trajectory):
        with pytest.raises(ValueError, match=message):
            function(args["b0"], args["a0"], dt=args["dt"], steps=args["steps"], integrator=args["integrator"])


@pytest.mark.parametrize(
    ("gain", "message"),
    [
        ({"gain_min": 0.0}, "gain_min must be in \\(0, 1\\]"),
        ({"gain_min": 1.5}, "gain_min must be in \\(0, 1\\]"),
        ({"gain_min": float("nan")}, "gain_min must be a finite number"),
        ({"gain_min": "0.5"}, "gain_min must be a finite number"),
        ({"gain_rate": -1.0}, "gain_rate must be >= 0"),
        ({"gain_rate": float("inf")}, "gain_rate must be a finite number"),
    ],
)
def test_bad_gain_schedules_raise(gain: dict[str, object], message: str) -> None:
    for function in (sorter.integrate, sorter.trajectory):
        with pytest.raises(ValueError, match=message):
            function(FIG2_B0, 0.001, dt=0.005, steps=10, **gain)


def test_bad_inputs_raise_elsewhere() -> None:
    with pytest.raises(ValueError, match="every"):
        sorter.trajectory(FIG2_B0, 0.001, dt=0.005, steps=10, every=0)
    with pytest.raises(ValueError, match="len\\(b\\) - 1"):
        sorter.toda_rates([1.0, 2.0], [0.1, 0.2])
    with pytest.raises(ValueError, match="one per rank"):
        sorter.robots_to_sorter([1.0, 2.0, 3.0], [0.1, 0.2])
    with pytest.raises(ValueError, match="dt"):
        sorter.robot_flow([1.0, 2.0], 0.1, dt=-1.0, steps=1)


@pytest.mark.parametrize(
    "argv",
    [
        ["3,x,1"],
        ["nan,1"],
        ["1,inf"],
        [""],
        ["1,,2"],
        ["1,2", "--dt", "0"],
        ["1,2", "--dt", "-1"],
        ["1,2", "--dt", "fast"],
        ["1,2", "--steps", "-1"],
        ["1,2", "--steps", "1.5"],
        ["1,2", "--offdiag", "0.1,nan"],
        ["1,2", "--offdiag", "1,2,3"],
    ],
)
def test_cli_bad_input_exits_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["sorter", *argv]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("fallin sorter: ")
    assert captured.err.count("\n") == 1


def test_cli_argparse_errors_and_divergence(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["sorter", "1,2", "--integrator", "isospectral"])
    assert exc.value.code == 2
    capsys.readouterr()
    assert cli.main(["sorter", "3,1", "--offdiag", "1", "--dt", "10"]) == 1  # Euler blows up
    assert capsys.readouterr().err.startswith("fallin sorter: the euler integration diverged")
    assert cli.main(["sorter", "--json", "--", "-1,2,0.5"]) == 0  # a list starting with a minus sign
    assert len(json.loads(capsys.readouterr().out)["b"]) == 3
