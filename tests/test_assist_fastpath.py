"""The control step's scalar arithmetic agrees with the library calls it stands in for.

The control step avoids numpy and scipy objects on 3-4 element vectors; each
closed form here is checked against the library (scipy ``Rotation`` and
``Slerp``, ``cKDTree``, the validating ``Pose`` constructor, OSQP on the QP
built by ``build_cbf_qp``) on random inputs, bit for bit where the arithmetic
is the same.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from assistdlo.assist.barrier import HeightFieldBarrier
from assistdlo.assist.qp import QP, ExactSolver, OSQPSolver, build_cbf_qp
from assistdlo.assist.ropeindex import IndexCache, RopeIndex
from assistdlo.assist.rotations import quat_slerp, yaw_quaternion
from assistdlo.assist.safety import checked_pose
from assistdlo.params import load_params
from assistdlo.types import Pose, RopeState

PARAMS = load_params()


def test_closed_form_yaw_quaternion_is_bit_identical_to_scipy():
    rng = np.random.default_rng(3)
    yaws = np.concatenate([rng.uniform(-np.pi, np.pi, 2000), [-np.pi, -np.pi / 2, 0.0, np.pi / 2, np.pi]])
    for yaw in yaws:
        ref = Rotation.from_euler("xyz", (0.0, 0.0, yaw)).as_quat()
        np.testing.assert_array_equal(yaw_quaternion(float(yaw)), ref)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 1.0))
def test_quat_slerp_is_the_same_on_lists_and_arrays(seed, t):
    rng = np.random.default_rng(seed)
    q0, q1 = rng.normal(size=(2, 4))
    q0 /= np.linalg.norm(q0)
    q1 /= np.linalg.norm(q1)
    a, b = q0.tolist(), q1.tolist()
    out = quat_slerp(a, b, t)
    assert a == q0.tolist() and b == q1.tolist()  # inputs untouched
    assert all(type(v) is float for v in out)
    assert out == [float(v) for v in quat_slerp(q0, q1, t)]


def test_brute_force_nearest_matches_the_kd_trees():
    rng = np.random.default_rng(5)
    pts = rng.uniform([0.2, -0.4, 0.0], [0.7, 0.4, 0.02], size=(300, 3))
    index = RopeIndex(pts)
    tree3, tree2 = cKDTree(pts), cKDTree(pts[:, :2])
    for q in rng.uniform([0.1, -0.5, -0.05], [0.8, 0.5, 0.3], size=(500, 3)):
        x, y, z = q.tolist()
        d2, i2 = tree2.query(q[:2])
        j = index.nearest_xy(x, y)
        assert np.hypot(*(pts[j, :2] - q[:2])) == pytest.approx(d2, abs=1e-15)
        d1, i1 = tree3.query(q, p=1)
        k = index.nearest_l1(x, y, z)
        assert np.abs(pts[k] - q).sum() == pytest.approx(d1, abs=1e-15)
        # random points: no ties, so the rows agree too
        assert (j, k) == (int(i2), int(i1))


def test_index_cache_skips_revalidation_but_keeps_the_points():
    pts = np.column_stack([np.linspace(0.3, 0.6, 30), np.zeros(30), np.full(30, 0.006)])
    rope = RopeState(0.0, pts, pts)
    cache = IndexCache()
    index = cache.get(rope)
    assert index.points is rope.coarse and cache.get(rope) is index
    np.testing.assert_array_equal(index.tree.data, pts)  # lazily built tree over the same points
    np.testing.assert_allclose(abs(index.tangent(10, 8) @ [1.0, 0.0, 0.0]), 1.0, atol=1e-12)


@pytest.mark.parametrize("funnels", ["all", "target"])
def test_barrier_on_lists_and_arrays_and_the_closed_form(funnels):
    rng = np.random.default_rng(7)
    s = np.linspace(0.0, 1.0, 80)
    pts = np.column_stack([0.45 + 0.1 * np.sin(5 * s), -0.4 + 0.8 * s, np.full_like(s, 0.006)])
    b = HeightFieldBarrier.from_params(pts, PARAMS, funnels=funnels, target=pts[40])
    xy = b.funnel_points_xy
    for x in rng.uniform([0.3, -0.45, 0.0], [0.6, 0.45, 0.1], size=(300, 3)):
        h, (gx, gy, gz) = b.evaluate(x.tolist())
        h_arr, g_arr = b.evaluate(x)
        assert h == h_arr and (gx, gy, gz) == g_arr and gz == 1.0
        assert b.compute_barrier(x) == h and b.compute_jacobian(x).tolist() == [gx, gy, 1.0]
        # independent value: z - z_b(x, y) - eps with z_b from the closed form over all funnel points
        d2 = ((xy - x[:2]) ** 2).sum(axis=1).min()
        z_b = b.z0 - b.zeta * np.exp(-d2 / (2 * b.sigma**2))
        assert h == pytest.approx(x[2] - z_b - b.eps, abs=1e-12)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    st.floats(-0.05, 0.1),
    st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3),
)
def test_built_qp_is_the_same_from_lists_and_arrays(grad, h, v_des):
    c = PARAMS.sa_cbf
    kw = {"gamma": c.gamma, "beta": c.beta, "v_max": c.v_max_m_per_s}
    solver = ExactSolver.from_params(c)
    sol = solver.solve(build_cbf_qp(tuple(grad), h, tuple(v_des), **kw))
    ref = solver.solve(build_cbf_qp(np.array(grad), h, np.array(v_des), **kw))
    assert sol.v == ref.v and sol.multiplier == ref.multiplier and sol.clamped == ref.clamped
    assert all(type(v) is float for v in sol.v)
    # b = -kappa(h) = -(gamma h + beta h^3)
    direct = solver.solve(QP(grad, -(c.gamma * h + c.beta * h**3), v_des, c.v_max_m_per_s))
    assert direct.v == sol.v and direct.multiplier == sol.multiplier


def test_osqp_solves_the_same_built_qp():
    c = PARAMS.sa_cbf
    h = 2e-4  # just inside the safe set; v_des pushes down faster than kappa(h): CBF row active
    qp = build_cbf_qp((0.2, -0.1, 1.0), h, (0.0, 0.0, -0.1), gamma=c.gamma, beta=c.beta, v_max=c.v_max_m_per_s)
    sol = OSQPSolver.from_params(c).solve(qp)
    ref = ExactSolver.from_params(c).solve(qp)
    assert ref.multiplier > 0.0 and ref.active == ("cbf",)
    np.testing.assert_allclose(sol.v, ref.v, atol=1e-6)
    assert not sol.clamped and sol.multiplier == pytest.approx(ref.multiplier, abs=1e-5)
    assert sol.is_optimal(1e-6) and sol.info["status"] == "solved"


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(lambda q: sum(v * v for v in q) > 1e-6),
)
def test_checked_pose_equals_the_validating_constructor(x, q):
    fast = checked_pose(list(x), list(q))
    ref = Pose(np.array(x), np.array(q))
    assert type(fast) is Pose
    assert fast.position.tolist() == ref.position.tolist()
    assert fast.quaternion.tolist() == ref.quaternion.tolist()
    assert not fast.position.flags.writeable and not fast.quaternion.flags.writeable


def _tree_tangent(pts: np.ndarray, i: int, k: int) -> np.ndarray:
    """The PCA tangent as it was computed with the k-d tree (the reference)."""
    _, nn = cKDTree(pts).query(pts[i], k=k)
    local = pts[nn]
    return np.linalg.eigh((local - local.sum(axis=0) / k).T @ (local - local.sum(axis=0) / k))[1][:, -1]


def _dyadic_rope(rng: np.random.Generator, n: int) -> np.ndarray:
    """Points on a 1/64 m grid with duplicates: exact ties of distances everywhere (the tree's fallback)."""
    pts = rng.integers(0, 20, size=(n, 3)) / 64.0
    return np.concatenate([pts, pts[: n // 4]])


@pytest.mark.parametrize("ties", [False, True])
def test_brute_force_knn_and_ball_are_the_trees_rows(ties):
    rng = np.random.default_rng(11)
    on_sphere = 0
    for _ in range(40):
        pts = _dyadic_rope(rng, 60) if ties else rng.uniform([0.2, -0.4, 0.0], [0.7, 0.4, 0.02], size=(120, 3))
        index, tree = RopeIndex(pts), cKDTree(pts)
        for i in rng.integers(0, len(pts), 10).tolist():
            for k in (2, 8, len(pts)):
                rows = index.knn(i, k)
                _, ref = tree.query(pts[i], k=k)
                np.testing.assert_array_equal(rows, ref)
            np.testing.assert_array_equal(index.tangent(i, 8), _tree_tangent(pts, i, 8))
            centre = pts[i] + (0.0 if ties else rng.normal(0.0, 0.01, 3))
            for r in (0.05, 3 / 64):  # 3/64: grid points can lie exactly on the sphere
                got, want = index.ball(centre, r), tree.query_ball_point(centre, r)
                assert sorted(got) == sorted(want)
                d2 = ((pts - centre) ** 2).sum(axis=1)
                if (d2 == r * r).any():
                    assert got == want  # a point on the sphere: the tree answers, in its own order
                    on_sphere += 1
        assert ties or "tree" not in index.__dict__  # random points: the brute forces never built it
    assert on_sphere > 0 if ties else on_sphere == 0


def test_intent_breaks_l1_ties_in_the_trees_order():
    """Two ball points at the same L1 distance from the human: the first in the tree's order wins (as before)."""
    from assistdlo.assist.intent import IntentEstimator

    intent_params = PARAMS.intent
    x = 0.25 + np.arange(40) / 64.0 / 4  # 1/256 m apart: every distance below is exact in binary
    pts = np.column_stack([x, np.zeros_like(x), np.full_like(x, 1 / 128)])
    rng = np.random.default_rng(2)
    pts = pts[rng.permutation(len(pts))]  # rows not in the tree's order
    for k in range(5, 35):
        a = int(np.flatnonzero(pts[:, 0] == x[k])[0])  # the row of the k-th point along the rope
        est = IntentEstimator(intent_params)
        index = RopeIndex(pts)
        first = est.select(pts, pts[a], pts[a], index=index)
        human = (pts[a] + np.array([1 / 512, 0.0, 0.0]))  # halfway between two neighbours: an L1 tie
        got = est.select(pts, human, pts[a], index=index)
        members = cKDTree(pts).query_ball_point(first.position, intent_params.r_step_m)
        l1 = [float(np.abs(pts[m] - human).sum()) for m in members]
        assert l1.count(min(l1)) == 2  # the tie is real
        assert got.index == members[int(np.argmin(l1))] and got.locked
