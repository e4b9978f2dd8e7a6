"""The SA-CBF QP: its assembly, the closed-form solver, OSQP and the registry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assistdlo.assist import qp as qpmod
from assistdlo.assist.qp import (
    QP,
    ExactSolver,
    available_solvers,
    build_cbf_qp,
    make_solver,
    suppress_native_stdout,
)
from assistdlo.errors import BackendUnavailable, InputError
from assistdlo.params import load_params

V_MAX = 0.2
SA_CBF = load_params().sa_cbf
TOL = SA_CBF.infeasible_rel_tol


def solve_exact(a, b: float, v_des, v_max: float) -> tuple[np.ndarray, float, bool]:
    """``(v, mu, clamped)`` of the exact solver for ``min |v - v_des|^2`` s.t. ``a.v >= b``, ``|v|_inf <= v_max``."""
    sol = ExactSolver(TOL).solve(QP(a, b, v_des, v_max))
    return np.array(sol.v), sol.multiplier, sol.clamped


def solve_exact_batch(
    a: np.ndarray, b: np.ndarray, v_des: np.ndarray, v_max: float, rel_tol: float = TOL,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The test oracle: the closed form of :class:`ExactSolver` for N instances at once (numpy, no loop).

    a (N, 3), b (N,), v_des (N, 3) -> v (N, 3), mu (N,), clamped (N,) bool.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    d = np.asarray(v_des, dtype=np.float64)
    n = len(a)
    sup = v_max * np.abs(a).sum(axis=1)  # (N,)
    infeasible = sup < b
    b = np.where(infeasible, (1.0 - rel_tol) * sup, b)  # the relaxed problem where infeasible
    with np.errstate(divide="ignore", invalid="ignore"):
        bp = np.concatenate([(-v_max - d) / a, (v_max - d) / a], axis=1)  # (N, 6)
    bp = np.where(np.isfinite(bp) & (bp > 0.0), bp, np.inf)
    mus = np.concatenate([np.zeros((n, 1)), np.sort(bp, axis=1)], axis=1)  # (N, 7), inf padded
    finite = np.isfinite(mus)
    mus_f = np.where(finite, mus, 0.0)
    vv = np.clip(d[:, None, :] + mus_f[:, :, None] * a[:, None, :], -v_max, v_max)  # (N, 7, 3)
    gs = np.einsum("nkj,nj->nk", vv, a)
    gs = np.where(finite, gs, -np.inf)
    ok = gs >= b[:, None]
    feasible = ok.any(axis=1)
    k = np.argmax(ok, axis=1)  # first breakpoint reaching b
    rows = np.arange(n)
    km1 = np.maximum(k - 1, 0)
    m1, g1 = mus_f[rows, k], gs[rows, k]
    m0, g0 = mus_f[rows, km1], gs[rows, km1]
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = np.where(k == 0, 0.0, m0 + (b - g0) * (m1 - m0) / (g1 - g0))
    last = np.where(finite, mus_f, 0.0).max(axis=1)
    mu = np.where(feasible, mu, last)  # not reached (rounding, denormal a_i): all of a saturated
    v = np.clip(d + mu[:, None] * a, -v_max, v_max)
    return v, mu, infeasible | ~feasible




def _instances(n: int, seed: int):
    """Random SA-CBF instances: gradients like the height field's (a_z = 1), h around 0."""
    rng = np.random.default_rng(seed)
    a = np.column_stack([rng.uniform(-0.7, 0.7, (n, 2)), np.ones(n)])
    a[: n // 10, :2] = 0.0  # over a rope point the horizontal gradient vanishes
    h = rng.normal(0.0, 0.002, n)
    v_des = rng.normal(0.0, 0.5, (n, 3)) * rng.choice([0.1, 1.0, 10.0], (n, 1))
    return a, h, v_des


def test_build_cbf_qp_is_the_paper_problem():
    grad = np.array([0.1, -0.2, 1.0])
    qp = build_cbf_qp(grad, 0.01, np.array([0.3, 0.0, -0.1]), gamma=100.0, beta=20.0, v_max=V_MAX)
    np.testing.assert_array_equal(qp.P, np.eye(3))
    np.testing.assert_array_equal(qp.q, [-0.3, 0.0, 0.1])
    np.testing.assert_array_equal(qp.G, -grad[None])
    # kappa(h) = gamma h + beta h^3 = 100 * 0.01 + 20 * 1e-6 = 1.00002
    assert qp.h.shape == (1,)
    assert qp.h[0] == pytest.approx(1.00002, abs=1e-15)
    np.testing.assert_array_equal(qp.lb, [-V_MAX] * 3)
    np.testing.assert_array_equal(qp.ub, [V_MAX] * 3)
    # the same problem as mink's Objective / Constraint, and as the floats the exact solver reads
    np.testing.assert_array_equal(qp.objective.H, np.eye(3))
    np.testing.assert_array_equal(qp.constraint.G, qp.G)
    assert qp.a == (0.1, -0.2, 1.0) and qp.b == -qp.h[0] and qp.v_des_m_per_s == (0.3, 0.0, -0.1)


def test_exact_hand_computed_projection():
    # a = (0, 0, 1), need v_z >= 0.05 while v_des = (0.1, 0, -0.3): v* = (0.1, 0, 0.05), mu = 0.35
    v, mu, clamped = solve_exact(np.array([0.0, 0.0, 1.0]), 0.05, np.array([0.1, 0.0, -0.3]), V_MAX)
    np.testing.assert_allclose(v, [0.1, 0.0, 0.05], atol=1e-15)
    assert mu == pytest.approx(0.35, abs=1e-15)
    assert not clamped
    # a saturating component: a = (1, 0, 1), b = 0.35, v_des = 0: v(mu) = (mu, 0, mu) until
    # mu = 0.2 gives 0.4 >= 0.35, so mu = 0.175 and v = (0.175, 0, 0.175)
    v, mu, _ = solve_exact(np.array([1.0, 0.0, 1.0]), 0.35, np.zeros(3), V_MAX)
    np.testing.assert_allclose(v, [0.175, 0.0, 0.175], atol=1e-15)
    # past a breakpoint: a = (1, 0, 2), b = 0.5, v_des = (0.15, 0, 0): x saturates at mu = 0.05
    # (g = 0.2 + 0.2 = 0.4), then g = 0.2 + 4 mu -> mu = 0.075, v = (0.2, 0, 0.15)
    v, mu, _ = solve_exact(np.array([1.0, 0.0, 2.0]), 0.5, np.array([0.15, 0.0, 0.0]), V_MAX)
    np.testing.assert_allclose(v, [0.2, 0.0, 0.15], atol=1e-15)
    assert mu == pytest.approx(0.075, abs=1e-15)


def test_infeasible_returns_max_safe_correction_and_never_raises():
    # h = -0.1 m: kappa = -10 - 0.02, so a.v >= 10.02 m/s cannot be met with |v| <= 0.2
    qp = build_cbf_qp(np.array([0.3, -0.5, 1.0]), -0.1, np.array([0.0, 0.0, -1.0]), gamma=100, beta=20, v_max=V_MAX)
    tol = TOL
    # fallback: closest to v_des with a.v >= (1 - tol) * V_MAX * ||a||_1 = (1 - tol) * 0.36. Along
    # v(mu) = clip(v_des + mu a), y saturates at mu = 0.4 and x at mu = 2/3, z last at mu = 1.2:
    # v = (0.2, -0.2, v_z) with 0.06 + 0.1 + v_z = (1 - tol) 0.36, so v_z = 0.2 - 0.36 tol
    expected = [V_MAX, -V_MAX, V_MAX - 0.36 * tol]
    for name in ("exact", "osqp"):
        with suppress_native_stdout():
            sol = make_solver(name, SA_CBF).solve(qp)
        assert sol.clamped and not sol.found
        np.testing.assert_allclose(sol.v, expected, rtol=0.0, atol=1e-15)
        assert np.all(np.isfinite(sol.v))


def test_infeasible_fallback_lets_negligible_gradient_axes_follow_v_des():
    # deep under the barrier (h = -0.05 m) right over a rope point: the lateral gradient is
    # ~1e-9, so the maximum safe correction is v_z = v_max; x and y must follow v_des (here
    # lateral human motion of +-0.05 m/s), not jump to v_max * sign(1e-9) (the old corner)
    params = load_params()
    c = params.sa_cbf
    grad = (1e-9, -1e-9, 1.0)
    v_des = (0.05, 0.03, -0.1)
    for name in ("exact", "osqp"):
        solver = make_solver(name, c)
        with suppress_native_stdout():
            sol = solver.solve(build_cbf_qp(grad, -0.05, v_des, gamma=c.gamma, beta=c.beta, v_max=c.v_max_m_per_s))
        v, clamped = np.array(sol.v), sol.clamped
        assert clamped
        # KKT: v_i = v_des_i + mu a_i until z saturates at mu = v_max - v_des_z = 0.3, so the
        # lateral axes move by mu |a_i| = 3e-10 (the old fallback moved them by 0.15-0.17 m/s)
        np.testing.assert_allclose(v[:2], v_des[:2], rtol=0.0, atol=0.3 * 1e-9 + 1e-15)
        # the upward correction is the largest possible up to the relative tolerance
        sup = c.v_max_m_per_s * (1.0 + 2e-9)  # v_max ||a||_1
        assert (1.0 - c.infeasible_rel_tol) * sup - 1e-15 <= float(np.dot(grad, v)) <= sup
        assert v[2] >= c.v_max_m_per_s * (1.0 - 2e-6)
    # the sign of a 1e-9 gradient flips from step to step: the command does not chatter
    flipped = ExactSolver.from_params(c).solve(build_cbf_qp((-1e-9, 1e-9, 1.0), -0.05, v_des, gamma=c.gamma,
                                                            beta=c.beta, v_max=c.v_max_m_per_s)).v
    np.testing.assert_allclose(flipped, v, rtol=0.0, atol=2 * 0.3 * 1e-9 + 1e-15)


def test_infeasible_fallback_is_the_relaxed_qp_and_batch_agrees():
    # every infeasible instance: the fallback is the exact KKT point of the same QP with
    # b replaced by (1 - tol) v_max ||a||_1, scalar and batched solvers agree
    params = load_params()
    tol = params.sa_cbf.infeasible_rel_tol
    rng = np.random.default_rng(11)
    n = 2_000
    a = np.column_stack([rng.uniform(-0.7, 0.7, (n, 2)) * rng.choice([1e-9, 1e-3, 1.0], (n, 2)), np.ones(n)])
    h = rng.uniform(-0.2, -0.01, n)  # kappa(h) <= -1 m/s: always infeasible with v_max = 0.2
    v_des = rng.normal(0.0, 0.3, (n, 3))
    b = -(100.0 * h + 20.0 * h**3)
    v_b, _, cl_b = solve_exact_batch(a, b, v_des, V_MAX)
    assert cl_b.all()
    exact = ExactSolver.from_params(params.sa_cbf)
    for i in range(n):
        qp = build_cbf_qp(a[i], h[i], v_des[i], gamma=100.0, beta=20.0, v_max=V_MAX)
        sol = exact.solve(qp)
        assert sol.clamped
        relaxed = qp.relaxed(tol)
        assert relaxed.b == pytest.approx((1.0 - tol) * V_MAX * np.abs(a[i]).sum(), rel=1e-15)
        r = sol.residuals(relaxed)
        assert max(r.values()) < 1e-12, r
        assert sol.is_optimal(1e-12, relaxed) and not sol.found
        # 1e-10: a component of 1e-3 turns rounding in mu (~1e2 here) into ~1e-12 of v
        np.testing.assert_allclose(v_b[i], sol.v, rtol=0.0, atol=1e-10)


def test_exact_and_osqp_agree_on_10000_instances():
    params = load_params()
    eps = params.sa_cbf.osqp_eps
    n = 10_000
    a, h, v_des = _instances(n, seed=1)
    b = -(100.0 * h + 20.0 * h**3)
    # the exact solver, batched (test_batch_matches_scalar_exact ties it to the scalar one)
    v_exact, _, clamped = solve_exact_batch(a, b, v_des, V_MAX)
    osqp_solver = make_solver("osqp", params.sa_cbf)
    v_osqp = np.empty((n, 3))
    osqp_clamped = np.empty(n, dtype=bool)
    with suppress_native_stdout():
        for i in range(n):
            so = osqp_solver.solve(build_cbf_qp(a[i], h[i], v_des[i], gamma=100.0, beta=20.0, v_max=V_MAX))
            v_osqp[i] = so.v
            osqp_clamped[i] = so.clamped
    ok = ~clamped
    assert ok.sum() > 9_000 and clamped.sum() > 50
    np.testing.assert_array_equal(osqp_clamped, clamped)
    assert np.max(np.abs(v_exact[ok] - v_osqp[ok])) < 1e-6
    # infeasible instances: both solvers return the one fallback (the relaxed problem's answer)
    assert np.max(np.abs(v_exact[clamped] - v_osqp[clamped])) < 1e-12
    slack_exact = np.einsum("ij,ij->i", a, v_exact) - b
    slack_osqp = np.einsum("ij,ij->i", a, v_osqp) - b
    assert np.all(slack_exact[ok] >= -1e-9)  # exact never violates by more than 1e-9
    # OSQP's primal tolerance: eps_abs + eps_rel * max(|a.v|, |b|)
    allowed = eps + eps * np.maximum(np.abs(slack_osqp + b), np.abs(b))
    assert np.all(slack_osqp[ok] >= -allowed[ok])
    assert np.all(np.abs(v_osqp) <= V_MAX) and np.all(np.abs(v_exact) <= V_MAX)


def test_exact_solver_kkt_residuals():
    a, h, v_des = _instances(2_000, seed=4)
    exact = make_solver("exact", SA_CBF)
    worst = 0.0
    for i in range(len(a)):
        qp = build_cbf_qp(a[i], h[i], v_des[i], gamma=100.0, beta=20.0, v_max=V_MAX)
        sol = exact.solve(qp)
        r = sol.residuals(qp)
        assert r["box"] == 0.0
        if not sol.clamped:
            assert sol.found and sol.multiplier >= 0.0
            worst = max(worst, r["constraint"], r["stationarity"], r["complementarity"])
            assert ("cbf" in sol.active) == (sol.multiplier > 0.0)
            assert sol.is_optimal(1e-9)
            # duals: the box multipliers explain the rest of the stationarity condition
            np.testing.assert_allclose(sol.duals, np.array(sol.v) - v_des[i] - sol.multiplier * a[i], atol=0)
    assert worst < 1e-9


def test_batch_matches_scalar_exact():
    a, h, v_des = _instances(10_000, seed=2)
    b = -(100.0 * h + 20.0 * h**3)
    v, mu, clamped = solve_exact_batch(a, b, v_des, V_MAX)
    for i in range(0, 10_000, 7):
        vi, mui, ci = solve_exact(a[i], b[i], v_des[i], V_MAX)
        np.testing.assert_allclose(v[i], vi, atol=1e-12)
        assert ci == clamped[i]
        if not ci:
            assert mu[i] == pytest.approx(mui, abs=1e-9)
    ok = ~clamped
    assert np.all(np.einsum("ij,ij->i", a[ok], v[ok]) - b[ok] >= -1e-9)
    assert np.all(np.abs(v) <= V_MAX)


def test_registry_lists_and_errors():
    assert {"exact", "osqp"} <= set(available_solvers())
    with pytest.raises(InputError, match=r"QP solver 'cvx' is not registered; choose 'exact' or 'osqp'"):
        make_solver("cvx", SA_CBF)
    qpmod.SOLVERS.register("ghost", lambda p: None, requires="assistdlo_no_such_module", install="pip install ghost")
    try:
        assert "ghost" not in available_solvers()
        with pytest.raises(BackendUnavailable, match="'assistdlo_no_such_module', which is not installed: pip install ghost"):
            make_solver("ghost", SA_CBF)
    finally:
        qpmod.SOLVERS.unregister("ghost")


def test_osqp_warm_start_reuses_one_setup():
    s = make_solver("osqp", SA_CBF)
    a, h, v_des = _instances(50, seed=3)
    with suppress_native_stdout():
        for i in range(50):
            s.solve(build_cbf_qp(a[i], h[i], v_des[i], gamma=100, beta=20, v_max=V_MAX))
    model = s._model
    with suppress_native_stdout():
        s.solve(build_cbf_qp(a[0], h[0], v_des[0], gamma=100, beta=20, v_max=V_MAX))
    assert s._model is model  # updated, not rebuilt

_f = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(a=st.tuples(_f, _f, _f), b=st.floats(-2.0, 2.0), v_des=st.tuples(_f, _f, _f), v_max=st.floats(0.01, 1.0))
def test_exact_solution_is_in_the_box_and_feasible_or_flagged(a, b, v_des, v_max):
    a = np.array(a)
    v, mu, clamped = solve_exact(a, b, np.array(v_des), v_max)
    assert np.all(np.isfinite(v)) and np.all(np.abs(v) <= v_max)  # |v*|_inf <= v_max always
    assert mu >= 0.0 and math.isfinite(mu)
    sup = v_max * float(np.abs(a).sum())
    if clamped:
        assert sup < b  # only when even the best box corner cannot satisfy the constraint
        # the largest safe correction up to the relative tolerance (and never more than sup)
        tol = TOL
        assert (1.0 - tol) * sup - 1e-12 <= float(a @ v) <= sup + 1e-12
    else:
        assert float(a @ v) >= b - 1e-9
        # optimality against a brute-force check: no box point on a fine grid along the
        # feasible segment v + s (clip(v_des) - v) is closer to v_des while still feasible
        w = np.clip(np.array(v_des), -v_max, v_max)
        for s in np.linspace(0.0, 1.0, 11)[1:]:
            cand = v + s * (w - v)
            if float(a @ cand) >= b:
                assert np.linalg.norm(cand - v_des) >= np.linalg.norm(v - v_des) - 1e-9


def test_absurd_barrier_value_gives_a_command_not_an_overflow():
    # h**3 overflows a Python float beyond |h| ~ 5e102; kappa must become +-inf instead,
    # and the exact solver then returns the box-clipped desired velocity (constraint slack).
    solver = make_solver("exact", SA_CBF)
    sol = solver.solve(build_cbf_qp((0.0, 0.0, 1.0), 1e120, (0.5, -0.1, 0.0), gamma=100.0, beta=20.0, v_max=0.2))
    v, clamped = sol.v, sol.clamped
    assert np.all(np.isfinite(v)) and not clamped
    np.testing.assert_allclose(v, [0.2, -0.1, 0.0], atol=1e-12)


def test_a_solution_checks_its_own_residuals():
    qp = build_cbf_qp((0.0, 0.0, 1.0), 0.0, (0.1, 0.0, -0.3), gamma=100.0, beta=20.0, v_max=V_MAX)
    sol = ExactSolver(TOL).solve(qp)  # v* = (0.1, 0, 0), mu = 0.3: the CBF row active
    np.testing.assert_allclose(sol.v, [0.1, 0.0, 0.0], rtol=0, atol=1e-15)
    assert sol.multiplier == pytest.approx(0.3, abs=1e-15)
    assert sol.problem is qp and sol.is_optimal(1e-12) and sol.active == ("cbf",)
    # the same numbers with a wrong multiplier, or a point violating the halfspace, fail the check
    wrong_mu = qp_solution(qp, (0.1, 0.0, 0.0), 0.2)
    assert wrong_mu.residuals()["stationarity"] == pytest.approx(0.1, abs=1e-15) and not wrong_mu.is_optimal(1e-9)
    below = qp_solution(qp, (0.1, 0.0, -0.01), 0.3)
    assert below.residuals()["constraint"] == pytest.approx(0.01, abs=1e-15) and not below.is_optimal(1e-9)


def qp_solution(qp, v, mu):
    """A hand-made :class:`Solution` of ``qp`` (to check that the residuals notice a wrong answer)."""
    return qpmod.Solution(qp, v, mu, False, "hand", None)
