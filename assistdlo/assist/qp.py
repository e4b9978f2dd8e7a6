"""The SA-CBF quadratic program and its solvers.

The problem (paper: "Control Barrier Function Based Shared Autonomy")::

    v* = argmin_v ||v - v_des||^2
         s.t.  grad_h . v + kappa(h) >= 0,   kappa(h) = gamma h + beta h^3
               |v|_inf <= v_max

:func:`build_cbf_qp` builds the problem (a :class:`QP`: ``a = grad_h``,
``b = -kappa(h)``, with the standard form ``min 1/2 v'Pv + q'v  s.t.  G v <= h,
lb <= v <= ub`` as mink's :class:`Objective` and :class:`Constraint`), apart
from the solve; every backend solves that one problem (``solver.solve(qp)``),
the control step included, and returns a :class:`Solution` that reports its
own residuals. Backends come from one registry (:data:`SOLVERS`,
:func:`make_solver`): ``"exact"`` (default) and ``"osqp"``.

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
from typing import NamedTuple

import numpy as np

from assistdlo.assist.params import SACBFParams
from assistdlo.registry import Registry

__all__ = [
    "QP",
    "SOLVERS",
    "Constraint",
    "ExactSolver",
    "OSQPSolver",
    "Objective",
    "QPSolver",
    "Solution",
    "available_solvers",
    "build_cbf_qp",
    "make_solver",
    "suppress_native_stdout",
]


class Objective(NamedTuple):
    """``1/2 v' H v + c' v`` (mink's ``Objective``)."""

    H: np.ndarray  # (3, 3)
    c: np.ndarray  # (3,)


class Constraint(NamedTuple):
    """``G v <= h`` (mink's ``Constraint``)."""

    G: np.ndarray  # (m, 3)
    h: np.ndarray  # (m,)


class QP:
    """The SA-CBF QP: ``min ||v - v_des||^2`` s.t. ``a.v >= b`` and ``|v|_inf <= v_max``.

    Held as the Python floats that define it (what :class:`ExactSolver` works
    on; an array argument is converted with ``tolist``); the standard form ``min 1/2 v'Pv + q'v  s.t.  G v <= h,  lb <= v <= ub``
    (P = I, q = -v_des, G = -a, h = -b, lb = -ub = -v_max) is built on request by
    :attr:`objective`, :attr:`constraint` and :attr:`P` ... :attr:`ub`, for
    generic solvers (OSQP) and for inspection. Problems are immutable.

    Parameters
    ----------
    a : sequence of 3 floats
        Halfspace normal, dimensionless (the barrier gradient ``dh/dx``).
    b : float
        Halfspace offset, m/s (``-kappa(h)``).
    v_des_m_per_s : sequence of 3 floats
        Desired velocity.
    v_max_m_per_s : float
        Per-axis speed cap (> 0).
    """

    __slots__ = ("a", "b", "v_des_m_per_s", "v_max_m_per_s")

    def __init__(self, a, b: float, v_des_m_per_s, v_max_m_per_s: float) -> None:
        # exactly 3 numbers each; arrays become Python floats (numpy scalars would warn on an overflow to inf)
        a0, a1, a2 = a.tolist() if isinstance(a, np.ndarray) else a
        d0, d1, d2 = v_des_m_per_s.tolist() if isinstance(v_des_m_per_s, np.ndarray) else v_des_m_per_s
        self.a: tuple[float, float, float] = (a0, a1, a2)
        self.b = float(b)
        self.v_des_m_per_s: tuple[float, float, float] = (d0, d1, d2)
        self.v_max_m_per_s = float(v_max_m_per_s)

    def __repr__(self) -> str:
        return f"QP(a={self.a}, b={self.b}, v_des_m_per_s={self.v_des_m_per_s}, v_max_m_per_s={self.v_max_m_per_s})"

    @property
    def objective(self) -> Objective:
        """``||v - v_des||^2 / 2 + const`` as ``Objective(H = I, c = -v_des)``."""
        return Objective(np.eye(3), -np.array(self.v_des_m_per_s))

    @property
    def constraint(self) -> Constraint:
        """The CBF halfspace as ``Constraint(G = -a (1, 3), h = -b (1,))``."""
        return Constraint(-np.array([self.a]), np.array([-self.b]))

    @property
    def P(self) -> np.ndarray:  # (3, 3)
        return self.objective.H

    @property
    def q(self) -> np.ndarray:  # (3,)
        return self.objective.c

    @property
    def G(self) -> np.ndarray:  # (1, 3)
        return self.constraint.G

    @property
    def h(self) -> np.ndarray:  # (1,)
        return self.constraint.h

    @property
    def lb(self) -> np.ndarray:  # (3,)
        return np.full(3, -self.v_max_m_per_s)

    @property
    def ub(self) -> np.ndarray:  # (3,)
        return np.full(3, self.v_max_m_per_s)

    def relaxed(self, rel_tol: float) -> QP:
        """The same problem with ``b = (1 - rel_tol) sup_box a.v`` (the infeasible fallback, module docstring)."""
        a0, a1, a2 = self.a
        return QP(self.a, (1.0 - rel_tol) * self.v_max_m_per_s * (abs(a0) + abs(a1) + abs(a2)),
                  self.v_des_m_per_s, self.v_max_m_per_s)


def build_cbf_qp(grad_h, h_value: float, v_des, *, gamma: float, beta: float, v_max: float) -> QP:
    """Assemble the SA-CBF QP: ``a = grad_h``, ``b = -kappa(h)``, ``kappa(h) = gamma h + beta h^3``.

    Parameters
    ----------
    grad_h : sequence of 3 floats (or ndarray, shape (3,))
        Barrier gradient at the current position, dimensionless.
    h_value : float
        Barrier value, metres.
    v_des : sequence of 3 floats (or ndarray, shape (3,))
        Desired velocity, m/s.
    gamma, beta : float
        kappa(h) = gamma h + beta h^3 (1/s and 1/(s m^2)).
    v_max : float
        Per-axis speed cap, m/s.
    """
    h = float(h_value)
    h3 = h**3 if abs(h) < 1e100 else math.copysign(math.inf, h)  # +-inf, not OverflowError, for an absurd h
    return QP(grad_h, -(gamma * h + beta * h3), v_des, v_max)


class Solution:
    """Result of one QP solve, able to check itself against its problem (as qpsolvers' ``Solution``).

    Attributes
    ----------
    problem : QP
        The problem solved.
    v : tuple of 3 floats
        The velocity, m/s (always finite and inside the box).
    multiplier : float
        Multiplier mu >= 0 of the CBF halfspace (stationarity
        ``v - v_des - mu a + nu_ub - nu_lb = 0``).
    clamped : bool
        Infeasible problem: ``v`` is the command closest to ``v_des`` reaching
        ``(1 - rel_tol)`` of the largest safe correction (module docstring).
    solver : str
    solve_time_s : float or None
        Measured with ``time.perf_counter`` (diagnostic only; never fed back);
        None for :class:`ExactSolver`, which is not timed (a closed form of at
        most 7 evaluations: well under a microsecond, less than the timing).
    info : dict
        Backend details (OSQP: ``status``, ``iterations`` or ``fallback``).
    """

    __slots__ = ("_duals", "clamped", "info", "multiplier", "problem", "solve_time_s", "solver", "v")

    def __init__(self, problem: QP, v: tuple[float, float, float], multiplier: float, clamped: bool,
                 solver: str, solve_time_s: float | None, info: dict | None = None,
                 duals: np.ndarray | None = None) -> None:
        self.problem = problem
        self.v = v
        self.multiplier = multiplier
        self.clamped = clamped
        self.solver = solver
        self.solve_time_s = solve_time_s
        self.info = {} if info is None else info
        self._duals = duals

    @property
    def found(self) -> bool:
        """A point satisfying every constraint was found (False when infeasible)."""
        return not self.clamped

    @property
    def duals(self) -> np.ndarray:
        """Net box multipliers ``nu_lb - nu_ub`` per axis, shape (3,)."""
        if self._duals is not None:
            return self._duals
        p = self.problem
        return np.array(self.v) - np.array(p.v_des_m_per_s) - self.multiplier * np.array(p.a)

    @property
    def active(self) -> tuple[str, ...]:
        """Active constraints: ``'cbf'``, ``'x+'``, ``'x-'``, ``'y+'``, ..."""
        v_max = self.problem.v_max_m_per_s
        out = ["cbf"] if self.multiplier > 0.0 else []
        for axis, vi in zip("xyz", self.v, strict=True):
            if vi >= v_max - 1e-12:
                out.append(axis + "+")
            elif vi <= -v_max + 1e-12:
                out.append(axis + "-")
        return tuple(out)

    def residuals(self, problem: QP | None = None) -> dict[str, float]:
        """Constraint, box, stationarity and complementarity residuals of ``v`` (for :attr:`problem` by default).

        Stationarity is the part of ``v - v_des - mu a`` that no valid
        (sign-correct) box multiplier can explain; it is 0 at the exact optimum
        of a feasible problem. An infeasible problem's answer is optimal for
        ``problem.relaxed(rel_tol)``.
        """
        p = self.problem if problem is None else problem
        v = np.array(self.v)
        a = np.array(p.a)
        r = v - np.array(p.v_des_m_per_s) - self.multiplier * a
        tol_bound = 1e-12
        at_ub = v >= p.v_max_m_per_s - tol_bound
        at_lb = v <= -p.v_max_m_per_s + tol_bound
        unexplained = np.where(at_ub, np.maximum(r, 0.0), np.where(at_lb, np.maximum(-r, 0.0), np.abs(r)))
        slack = float(a @ v - p.b)
        return {
            "constraint": max(0.0, -slack),
            "box": float(max(0.0, np.max(np.abs(v)) - p.v_max_m_per_s)),
            "stationarity": float(np.max(unexplained)),
            "complementarity": abs(self.multiplier * slack),
        }

    def is_optimal(self, tol: float, problem: QP | None = None) -> bool:
        """Every residual is at most ``tol`` (for :attr:`problem`, or the relaxed one when clamped)."""
        return max(self.residuals(problem).values()) <= tol


class QPSolver(ABC):
    """A backend that solves the SA-CBF :class:`QP`."""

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


class ExactSolver(QPSolver):
    """The closed-form solver (module docstring), on Python floats: the control hot path.

    Parameters
    ----------
    rel_tol : float
        Infeasible problems are solved with ``b = (1 - rel_tol) v_max ||a||_1``
        (``sa_cbf.infeasible_rel_tol``).
    """

    name = "exact"

    def __init__(self, rel_tol: float) -> None:
        self.rel_tol = rel_tol

    @classmethod
    def from_params(cls, sa_cbf: SACBFParams) -> ExactSolver:
        """The solver configured by the ``sa_cbf`` section."""
        return cls(sa_cbf.infeasible_rel_tol)

    def solve(self, qp: QP) -> Solution:
        a0, a1, a2 = qp.a
        d0, d1, d2 = qp.v_des_m_per_s
        b = qp.b
        v_max = qp.v_max_m_per_s
        lo, hi = -v_max, v_max
        # g(mu) = a . clip(v_des + mu a): inlined below, it is evaluated at most 7 times
        c0 = lo if d0 < lo else hi if d0 > hi else d0
        c1 = lo if d1 < lo else hi if d1 > hi else d1
        c2 = lo if d2 < lo else hi if d2 > hi else d2
        g0 = a0 * c0 + a1 * c1 + a2 * c2
        if g0 >= b:
            return Solution(qp, (c0, c1, c2), 0.0, False, "exact", None)
        sup = v_max * (abs(a0) + abs(a1) + abs(a2))
        clamped = sup < b
        if clamped:  # infeasible: the same problem with the largest reachable right-hand side
            b = (1.0 - self.rel_tol) * sup
            if g0 >= b:
                return Solution(qp, (c0, c1, c2), 0.0, True, "exact", None)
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
            return Solution(qp, (c0, c1, c2), 0.0, True, "exact", None)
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
        v = (lo if x0 < lo else hi if x0 > hi else x0,
             lo if x1 < lo else hi if x1 > hi else x1,
             lo if x2 < lo else hi if x2 > hi else x2)
        # not reached: b = sup lost to rounding, all of a saturated
        return Solution(qp, v, mu, clamped or not reached, "exact", None)


class OSQPSolver(QPSolver):
    """OSQP, set up once and then updated and warm-started every step.

    The constraint matrix ``A = [a'; I]`` keeps a fixed sparsity pattern (built
    from an all-ones first row) so ``update(Ax=...)`` works for any gradient.
    If OSQP does not report "solved" (e.g. primal infeasible), the exact
    solver's answer is returned instead (for an infeasible problem, the same
    relaxed-problem fallback as :class:`ExactSolver`), flagged in ``info['fallback']``.

    Parameters
    ----------
    eps : float
        ``eps_abs = eps_rel``, with polishing (``sa_cbf.osqp_eps``). Why tight:
        OSQP 1.1.3 with its default tolerances (1e-3) violated the CBF
        constraint by up to 1.1e-3 m/s and differed from the exact solution by
        up to 1e-2 m/s; with ``eps <= 1e-6`` and polishing it agreed to 7e-7 at
        about 40 us per warm-started solve (measured on this project's machine;
        ``tests/test_assist_qp.py`` checks the agreement on 10 000 instances).
    rel_tol : float
        As in :class:`ExactSolver` (``sa_cbf.infeasible_rel_tol``).
    """

    name = "osqp"

    def __init__(self, eps: float, rel_tol: float) -> None:
        import osqp
        import scipy.sparse as sp

        self._osqp = osqp
        self._sp = sp
        self.eps = eps
        self.rel_tol = rel_tol
        self._exact = ExactSolver(rel_tol)
        self._model = None
        self._inf = 1e30

    @classmethod
    def from_params(cls, sa_cbf: SACBFParams) -> OSQPSolver:
        """The solver configured by the ``sa_cbf`` section."""
        return cls(sa_cbf.osqp_eps, sa_cbf.infeasible_rel_tol)

    def reset(self) -> None:
        self._model = None

    def _setup(self, q: np.ndarray, ax: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> None:
        sp = self._sp
        pattern = np.vstack([np.ones((1, 3)), np.eye(3)])  # (4, 3), fixed sparsity
        A = sp.csc_matrix(pattern)
        A.data[:] = ax
        P = sp.triu(sp.csc_matrix(np.eye(3)), format="csc")
        m = self._osqp.OSQP()
        m.setup(
            P, q, A, lower, upper,
            eps_abs=self.eps, eps_rel=self.eps, polishing=True, verbose=False,
            warm_starting=True,
        )
        self._model = m

    def solve(self, qp: QP) -> Solution:
        t0 = time.perf_counter()
        a = qp.a
        ax = np.array([a[0], 1.0, a[1], 1.0, a[2], 1.0])  # CSC data order: column j holds rows (0, j + 1)
        q = qp.objective.c
        lower = np.concatenate([-qp.constraint.h, qp.lb])
        upper = np.concatenate([[self._inf], qp.ub])
        if self._model is None:
            self._setup(q, ax, lower, upper)
        else:
            self._model.update(q=q, l=lower, u=upper, Ax=ax)
        res = self._model.solve(raise_error=False)
        dt = time.perf_counter() - t0
        status = str(res.info.status)
        x = None if res.x is None else np.asarray(res.x, dtype=np.float64)
        if status != "solved" or x is None or not np.all(np.isfinite(x)):
            # primal infeasible: the relaxed problem's closed-form answer (module docstring)
            sol = self._exact.solve(qp)
            return Solution(qp, sol.v, sol.multiplier, sol.clamped, self.name, time.perf_counter() - t0,
                            info={"status": status, "fallback": True})
        y = np.asarray(res.y, dtype=np.float64)
        mu = max(0.0, -float(y[0]))
        v = np.clip(x, qp.lb, qp.ub).tolist()  # OSQP's box residual is within eps; keep the box exact
        return Solution(qp, (v[0], v[1], v[2]), mu, False, self.name, dt,
                        info={"status": status, "iterations": float(res.info.iter)}, duals=-y[1:4])


# --------------------------------------------------------------------------- registry
SOLVERS: Registry[QPSolver] = Registry("QP solver")  # factory(sa_cbf: SACBFParams) -> QPSolver
SOLVERS.register("exact", ExactSolver.from_params)
SOLVERS.register("osqp", OSQPSolver.from_params, requires="osqp", install="pip install osqp")


def available_solvers() -> list[str]:
    """Names of the registered solvers whose dependencies import."""
    return SOLVERS.available()


def make_solver(name: str, sa_cbf: SACBFParams) -> QPSolver:
    """Instantiate a registered solver configured by the ``sa_cbf`` section.

    Raises
    ------
    InputError
        Unknown name (the message lists the registered ones).
    BackendUnavailable
        The backend's package is not installed (the message says how to install it).
    """
    return SOLVERS.make(name, sa_cbf)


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
