"""Lookup table of the heavy elastica over a log-spaced K grid, cached.

:func:`elastica_table` solves :mod:`assistdlo.analysis.elastica` over the grid
of :class:`~assistdlo.analysis.params.ElasticaParams` (``k_min``, ``k_max``,
``k_count``) by continuation in K, and keeps the result in memory
(``functools.lru_cache`` keyed by the parameters) and on disk (an ``.npz``
whose name holds a hash of the grid, solver settings and code version, under
:func:`cache_dir`). A cached file that does not match its grid is rebuilt.

>>> from assistdlo.analysis.elastica_table import elastica_table
>>> t = elastica_table(disk=False)
>>> bool(t.b_over_L[0] > 0.99999 and t.b_over_L[-1] < 0.02)
True
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from scipy.interpolate import PchipInterpolator

from assistdlo.analysis.elastica import TABLE_VERSION, ElasticaSolution, _continue, solve_elastica
from assistdlo.analysis.params import ElasticaParams
from assistdlo.errors import InputError, SolverError
from assistdlo.files import atomic_path

__all__ = [
    "ElasticaTable",
    "build_table",
    "cache_dir",
    "clear_memory_cache",
    "elastica_table",
    "k_grid",
]


def k_grid(params: ElasticaParams | None = None) -> np.ndarray:
    """The table's log-spaced K values, (k_count,)."""
    params = params or ElasticaParams()
    if not 0 < params.k_min < params.k_max or params.k_count < 2:
        raise InputError(
            f"elastica grid needs 0 < k_min < k_max and k_count >= 2, got "
            f"k_min={params.k_min}, k_max={params.k_max}, k_count={params.k_count}"
        )
    return np.geomspace(params.k_min, params.k_max, params.k_count)


@dataclass(frozen=True, eq=False)
class ElasticaTable:
    """Heavy-elastica response over a log-spaced K grid.

    Attributes
    ----------
    K : (n,) strictly increasing.
    one_minus_b : (n,) 1 - b/L, strictly increasing in K.
    drop : (n,) tip drop / L_free.
    tip_angle_rad : (n,)
    mesh : (m,) common s mesh of ``states``.
    states : (n, 4, m) scaled BVP state on ``mesh``, initial guesses for exact solves.
    """

    K: np.ndarray
    one_minus_b: np.ndarray
    drop: np.ndarray
    tip_angle_rad: np.ndarray
    mesh: np.ndarray
    states: np.ndarray

    @property
    def b_over_L(self) -> np.ndarray:
        """b_proj / L_free, (n,) strictly decreasing in K."""
        return 1.0 - self.one_minus_b

    @cached_property
    def log_q_of_log_k(self) -> PchipInterpolator:
        """log(1 - b/L) as a monotone function of log K."""
        return PchipInterpolator(np.log(self.K), np.log(self.one_minus_b))

    @cached_property
    def log_b_of_log_k(self) -> PchipInterpolator:
        """log(b/L) as a monotone function of log K (better conditioned for b/L < 1/2)."""
        return PchipInterpolator(np.log(self.K), np.log(self.b_over_L))

    @cached_property
    def log_k_of_log_q(self) -> PchipInterpolator:
        """log K as a monotone function of log(1 - b/L) (the inverse lookup)."""
        return PchipInterpolator(np.log(self.one_minus_b), np.log(self.K))

    @cached_property
    def log_k_of_log_b(self) -> PchipInterpolator:
        """log K as a monotone function of log(b/L) (better conditioned for b/L < 1/2)."""
        return PchipInterpolator(np.log(self.b_over_L)[::-1], np.log(self.K)[::-1])

    def guess(self, K: float) -> tuple[np.ndarray, np.ndarray]:
        """Mesh and scaled state of the grid point nearest K in log K."""
        i = int(np.argmin(np.abs(np.log(self.K) - np.log(K))))
        return self.mesh, self.states[i]

    def solve(self, K: float, params: ElasticaParams | None = None) -> ElasticaSolution:
        """Exact BVP solution at any K, seeded from the nearest grid point."""
        return solve_elastica(K, params, guess=self.guess(K))


def build_table(params: ElasticaParams | None = None) -> ElasticaTable:
    """Solve the BVP over :func:`k_grid` by continuation (no cache)."""
    params = params or ElasticaParams()
    ks = k_grid(params)
    mesh = np.linspace(0.0, 1.0, params.guess_nodes) ** 2
    rows = []
    sol = None
    for k in ks:
        sol = _continue(float(k), sol, params)
        rows.append((sol.one_minus_b, sol.drop, sol.tip_angle_rad, np.asarray(sol._state(mesh))))
    q, drop, tip, states = (np.array(col) for col in zip(*rows, strict=True))
    table = ElasticaTable(ks, q, drop, tip, mesh, states)
    _validate(table, ks, "freshly built")
    return table


def _validate(table: ElasticaTable, ks: np.ndarray, origin: str) -> None:
    ok = (
        table.K.shape == ks.shape
        and np.allclose(table.K, ks, rtol=1e-12, atol=0)
        and all(np.all(np.isfinite(a)) for a in (table.one_minus_b, table.drop, table.tip_angle_rad))
        and bool(np.all(np.diff(table.one_minus_b) > 0))
    )
    if not ok:
        raise SolverError(f"heavy-elastica table ({origin}) is not a strictly decreasing b/L over the K grid")


def cache_dir() -> Path | None:
    """Disk cache folder: ``$ASSISTDLO_CACHE``, else ``~/.cache/assistdlo``.

    ``ASSISTDLO_CACHE=off`` (or empty) disables the disk cache.
    """
    env = os.environ.get("ASSISTDLO_CACHE")
    if env is not None:
        return None if env.strip().lower() in ("", "off", "0", "none") else Path(env)
    return Path.home() / ".cache" / "assistdlo"


def _grid_key(params: ElasticaParams) -> str:
    import scipy

    key = {
        "version": TABLE_VERSION,
        "scipy": scipy.__version__,
        "k": [params.k_min, params.k_max, params.k_count],
        "tol": [params.bvp_tol, params.bvp_presplit],
        "nodes": [params.bvp_max_nodes, params.guess_nodes],
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


_FIELDS = ("K", "one_minus_b", "drop", "tip_angle_rad", "mesh", "states")


def _load_or_build(params: ElasticaParams, folder: Path | None) -> ElasticaTable:
    path = None if folder is None else folder / f"elastica_table_{_grid_key(params)}.npz"
    if path is not None and path.is_file():
        try:
            with np.load(path) as z:
                table = ElasticaTable(*(np.array(z[f]) for f in _FIELDS))
            _validate(table, k_grid(params), f"cache {path}")
            return table
        except (OSError, KeyError, ValueError, TypeError, SolverError):
            pass  # stale or corrupt cache: rebuild and overwrite
    table = build_table(params)
    if path is not None:
        try:
            with atomic_path(path) as tmp, open(tmp, "wb") as fh:
                np.savez(fh, **{f: getattr(table, f) for f in _FIELDS})
        except OSError:
            pass  # a read-only cache folder only costs a rebuild next time
    return table


@functools.lru_cache(maxsize=8)
def _cached(params: ElasticaParams, folder: Path | None) -> ElasticaTable:
    return _load_or_build(params, folder)


def clear_memory_cache() -> None:
    """Forget the tables cached in memory (the disk cache is kept)."""
    _cached.cache_clear()


def elastica_table(params: ElasticaParams | None = None, *, disk: bool = True) -> ElasticaTable:
    """The lookup table for ``params``' grid, cached in memory and (``disk``) on disk."""
    params = params or ElasticaParams()
    k_grid(params)  # validate the grid before caching anything
    return _cached(params, cache_dir() if disk else None)
