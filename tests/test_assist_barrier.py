"""Height-field barrier: values, finite-difference gradients, funnel options."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from assistdlo.assist.barrier import HeightFieldBarrier
from assistdlo.errors import InputError
from assistdlo.params import load_params


def _rope(seed: int = 0, n: int = 40) -> np.ndarray:
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, n)
    return np.column_stack([0.4 + 0.15 * np.cos(4 * s), 0.2 * s - 0.1 + 0.01 * rng.normal(size=n), np.full(n, 0.006)])


def test_value_matches_the_paper_formula():
    params = load_params(overrides={"workspace": {"table_height_m": 0.1}, "sa_cbf": {"z0_above_table_m": 0.01}})
    pts = np.array([[0.5, 0.0, 0.1], [0.6, 0.1, 0.1]])
    b = HeightFieldBarrier.from_params(pts, params)
    x = np.array([0.51, 0.02, 0.15])
    # nearest xy point (0.5, 0): d^2 = 0.01^2 + 0.02^2 = 5e-4; z0 = 0.1 + 0.01 = 0.11
    # z_b = 0.11 - 0.02 exp(-5e-4 / (2 * 0.02^2)) = 0.11 - 0.02 exp(-0.625)
    zb = 0.11 - 0.02 * math.exp(-0.625)
    assert b.compute_barrier(x) == pytest.approx(0.15 - zb - 0.02, abs=1e-15)
    assert b.surface(x[None, :2])[0] == pytest.approx(zb, abs=1e-15)
    # far from the rope: z_b = z0 and h = z - z0 - eps
    assert b.compute_barrier(np.array([0.0, -0.5, 0.2])) == pytest.approx(0.2 - 0.11 - 0.02, abs=1e-12)
    np.testing.assert_allclose(b.compute_jacobian(np.array([0.0, -0.5, 0.2])), [0.0, 0.0, 1.0], atol=1e-12)


def test_gradient_matches_central_differences_inside_voronoi_cells():
    params = load_params()
    pts = _rope()
    b = HeightFieldBarrier.from_params(pts, params)
    tree = cKDTree(pts[:, :2])
    rng = np.random.default_rng(1)
    step = 1e-6
    checked = 0
    for x in np.column_stack([rng.uniform(0.2, 0.6, 400), rng.uniform(-0.15, 0.15, 400), rng.uniform(0.0, 0.05, 400)]):
        d, _ = tree.query(x[:2], k=2)
        if d[1] - d[0] < 10 * step:  # the central difference would straddle a cell boundary
            continue
        g = b.compute_jacobian(x)
        fd = np.array([(b.compute_barrier(x + step * e) - b.compute_barrier(x - step * e)) / (2 * step) for e in np.eye(3)])
        np.testing.assert_allclose(g, fd, atol=1e-7, rtol=1e-6)
        checked += 1
    assert checked > 350


def test_barrier_is_continuous_but_not_differentiable_on_a_voronoi_boundary():
    params = load_params()
    pts = np.array([[0.50, 0.0, 0.006], [0.53, 0.0, 0.006]])
    b = HeightFieldBarrier.from_params(pts, params)
    mid = np.array([0.515, 0.005, 0.02])  # equidistant from both points in xy
    left, right = mid - np.array([1e-9, 0, 0]), mid + np.array([1e-9, 0, 0])
    assert abs(b.compute_barrier(left) - b.compute_barrier(right)) < 1e-9
    gl, gr = b.compute_jacobian(left), b.compute_jacobian(right)
    # dh/dx = -zeta E (x - p_x) / sigma^2 flips sign across the boundary
    assert gl[0] == pytest.approx(-gr[0], rel=1e-6) and abs(gl[0]) > 1e-3


def test_target_funnels_keep_only_the_r_step_neighbourhood():
    params = load_params()
    pts = _rope(n=60)
    target = pts[30]
    b = HeightFieldBarrier.from_params(pts, params, funnels="target", target=target)
    near = np.linalg.norm(pts - target, axis=1) <= params.intent.r_step_m
    np.testing.assert_array_equal(np.sort(b.funnel_points_xy, axis=0), np.sort(pts[near, :2], axis=0))
    far_point = pts[np.argmax(np.linalg.norm(pts - target, axis=1))]
    # no funnel over a far rope point: the barrier there is z0 (+ a negligible tail)
    assert b.surface(far_point[None, :2])[0] == pytest.approx(b.z0, abs=1e-9)
    ball = HeightFieldBarrier.from_params(pts, params, funnels="all")
    assert ball.surface(far_point[None, :2])[0] == pytest.approx(b.z0 - params.sa_cbf.zeta_m, abs=1e-12)


def test_surface_vectorised_equals_pointwise():
    params = load_params()
    pts = _rope()
    for funnels in ("all", "target"):
        b = HeightFieldBarrier.from_params(pts, params, funnels=funnels, target=pts[5])
        xy = np.random.default_rng(2).uniform([0.2, -0.2], [0.6, 0.2], (50, 2))
        zb = b.surface(xy)
        for (x, y), z in zip(xy, zb, strict=True):
            assert b.compute_barrier(np.array([x, y, 0.3])) == pytest.approx(0.3 - z - b.eps, abs=1e-14)


def test_bad_options_raise_with_the_valid_choices():
    params = load_params()
    with pytest.raises(InputError, match=r"funnels must be 'all' or 'target', got 'some'"):
        HeightFieldBarrier.from_params(_rope(), params, funnels="some")
    with pytest.raises(InputError, match="funnels='target' needs the target"):
        HeightFieldBarrier.from_params(_rope(), params, funnels="target")


def test_empty_cloud_is_a_flat_barrier():
    b = HeightFieldBarrier.from_params(np.zeros((0, 3)), load_params())
    h, g = b.evaluate(np.array([0.3, 0.0, 0.05]))
    assert h == pytest.approx(0.05 - b.z0 - b.eps)
    np.testing.assert_array_equal(g, [0.0, 0.0, 1.0])
