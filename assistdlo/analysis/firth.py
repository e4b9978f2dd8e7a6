"""Firth's penalised logistic regression (bias-reduced, finite under separation).

Maximises the penalised log-likelihood (Firth 1993; Heinze & Schemper 2002)::

    l*(b) = sum_i [y_i eta_i - log(1 + exp(eta_i))] + 0.5 log det(X' W X),   eta = X b,
    W = diag(pi (1 - pi)),  pi = 1 / (1 + exp(-eta))

by Newton steps on the modified score ``U*(b) = X' (y - pi + h (1/2 - pi))``, ``h``
the diagonal of the hat matrix ``W^1/2 X (X'WX)^-1 X' W^1/2``, with step halving on
``l*``. Tests of a linear hypothesis use the penalised likelihood ratio (as R's
``logistf``): maximise the *same* ``l*`` (penalty from the full design) over the
parameters that satisfy the hypothesis, ``beta = T gamma``, and compare.
Observations are treated as independent (no clustering).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import expit
from scipy.stats import chi2

from assistdlo.errors import InputError, SolverError

__all__ = ["FirthResult", "firth_logit", "firth_lrt", "penalised_loglik"]


@dataclass(frozen=True)
class FirthResult:
    """A Firth fit: ``beta`` (p,), ``cov`` (p, p) = (X'WX)^-1 at ``beta``, ``loglik`` = l*(beta)."""

    beta: np.ndarray
    cov: np.ndarray
    loglik: float
    n_iter: int
    converged: bool

    @property
    def bse(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov))


def penalised_loglik(beta: np.ndarray, X: np.ndarray, y: np.ndarray) -> float:
    """Firth's penalised log-likelihood ``l*(beta)`` for design ``X`` (n, p) and 0/1 ``y`` (n,)."""
    eta = X @ beta
    pi = expit(eta)
    w = pi * (1.0 - pi)
    sign, logdet = np.linalg.slogdet(X.T @ (w[:, None] * X))
    if sign <= 0:
        return -np.inf
    return float(np.sum(y * eta - np.logaddexp(0.0, eta)) + 0.5 * logdet)


def firth_logit(X: np.ndarray, y: np.ndarray, max_iter: int = 100, tol: float = 1e-10,
                max_halvings: int = 30, T: np.ndarray | None = None) -> FirthResult:
    """Fit Firth's logistic regression.

    Parameters
    ----------
    X : ndarray, shape (n, p)
        Design matrix of full column rank (include the intercept column yourself).
    y : ndarray, shape (n,)
        0/1 outcomes.
    T : ndarray, shape (p, q), optional
        Constrained fit: ``beta = T @ gamma``; ``l*`` keeps the penalty of the full
        design (profile penalised likelihood). The result's ``beta`` is the full (p,).

    Raises
    ------
    InputError
        ``X`` and ``y`` disagree in length, ``y`` is not 0/1, or ``X`` is rank deficient.
    SolverError
        No ascent step could be found (should not happen: l* is concave near its maximum).
    """
    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=float)
    if X.ndim != 2 or y.shape != (X.shape[0],):
        raise InputError(f"firth_logit: X must be (n, p) and y (n,), got {X.shape} and {y.shape}")
    if not np.all((y == 0) | (y == 1)):
        raise InputError("firth_logit: y must contain only 0 and 1")
    if np.linalg.matrix_rank(X) < X.shape[1]:
        raise InputError(f"firth_logit: design of shape {X.shape} is rank deficient")
    T = np.eye(X.shape[1]) if T is None else np.asarray(T, dtype=float)
    gamma = np.zeros(T.shape[1])
    beta = T @ gamma
    ll = penalised_loglik(beta, X, y)
    converged = False
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - it is reported
        pi = expit(X @ beta)
        w = pi * (1.0 - pi)
        info = X.T @ (w[:, None] * X)
        info_inv = np.linalg.inv(info)
        h = w * np.einsum("ij,jk,ik->i", X, info_inv, X)
        score = X.T @ (y - pi + h * (0.5 - pi))
        step = np.linalg.solve(T.T @ info @ T, T.T @ score)
        for _ in range(max_halvings):
            new_ll = penalised_loglik(T @ (gamma + step), X, y)
            if new_ll >= ll - 1e-12:
                break
            step = step / 2.0
        else:
            raise SolverError("firth_logit: step halving found no ascent direction")
        gamma = gamma + step
        beta = T @ gamma
        ll = new_ll
        if np.max(np.abs(step)) < tol:
            converged = True
            break
    pi = expit(X @ beta)
    w = pi * (1.0 - pi)
    cov = np.linalg.inv(X.T @ (w[:, None] * X))
    return FirthResult(beta=beta, cov=cov, loglik=ll, n_iter=it, converged=converged)


def firth_lrt(X: np.ndarray, y: np.ndarray, T: np.ndarray, full: FirthResult | None = None,
              **kw: float) -> tuple[float, float]:
    """Penalised likelihood-ratio test of ``H0: beta = T gamma``: returns ``(chi2 statistic, p)``.

    ``T`` (p, p - q) maps the free parameters under the null hypothesis onto the
    full coefficient vector (e.g. two level columns sharing one parameter for
    "level A = level B"); df = q.
    """
    full = full or firth_logit(X, y, **kw)  # type: ignore[arg-type]
    restricted = firth_logit(X, y, T=T, **kw)  # type: ignore[arg-type]
    stat = max(0.0, 2.0 * (full.loglik - restricted.loglik))
    df = X.shape[1] - T.shape[1]
    return stat, float(chi2.sf(stat, df))
