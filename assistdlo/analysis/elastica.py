"""Heavy elastica: a clamped cantilever bending under its own weight.

The rope leaves the clamp horizontally; ``theta(s)`` is the tangent angle
below the horizontal at normalised arc length ``s = arc / L_free`` in [0, 1].
Moment balance about a section gives the boundary value problem (Bickley 1934)::

    theta'' + K (1 - s) cos(theta) = 0,   theta(0) = 0,   theta'(1) = 0,
    K = lambda g L_free^3 / EI.

We integrate alongside it ``q(s) = int_0^s (1 - cos theta)`` (so that the
normalised horizontal projection ``b/L = 1 - q(1)`` keeps full relative
precision when the rope is nearly straight) and the drop ``int_0^s sin theta``.
The state is scaled with ``c = K / (1 + K)`` (theta / c, theta' / c,
q / (c^2 / 112), drop / (c / 8), the small-K limits), which keeps every
component of order one from K = 1e-3 (theta ~ K / 6) to K = 1e4 (theta ~ pi/2),
so the solver's mixed tolerance means relative accuracy at both ends.

Two independent solvers: :func:`solve_elastica` (``scipy.integrate.solve_bvp``
collocation, seeded by continuation) and :func:`shoot_elastica` (``solve_ivp``
plus ``brentq`` on the unknown clamp curvature). The lookup table over K is in
:mod:`assistdlo.analysis.elastica_table`, the inverse (ratio -> K -> EI) in
:mod:`assistdlo.analysis.calibration`.

>>> from assistdlo.analysis.elastica import solve_elastica
>>> sol = solve_elastica(0.01)
>>> round(sol.tip_angle_rad / (0.01 / 6), 4)   # small K: tip angle K / 6
1.0
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_bvp, solve_ivp
from scipy.optimize import brentq

from assistdlo.analysis.params import ElasticaParams
from assistdlo.errors import InputError, SolverError

__all__ = ["TABLE_VERSION", "ElasticaSolution", "shoot_elastica", "solve_elastica"]

#: Bump when the table's content or layout changes (part of the disk-cache key).
TABLE_VERSION = 2
_N_STATE = 4  # u = theta / c, u', q / (c^2 Q), drop / (c D)
_Q, _D = 1.0 / 112.0, 1.0 / 8.0  # small-K limits of q / K^2 and drop / K: O(1) scaled state


def _scale(K: float) -> float:
    """State scale ``c = K / (1 + K)``: theta / c stays of order one for every K."""
    return K / (1.0 + K)


def _rhs(s: np.ndarray, y: np.ndarray, K: float, c: float) -> np.ndarray:
    """Scaled ODE right-hand side; ``y`` is (4, n) = (u, u', q / (c^2 Q), drop / (c D))."""
    th = c * y[0]
    half = np.sin(0.5 * th) / c
    return np.vstack(
        [y[1], -(K / c) * (1.0 - s) * np.cos(th), 2.0 * half * half / _Q, np.sin(th) / (c * _D)]
    )


def _jac(s: np.ndarray, y: np.ndarray, K: float, c: float) -> np.ndarray:
    """d rhs / d y, shape (4, 4, n)."""
    th = c * y[0]
    J = np.zeros((_N_STATE, _N_STATE, np.size(s)))
    J[0, 1] = 1.0
    J[1, 0] = K * (1.0 - s) * np.sin(th)
    J[2, 0] = np.sin(th) / (c * _Q)
    J[3, 0] = np.cos(th) / _D
    return J


def _bc(ya: np.ndarray, yb: np.ndarray) -> np.ndarray:
    """theta(0) = 0, q(0) = 0, drop(0) = 0 at the clamp; theta'(1) = 0 at the free end."""
    return np.array([ya[0], yb[1], ya[2], ya[3]])


_BC_JAC_A = np.array([[1.0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])
_BC_JAC_B = np.array([[0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]])


def _linear_guess(K: float, s: np.ndarray) -> np.ndarray:
    """Small-deflection solution theta = K (1 - (1 - s)^3) / 6 in scaled form, (4, n)."""
    c = _scale(K)
    th = K * (1.0 - (1.0 - s) ** 3) / 6.0
    dth = K * (1.0 - s) ** 2 / 2.0
    drop = K / 6.0 * (s + ((1.0 - s) ** 4 - 1.0) / 4.0)
    q = 0.5 * np.cumsum(np.r_[0, np.diff(s)] * th**2)
    return np.vstack([th / c, dth / c, q / (c * c * _Q), drop / (c * _D)])


@dataclass(frozen=True)
class ElasticaSolution:
    """One solved cantilever, normalised by L_free.

    Attributes
    ----------
    K : float
        Gravity-loading parameter lambda g L_free^3 / EI (-).
    one_minus_b : float
        1 - b/L = int_0^1 (1 - cos theta) ds, without cancellation (-).
    drop : float
        Tip drop below the clamp / L_free = int_0^1 sin theta ds (-).
    tip_angle_rad : float
        theta(1), below the horizontal (rad).
    method : str
        ``"bvp"`` or ``"shooting"``.
    """

    K: float
    one_minus_b: float
    drop: float
    tip_angle_rad: float
    clamp_curvature: float
    method: str
    _state: object = field(repr=False, compare=False)  # callable s -> scaled state (4, n)
    _rms: object = field(default=None, repr=False, compare=False)  # solve_bvp residuals (n - 1,)

    @property
    def b_over_L(self) -> float:
        """Normalised horizontal projection b_proj / L_free (-)."""
        return 1.0 - self.one_minus_b

    def state(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """theta(s) (rad) and theta'(s) (rad per unit s), each (n,)."""
        y = np.asarray(self._state(np.asarray(s, dtype=float)))
        c = _scale(self.K)
        return c * y[0], c * y[1]

    def theta_second(self, s: np.ndarray) -> np.ndarray:
        """theta''(s) of the BVP's collocation polynomial (for residual checks), (n,).

        For a shooting solution this is the ODE right-hand side itself.
        """
        s = np.asarray(s, dtype=float)
        c = _scale(self.K)
        if hasattr(self._state, "derivative"):
            return c * np.asarray(self._state(s, 1))[1]
        return c * _rhs(s, np.asarray(self._state(s)), self.K, c)[1]

    def shape(self, n: int = 101) -> tuple[np.ndarray, np.ndarray]:
        """Centreline ``x(s), y(s)`` / L_free on n equally spaced s, each (n,).

        Clamp at the origin, x horizontal away from the clamp, y up (so y <= 0).
        """
        s = np.linspace(0.0, 1.0, n)
        y = np.asarray(self._state(s))
        c = _scale(self.K)
        return s - c * c * _Q * y[2], -c * _D * y[3]


def _from_bvp(K: float, res) -> ElasticaSolution:
    c = _scale(K)
    yb = res.sol(1.0)
    return ElasticaSolution(
        K=float(K),
        one_minus_b=float(c * c * _Q * yb[2]),
        drop=float(c * _D * yb[3]),
        tip_angle_rad=float(c * yb[0]),
        clamp_curvature=float(c * res.sol(0.0)[1]),
        method="bvp",
        _state=res.sol,
        _rms=res.rms_residuals,
    )


def _check_k(K: float) -> float:
    K = float(K)
    if not np.isfinite(K) or K <= 0:
        raise InputError(f"K must be a positive finite number (lambda g L_free^3 / EI), got {K!r}")
    return K


def _bvp(K: float, s: np.ndarray, y: np.ndarray, params: ElasticaParams):
    c = _scale(K)
    return solve_bvp(
        lambda x, z: _rhs(x, z, K, c),
        _bc,
        s,
        y,
        fun_jac=lambda x, z: _jac(x, z, K, c),
        bc_jac=lambda ya, yb: (_BC_JAC_A, _BC_JAC_B),
        tol=params.bvp_tol,
        max_nodes=params.bvp_max_nodes,
    )


def solve_elastica(
    K: float,
    params: ElasticaParams | None = None,
    guess: tuple[np.ndarray, np.ndarray] | None = None,
) -> ElasticaSolution:
    """Solve the heavy elastica at one K with ``solve_bvp``.

    Parameters
    ----------
    K : float
        Gravity-loading parameter (> 0).
    params : ElasticaParams, optional
    guess : (s (m,), state (4, m)), optional
        Initial mesh and scaled state, e.g. a neighbouring solution
        (:meth:`ElasticaTable.guess`). Without one, the solution is continued
        from the small-deflection solution over log-spaced K.
    """
    K = _check_k(K)
    params = params or ElasticaParams()
    if guess is None:
        k0 = min(K, params.k_min)
        steps = max(1, int(np.ceil(np.log10(K / k0) * params.continuation_per_decade)))
        sol = None
        for k in np.geomspace(k0, K, steps + 1) if K > k0 else [K]:
            sol = _continue(k, sol, params)
        return sol
    res = _bvp(K, guess[0], guess[1], params)
    if res.status != 0:  # a poor guess: fall back to continuation from small K
        return solve_elastica(K, params)
    return _from_bvp(K, res)


def _continue(K: float, prev: ElasticaSolution | None, params: ElasticaParams) -> ElasticaSolution:
    """Solve at K from the previous continuation step (or the linear solution)."""
    if prev is None:
        s = np.linspace(0.0, 1.0, params.guess_nodes) ** 2
        res = _bvp(K, s, _linear_guess(K, s), params)
    else:
        s = prev._state.x
        if prev._rms is not None:
            # Split ahead of time the intervals that were close to the tolerance:
            # the next K would refine them anyway, at the cost of a second Newton solve.
            hot = np.flatnonzero(prev._rms > params.bvp_presplit * params.bvp_tol)
            s = np.sort(np.r_[s, 0.5 * (s[hot] + s[hot + 1])])
        res = _bvp(K, s, prev._state(s), params)
    if res.status != 0 and prev is not None:
        # Halve the continuation step in log K until it converges.
        mid = float(np.sqrt(prev.K * K))
        if mid / prev.K < 1.0 + 1e-6:
            raise SolverError(f"heavy elastica: solve_bvp failed at K={K:.6g}: {res.message}")
        return _continue(K, _continue(mid, prev, params), params)
    if res.status != 0:
        raise SolverError(f"heavy elastica: solve_bvp failed at K={K:.6g}: {res.message}")
    return _from_bvp(K, res)


def shoot_elastica(K: float, params: ElasticaParams | None = None) -> ElasticaSolution:
    """Solve the heavy elastica at one K by shooting on the clamp curvature.

    theta'(0) = int_0^1 K (1 - s) cos(theta) ds lies in (0, K/2], so the end
    curvature theta'(1) changes sign on that bracket and ``brentq`` finds it.
    Well conditioned up to K of about 100; beyond, prefer :func:`solve_elastica`.
    """
    K = _check_k(K)
    params = params or ElasticaParams()
    c = _scale(K)

    def run(p: float, dense: bool = False, events=None):
        return solve_ivp(
            _rhs,
            (0.0, 1.0),
            [0.0, p, 0.0, 0.0],
            method="DOP853",
            args=(K, c),
            rtol=params.shoot_rtol,
            atol=params.shoot_rtol * 1e-2,
            dense_output=dense,
            events=events,
            vectorized=True,
        )

    def curls_back(s, y, *_):  # theta' = 0 before the end: too little clamp curvature
        return y[1]

    def past_vertical(s, y, *_):  # theta = pi/2: too much clamp curvature
        return c * y[0] - 0.5 * np.pi

    curls_back.terminal = past_vertical.terminal = True
    curls_back.direction, past_vertical.direction = -1.0, 1.0

    def end_slope(p: float) -> float:
        res = run(p, events=(curls_back, past_vertical))
        if res.t_events[0].size:  # negative, -> 0 as the turning point reaches s = 1
            return -(1.0 - float(res.t_events[0][0]))
        if res.t_events[1].size:
            return hi
        return float(res.y[1, -1])

    # The physical solution has 0 <= theta <= pi/2 and theta'(0) in (0, K/2].
    hi = K / (2.0 * c)
    try:
        p = brentq(end_slope, 0.0, hi, xtol=params.shoot_rtol * hi, rtol=4 * np.finfo(float).eps)
    except ValueError as err:
        raise SolverError(f"heavy elastica: shooting found no bracket at K={K:.6g}: {err}") from err
    res = run(p, dense=True)
    y1 = res.y[:, -1]
    return ElasticaSolution(
        K=K,
        one_minus_b=float(c * c * _Q * y1[2]),
        drop=float(c * _D * y1[3]),
        tip_angle_rad=float(c * y1[0]),
        clamp_curvature=float(c * p),
        method="shooting",
        _state=res.sol,
    )
