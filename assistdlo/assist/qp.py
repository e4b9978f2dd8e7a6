"""The SA-CBF quadratic program and its solvers.

The problem (paper: "Control Barrier Function Based Shared Autonomy")::

    v* = argmin_v ||v - v_des||^2
         s.t.  grad_h . v + kappa(h) >= 0,   kappa(h) = gamma h + beta h^3
               |v|_inf <= v_max

:func:`build_cbf_qp` writes it in the standard form
``min 1/2 v'Pv + q'v  s.t.  G v <= h,  lb <= v <= ub`` (a :class:`QP`), kept
apart from the solve so tests can inspect it. Solvers come from a registry
(:func:`make_solver`): ``"exact"`` (default) and ``"osqp"``.

Exact solution. With P = I the minimiser for a multiplier mu >= 0 of the
halfspace ``a.v >= b`` (a = -G, b = -h) is ``v(mu) = clip(v_des + mu a, lb, ub)``;
``g(mu) = a.v(mu)`` is continuous, non-decreasing and piecewise linear with at
most 6 breakpoints (where a component reaches a bound). The solution is
``mu = 0`` when ``g(0) >= b``, else the smallest mu with ``g(mu) = b``, found by
sorting the breakpoints and interpolating on the bracketing segment.

Infeasible problems. When even ``sup g = v_max sum |a_i| < b`` (h < 0 and the
required upward speed exceeds v_max) no command satisfies the constraint. The
solvers then return, with ``clamped=True`` and never raising, the command
closest to ``v_des`` among those that reach the largest safe correction up to a
relative tolerance: the solution of the same box QP with the right-hand side
``b`` replaced by ``(1 - rel_tol) sup g`` (feasible by construction;
``rel_tol = params.sa_cbf.infeasible_rel_tol``). Axes whose gradient
component is negligible then follow ``v_des`` instead of being pushed to
``+-v_max`` (the corner ``v_max sign(a)`` is the limit ``rel_tol -> 0``, and
would make a gradient of 1e-9 command full lateral speed). Both solvers use
this one definition: OSQP, which reports such a problem as primal infeasible,
returns the closed-form answer of the relaxed problem.
"""

from __future__ import annotations

import contextlib
import copy
import math
import os
import sys
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from assistdlo.params import Params, SACBFParams
from assistdlo.registry import Registry

__all__ = [
    "QP",
    "SOLVERS",
    "ExactSolver",
    "OSQPSolver",
    "QPSolver",
    "Solution",
    "available_solvers",
    "build_cbf_qp",
    "make_solver",
    "solve_exact",
    "solve_exact_batch",
    "solve_exact_floats",
    "suppress_native_stdout",
]


class QP(NamedTuple):
    """``min 1/2 v'Pv + q'v`` s.t. ``G v <= h`` and ``lb <= v <= ub``."""

    P: np.ndarray  # (3, 3)
    q: np.ndarray  # (3,)
    G: np.ndarray  # (1, 3)
    h: np.ndarray  # (1,)
    lb: np.ndarray  # (3,)
    ub: np.ndarray  # (3,)


REL_TOL = SACBFParams().infeasible_rel_tol  # the default of the functions' rel_tol argument

_EYE3 = np.eye(3)
_EYE3.setflags(write=False)
_BOXES: dict[float, tuple[np.ndarray, np.ndarray]] = {}


def _box(v_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Read-only (lb, ub) arrays for a speed cap, shared between steps."""
    box = _BOXES.get(v_max)
    if box is None:
        lb, ub = np.full(3, -v_max), np.full(3, v_max)
        lb.setflags(write=False)
        ub.setflags(write=False)
        box = _BOXES[v_max] = (lb, ub)
    return box


def build_cbf_qp(
    grad_h: np.ndarray, h_value: float, v_des: np.ndarray, *, gamma: float, beta: float, v_max: float
) -> QP:
    """Assemble the SA-CBF QP.

    Parameters
    ----------
    grad_h : ndarray, shape (3,)
        Barrier gradient at the current position.
    h_value : float
        Barrier value, metres.
    v_des : ndarray, shape (3,)
        Desired velocity, m/s.
    gamma, beta : float
        kappa(h) = gamma h + beta h^3 (1/s and 1/(s m^2)).
    v_max : float
        Per-axis speed cap, m/s.
    """
    kappa = gamma * h_value + beta * _cube(h_value)
    grad_h = np.asarray(grad_h, dtype=np.float64)
    lb, ub = _box(float(v_max))
    return QP(
        P=_EYE3,
        q=-np.asarray(v_des, dtype=np.float64),
        G=-grad_h.reshape(1, 3),
        h=np.array([kappa]),
        lb=lb,
        ub=ub,
    )


@dataclass(frozen=True)
class Solution:
    """Result of one QP solve.

    Attributes
    ----------
    found : bool
        A point satisfying every constraint was found (False when infeasible).
    v : ndarray, shape (3,)
        The velocity (always finite and inside the box).
    multiplier : float
        Multiplier mu >= 0 of the CBF halfspace (stationarity
        ``v - v_des - mu a + nu_ub - nu_lb = 0``).
    duals : ndarray, shape (3,)
        Net box multipliers ``nu_lb - nu_ub`` per axis.
    active : tuple of str
        Active constraints: ``'cbf'``, ``'x+'``, ``'x-'``, ``'y+'``, ...
    solve_time_s : float
        Measured with ``time.perf_counter`` (diagnostic only; never fed back).
    clamped : bool
        Infeasible problem: ``v`` is the command closest to ``v_des`` reaching
        ``(1 - rel_tol)`` of the largest safe correction (module docstring).
    solver : str
    """

    found: bool
    v: np.ndarray
    multiplier: float
    duals: np.ndarray
    active: tuple[str, ...]
    solve_time_s: float
    clamped: bool = False
    solver: str = ""
    info: dict = field(default_factory=dict)

    def residuals(self, qp: QP) -> dict[str, float]:
        """Constraint, box, stationarity and complementarity residuals of ``v`` for ``qp``.

        Stationarity is the part of ``v - v_des - mu a`` that no valid
        (sign-correct) box multiplier can explain; it is 0 at the exact optimum
        of a feasible problem.
        """
        v = self.v
        a = -qp.G[0]
        b = -float(qp.h[0])
        v_des = -qp.q
        r = v - v_des - self.multiplier * a
        tol_bound = 1e-12
        at_ub = v >= qp.ub - tol_bound
        at_lb = v <= qp.lb + tol_bound
        unexplained = np.where(at_ub, np.maximum(r, 0.0), np.where(at_lb, np.maximum(-r, 0.0), np.abs(r)))
        slack = float(a @ v - b)
        return {
            "constraint": max(0.0, -slack),
            "box": float(max(0.0, np.max(v - qp.ub), np.max(qp.lb - v))),
            "stationarity": float(np.max(unexplained)),
            "complementarity": abs(self.multiplier * slack),
        }


def _active(v: np.ndarray, lb: float, ub: float, cbf: bool) -> tuple[str, ...]:
    out = ["cbf"] if cbf else []
    for axis, vi in zip("xyz", v, strict=True):
        if vi >= ub - 1e-12:
            out.append(axis + "+")
        elif vi <= lb + 1e-12:
            out.append(axis + "-")
    return tuple(out)


def solve_exact(
    a: np.ndarray, b: float, v_des: np.ndarray, v_max: float, rel_tol: float = REL_TOL,
) -> tuple[np.ndarray, float, bool]:
    """Closed-form minimiser of ``||v - v_des||^2`` s.t. ``a.v >= b``, ``|v|_inf <= v_max``.

    Parameters
    ----------
    a : ndarray, shape (3,)
    b : float
    v_des : ndarray, shape (3,)
        m/s.
    v_max : float
        m/s.
    rel_tol : float
        Infeasible problems are solved with ``b = (1 - rel_tol) v_max ||a||_1``.

    Returns
    -------
    v : ndarray, shape (3,)
    mu : float
        Multiplier of the halfspace (of the relaxed problem when infeasible).
    clamped : bool
        True when infeasible; then ``v`` is the point of the box closest to
        ``v_des`` with ``a.v >= (1 - rel_tol) max_box a.v``.
    """
    v0, v1, v2, mu, clamped = solve_exact_floats(
        float(a[0]), float(a[1]), float(a[2]), float(b), float(v_des[0]), float(v_des[1]), float(v_des[2]),
        float(v_max), rel_tol,
    )
    return np.array([v0, v1, v2]), mu, clamped


def solve_exact_floats(
    a0: float, a1: float, a2: float, b: float, d0: float, d1: float, d2: float, v_max: float,
    rel_tol: float = REL_TOL,
) -> tuple[float, float, float, float, bool]:
    """:func:`solve_exact` on Python floats (the control hot path: no arrays).

    Returns
    -------
    v0, v1, v2, mu, clamped
    """
    lo, hi = -v_max, v_max
    # g(mu) = a . clip(v_des + mu a): inlined below, it is evaluated at most 7 times
    c0 = lo if d0 < lo else hi if d0 > hi else d0
    c1 = lo if d1 < lo else hi if d1 > hi else d1
    c2 = lo if d2 < lo else hi if d2 > hi else d2
    g0 = a0 * c0 + a1 * c1 + a2 * c2
    if g0 >= b:
        return c0, c1, c2, 0.0, False
    sup = v_max * (abs(a0) + abs(a1) + abs(a2))
    clamped = sup < b
    if clamped:  # infeasible: the same problem with the largest reachable right-hand side
        b = (1.0 - rel_tol) * sup
        if g0 >= b:
            return c0, c1, c2, 0.0, True
    bps = []
    if a0 != 0.0:
        for bound in (lo, hi):
            m = (bound - d0) / a0
            if 0.0 < m < math.inf:  # a denormal a_i gives m = inf
                bps.append(m)
    if a1 != 0.0:
        for bound in (lo, hi):
            m = (bound - d1) / a1
            if 0.0 < m < math.inf:
                bps.append(m)
    if a2 != 0.0:
        for bound in (lo, hi):
            m = (bound - d2) / a2
            if 0.0 < m < math.inf:
                bps.append(m)
    if not bps:
        # only denormal components of a are left to move (their breakpoints overflow):
        # nothing reachable improves a.v, so keep the clipped v_des
        return c0, c1, c2, 0.0, True
    bps.sort()
    m_prev, g_prev = 0.0, g0
    mu = bps[-1]
    reached = False
    for m in bps:
        x0, x1, x2 = d0 + m * a0, d1 + m * a1, d2 + m * a2
        gm = (a0 * (lo if x0 < lo else hi if x0 > hi else x0)
              + a1 * (lo if x1 < lo else hi if x1 > hi else x1)
              + a2 * (lo if x2 < lo else hi if x2 > hi else x2))
        if gm >= b:
            mu = m_prev + (b - g_prev) * (m - m_prev) / (gm - g_prev)
            reached = True
            break
        m_prev, g_prev = m, gm
    x0, x1, x2 = d0 + mu * a0, d1 + mu * a1, d2 + mu * a2
    return (
        lo if x0 < lo else hi if x0 > hi else x0,
        lo if x1 < lo else hi if x1 > hi else x1,
        lo if x2 < lo else hi if x2 > hi else x2,
        mu,
        clamped or not reached,  # not reached: b = sup lost to rounding, all of a saturated
    )


def solve_exact_batch(
    a: np.ndarray, b: np.ndarray, v_des: np.ndarray, v_max: float, rel_tol: float = REL_TOL,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`solve_exact` for many instances at once (numpy, no Python loop).

    Parameters
    ----------
    a : ndarray, shape (N, 3)
    b : ndarray, shape (N,)
    v_des : ndarray, shape (N, 3)
    v_max : float
    rel_tol : float
        As in :func:`solve_exact`.

    Returns
    -------
    v : ndarray, shape (N, 3)
    mu : ndarray, shape (N,)
    clamped : ndarray, shape (N,), bool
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


class QPSolver(ABC):
    """A backend that solves the SA-CBF :class:`QP` (P must be the identity)."""

    name: str = ""

    @abstractmethod
    def solve(self, qp: QP) -> Solution:
        """Solve ``qp``; never raises on infeasibility (returns ``clamped=True``)."""

    def reset(self) -> None:  # noqa: B027 - optional hook
        """Drop warm-start state."""

    def clone(self) -> QPSolver:
        """A solver with this one's configuration and no warm-start state (one per arm)."""
        other = copy.copy(self)
        other.reset()
        return other

    def solve_cbf(
        self, grad_h: tuple[float, float, float], h_value: float, v_des: tuple[float, float, float], *,
        gamma: float, beta: float, v_max: float,
    ) -> tuple[tuple[float, float, float], float, bool]:
        """Solve the SA-CBF QP given by :func:`build_cbf_qp`'s arguments.

        Returns
        -------
        v : tuple of 3 floats
            m/s.
        multiplier : float
        clamped : bool
            Infeasible: ``v`` is the largest safe correction.
        """
        sol = self.solve(build_cbf_qp(
            np.array(grad_h), h_value, np.array(v_des), gamma=gamma, beta=beta, v_max=v_max,
        ))
        v = sol.v.tolist()
        return (v[0], v[1], v[2]), sol.multiplier, sol.clamped


class ExactSolver(QPSolver):
    """The closed-form solver (:func:`solve_exact`)."""

    name = "exact"

    def __init__(self, params: Params | None = None) -> None:
        self.rel_tol = params.sa_cbf.infeasible_rel_tol if params is not None else REL_TOL

    def solve_cbf(self, grad_h, h_value, v_des, *, gamma, beta, v_max):  # type: ignore[override]
        # the same numbers as solve(build_cbf_qp(...)): a = grad_h, b = -kappa
        kappa = gamma * h_value + beta * _cube(h_value)
        v0, v1, v2, mu, clamped = solve_exact_floats(
            grad_h[0], grad_h[1], grad_h[2], -kappa, v_des[0], v_des[1], v_des[2], float(v_max),
            self.rel_tol,
        )
        return (v0, v1, v2), mu, clamped

    def solve(self, qp: QP) -> Solution:
        t0 = time.perf_counter()
        a = -qp.G[0]
        b = -float(qp.h[0])
        v_des = -qp.q
        v_max = float(qp.ub[0])
        v, mu, clamped = solve_exact(a, b, v_des, v_max, self.rel_tol)
        dt = time.perf_counter() - t0
        duals = v - v_des - mu * a  # (3,) = nu_lb - nu_ub
        return Solution(
            found=not clamped, v=v, multiplier=mu, duals=duals,
            active=_active(v, -v_max, v_max, mu > 0.0), solve_time_s=dt, clamped=clamped,
            solver=self.name,
        )


class OSQPSolver(QPSolver):
    """OSQP, set up once and then updated and warm-started every step.

    The constraint matrix ``A = [a'; I]`` keeps a fixed sparsity pattern (built
    from an all-ones first row) so ``update(Ax=...)`` works for any gradient.
    Tolerances ``eps_abs = eps_rel = params.sa_cbf.osqp_eps`` with polishing:
    OSQP's defaults violate the CBF constraint by ~1e-3 (shared/NOTES.md).
    If OSQP does not report "solved" (e.g. primal infeasible), the exact
    solver's answer is returned instead (for an infeasible problem, the same
    relaxed-problem fallback as :class:`ExactSolver`), flagged in ``info['fallback']``.
    """

    name = "osqp"

    def __init__(self, params: Params | None = None) -> None:
        import osqp
        import scipy.sparse as sp

        self._osqp = osqp
        self._sp = sp
        self.eps = params.sa_cbf.osqp_eps if params is not None else SACBFParams().osqp_eps
        self.rel_tol = params.sa_cbf.infeasible_rel_tol if params is not None else REL_TOL
        self._model = None
        self._shape_v_max: float | None = None
        self._inf = 1e30

    def reset(self) -> None:
        self._model = None

    def _setup(self, qp: QP) -> None:
        sp = self._sp
        a = -qp.G[0]
        pattern = np.vstack([np.ones((1, 3)), np.eye(3)])  # (4, 3), fixed sparsity
        A = sp.csc_matrix(pattern)
        A.data[:] = self._ax(a)
        P = sp.triu(sp.csc_matrix(np.asarray(qp.P, dtype=np.float64)), format="csc")
        m = self._osqp.OSQP()
        m.setup(
            P, np.asarray(qp.q, dtype=np.float64), A, self._l(qp), self._u(qp),
            eps_abs=self.eps, eps_rel=self.eps, polishing=True, verbose=False,
            warm_starting=True,
        )
        self._model = m

    @staticmethod
    def _ax(a: np.ndarray) -> np.ndarray:
        # CSC data order: column j holds rows (0, j + 1)
        return np.array([a[0], 1.0, a[1], 1.0, a[2], 1.0])

    def _l(self, qp: QP) -> np.ndarray:
        return np.concatenate([-qp.h, qp.lb])

    def _u(self, qp: QP) -> np.ndarray:
        return np.concatenate([[self._inf], qp.ub])

    def solve(self, qp: QP) -> Solution:
        t0 = time.perf_counter()
        a = -qp.G[0]
        if self._model is None:
            self._setup(qp)
        else:
            self._model.update(q=np.asarray(qp.q, dtype=np.float64), l=self._l(qp), u=self._u(qp), Ax=self._ax(a))
        res = self._model.solve(raise_error=False)
        dt = time.perf_counter() - t0
        v_max = float(qp.ub[0])
        status = str(res.info.status)
        x = None if res.x is None else np.asarray(res.x, dtype=np.float64)
        if status != "solved" or x is None or not np.all(np.isfinite(x)):
            # primal infeasible: the relaxed problem's closed-form answer (module docstring)
            v, mu, clamped = solve_exact(a, -float(qp.h[0]), -qp.q, v_max, self.rel_tol)
            return Solution(
                found=not clamped, v=v, multiplier=mu, duals=v + qp.q - mu * a,
                active=_active(v, -v_max, v_max, mu > 0.0), solve_time_s=time.perf_counter() - t0,
                clamped=clamped, solver=self.name, info={"status": status, "fallback": True},
            )
        y = np.asarray(res.y, dtype=np.float64)
        mu = max(0.0, -float(y[0]))
        v = np.clip(x, qp.lb, qp.ub)  # OSQP's box residual is within eps; keep the box exact
        return Solution(
            found=True, v=v, multiplier=mu, duals=-y[1:4],
            active=_active(v, -v_max, v_max, mu > 0.0), solve_time_s=dt, solver=self.name,
            info={"status": status, "iterations": float(res.info.iter)},
        )


# --------------------------------------------------------------------------- registry
SOLVERS: Registry[QPSolver] = Registry("QP solver")  # factory(params: Params | None) -> QPSolver; add with SOLVERS.register
SOLVERS.register("exact", ExactSolver)
SOLVERS.register("osqp", OSQPSolver, requires="osqp", install="pip install osqp")


def available_solvers() -> list[str]:
    """Names of the registered solvers whose dependencies import."""
    return SOLVERS.available()


def make_solver(name: str, params: Params | None = None) -> QPSolver:
    """Instantiate a registered solver (:meth:`assistdlo.registry.Registry.make`).

    Raises
    ------
    InputError
        Unknown name (the message lists the registered ones).
    BackendUnavailable
        The backend's package is not installed (the message says how to install it).
    """
    return SOLVERS.make(name, params)


def _cube(h: float) -> float:
    """``h**3``, but +-inf instead of OverflowError for absurd |h| (an absurd robot height)."""
    h = float(h)
    return h**3 if abs(h) < 1e100 else math.copysign(math.inf, h)


@contextlib.contextmanager
def suppress_native_stdout() -> Iterator[None]:
    """Silence writes to file descriptor 1 from C code inside the block.

    OSQP's C library prints "Polishing not needed" even with ``verbose=False``.
    Not used on the control path (``dup2`` costs microseconds and is process-wide);
    for tests and benchmarks that solve many QPs.
    """
    sys.stdout.flush()
    fd = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(fd, 1)
            os.close(fd)
