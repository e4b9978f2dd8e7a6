"""Heavy elastica solvers and lookup table (assistdlo.analysis.elastica, elastica_table)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import simpson

from assistdlo.analysis import elastica as E
from assistdlo.analysis import elastica_table as T
from assistdlo.errors import InputError
from assistdlo.params import ElasticaParams

P = ElasticaParams()


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    """Never read or write the user's cache: tests see only their own (fresh) folder."""
    monkeypatch.setenv("ASSISTDLO_CACHE", str(tmp_path_factory.getbasetemp() / "elastica_cache"))


@pytest.fixture(scope="module")
def table() -> T.ElasticaTable:
    return T.elastica_table(P, disk=False)


# Linear cantilever theory under a uniform load (cos theta ~ 1):
#   theta'' = -K (1 - s), theta'(1) = 0  ->  theta' = K (1 - s)^2 / 2
#   theta(0) = 0                         ->  theta = K (1 - (1 - s)^3) / 6, tip slope K / 6
#   drop = int_0^1 theta ds = K/6 (1 - 1/4) = K / 8
#   1 - b/L = int (1 - cos theta) ~ int theta^2 / 2 = K^2/72 int_0^1 (1 - t^3)^2 dt
#           = K^2/72 (1 - 1/2 + 1/7) = K^2 / 112.
# The first neglected terms are relatively O(K^2) (measured: 2e-4 at K = 0.1),
# so each ratio must be within 0.03 K^2 (+ solver accuracy 1e-6) of 1.
@pytest.mark.parametrize("K", [1e-3, 1e-2, 0.05, 0.2])
def test_small_k_matches_linear_cantilever(table, K):
    sol = table.solve(K)
    tol = 0.03 * K**2 + 1e-6
    assert sol.tip_angle_rad / (K / 6) == pytest.approx(1.0, abs=tol)
    assert sol.drop / (K / 8) == pytest.approx(1.0, abs=tol)
    assert sol.one_minus_b / (K**2 / 112) == pytest.approx(1.0, abs=tol)
    assert sol.clamp_curvature / (K / 2) == pytest.approx(1.0, abs=tol)
    s = np.linspace(0, 1, 41)
    theta, _ = sol.state(s)
    np.testing.assert_allclose(theta, K * (1 - (1 - s) ** 3) / 6, rtol=0, atol=tol * K / 6)


def test_large_k_approaches_hanging_limit(table):
    # For K -> inf the rope hangs vertically beyond a clamp layer: b/L ~ sqrt(2/K),
    # approached from above (measured 2.8% off at K = 1e3, 0.8% at 1e4).
    excess = [table.solve(K).b_over_L / math.sqrt(2 / K) - 1 for K in (1e2, 1e3, 1e4)]
    assert all(e > 0 for e in excess)
    assert excess[0] > excess[1] > excess[2]
    assert excess[2] < 0.01
    assert table.tip_angle_rad[-1] == pytest.approx(math.pi / 2, abs=0.01)


@pytest.mark.parametrize("K", [1e-3, 0.3, 3.0, 30.0, 300.0, 1e4])
def test_bvp_solution_satisfies_ode_and_boundary_conditions(table, K):
    sol = table.solve(K)
    s = np.linspace(0, 1, 2001)
    theta, dtheta = sol.state(s)
    residual = sol.theta_second(s) + K * (1 - s) * np.cos(theta)
    # solve_bvp bounds the collocation residual of the scaled state (theta / c,
    # c = K / (1 + K)) by bvp_tol relative to 1 + |f|; in theta units that is
    # c * bvp_tol * (1 + K (1 - s) / c) <= bvp_tol (1 + K). Allow 10x for the
    # pointwise (not rms) check.
    assert np.max(np.abs(residual)) < 10 * P.bvp_tol * (1 + K)
    theta0, dtheta0 = sol.state(np.array([0.0]))
    theta1, dtheta1 = sol.state(np.array([1.0]))
    assert abs(theta0[0]) < 1e-12
    assert abs(dtheta1[0]) < 1e-9 * (1 + K)
    assert theta1[0] == pytest.approx(sol.tip_angle_rad, rel=1e-12)
    assert 0 < sol.tip_angle_rad <= math.pi / 2
    assert np.all(dtheta > -1e-12)  # the rope bends down monotonically (to rounding at K = 1e4)
    # The clamp moment balances the weight's moment: theta'(0) = K int_0^1 (1 - s) cos theta ds.
    sq = np.linspace(0, 1, 4001) ** 3  # clustered at the clamp layer of large K
    moment = K * simpson((1 - sq) * np.cos(sol.state(sq)[0]), x=sq)
    assert dtheta0[0] == pytest.approx(moment, rel=1e-6)


@pytest.mark.parametrize("K", [1e-3, 0.1, 1.0, 10.0, 100.0])
def test_bvp_and_shooting_agree(table, K):
    shot = E.shoot_elastica(K)
    assert shot.method == "shooting"
    # Default tolerance (the table's): agreement to 1e-6 relative.
    bvp = table.solve(K)
    assert bvp.one_minus_b == pytest.approx(shot.one_minus_b, rel=1e-6)
    assert bvp.drop == pytest.approx(shot.drop, rel=1e-6)
    # Tight collocation tolerance: the two independent methods agree to 1e-8.
    tight = dataclasses.replace(P, bvp_tol=1e-9)
    fine = E.solve_elastica(K, tight, guess=table.guess(K))
    for attr in ("one_minus_b", "drop", "tip_angle_rad", "clamp_curvature"):
        assert getattr(fine, attr) == pytest.approx(getattr(shot, attr), rel=1e-8), attr


def test_solve_from_scratch_matches_table(table):
    sol = E.solve_elastica(7.0)
    assert sol.one_minus_b == pytest.approx(table.solve(7.0).one_minus_b, rel=1e-6)


def test_projection_strictly_decreasing(table):
    assert table.K.shape == (P.k_count,)
    np.testing.assert_allclose(table.K[[0, -1]], [P.k_min, P.k_max])
    assert np.all(np.diff(table.b_over_L) < 0)
    assert np.all(np.diff(table.drop) > 0)
    assert np.all(np.diff(table.tip_angle_rad)[table.K[1:] < 1e3] > 0)  # then pi/2 to 1e-16
    # Between grid points too (exact solves at random K, sorted).
    ks = np.sort(np.exp(np.random.default_rng(0).uniform(np.log(0.01), np.log(5e3), 12)))
    ratios = [table.solve(k).b_over_L for k in ks]
    assert np.all(np.diff(ratios) < 0)


def test_shape_is_consistent(table):
    sol = table.solve(5.0)
    x, y = sol.shape(401)
    assert abs(x[0]) < 1e-15 and abs(y[0]) < 1e-15
    assert x[-1] == pytest.approx(sol.b_over_L, rel=1e-12)
    assert -y[-1] == pytest.approx(sol.drop, rel=1e-12)
    # Inextensible: the polyline length tends to L_free = 1.
    assert np.sum(np.hypot(np.diff(x), np.diff(y))) == pytest.approx(1.0, abs=1e-5)


def test_bad_k_and_grid():
    with pytest.raises(InputError, match="K must be a positive"):
        E.solve_elastica(0.0)
    with pytest.raises(InputError, match="K must be a positive"):
        E.shoot_elastica(-1.0)
    with pytest.raises(InputError, match="k_min < k_max"):
        T.k_grid(dataclasses.replace(P, k_min=10.0, k_max=1.0))


def test_disk_cache_roundtrip_and_stale_files(tmp_path, monkeypatch):
    small = dataclasses.replace(P, k_min=0.01, k_max=100.0, k_count=25)
    monkeypatch.setenv("ASSISTDLO_CACHE", str(tmp_path))
    T.clear_memory_cache()
    t1 = T.elastica_table(small)
    files = list(tmp_path.glob("elastica_table_*.npz"))
    assert len(files) == 1
    assert T.elastica_table(small) is t1  # memory cache
    T.clear_memory_cache()
    t2 = T.elastica_table(small)  # from disk
    assert t2 is not t1
    np.testing.assert_array_equal(t2.one_minus_b, t1.one_minus_b)
    # A corrupt file is rebuilt and overwritten, not trusted.
    files[0].write_bytes(b"not an npz")
    T.clear_memory_cache()
    t3 = T.elastica_table(small)
    np.testing.assert_allclose(t3.one_minus_b, t1.one_minus_b, rtol=1e-12)
    assert files[0].read_bytes()[:2] == b"PK"
    # A file whose content does not match its grid (stale) is rebuilt too.
    bad = dict(np.load(files[0]))
    bad["one_minus_b"] = bad["one_minus_b"][::-1].copy()
    with open(files[0], "wb") as fh:
        np.savez(fh, **bad)
    T.clear_memory_cache()
    t4 = T.elastica_table(small)
    assert np.all(np.diff(t4.one_minus_b) > 0)
    # Another grid gets another file; no temporary files are left behind.
    T.elastica_table(dataclasses.replace(small, k_count=26))
    assert len(list(tmp_path.glob("elastica_table_*.npz"))) == 2
    assert not list(tmp_path.glob(".*tmp*"))
    T.clear_memory_cache()


def test_disk_cache_off(tmp_path, monkeypatch):
    monkeypatch.setenv("ASSISTDLO_CACHE", "off")
    assert T.cache_dir() is None
    monkeypatch.delenv("ASSISTDLO_CACHE")
    assert T.cache_dir().name == "assistdlo"
