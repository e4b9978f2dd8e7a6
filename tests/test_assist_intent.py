"""Intent estimation (Algorithm 1) and the quaternion helpers it uses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from assistdlo.assist.intent import FixedTarget, IntentEstimator
from assistdlo.assist.rotations import nearest_equivalent_yaw, quat_slerp, yaw_of, yaw_quaternion
from assistdlo.params import load_params


def _line(p0, direction, n=30, step=0.01):
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    return np.asarray(p0, float) + np.arange(n)[:, None] * step * d


def test_global_selection_is_l1_nearest_not_l2():
    params = load_params()
    # from the origin: A = (0.10, 0.10, 0) has L1 0.20 and L2 0.141; B = (0.16, 0, 0) has L1 0.16, L2 0.16
    pts = np.array([[0.10, 0.10, 0.0], [0.16, 0.0, 0.0]])
    t = IntentEstimator(params.intent).select(pts, np.zeros(3), np.array([1.0, 1.0, 1.0]))
    assert t.index == 1
    rng = np.random.default_rng(0)
    for _ in range(50):
        cloud = rng.uniform(-0.3, 0.3, (200, 3))
        x_h = rng.uniform(-0.3, 0.3, 3)
        t = IntentEstimator(params.intent).select(cloud, x_h, x_h + 1.0)
        assert t.index == int(np.argmin(np.abs(cloud - x_h).sum(axis=1)))
        np.testing.assert_array_equal(t.position, cloud[t.index])


def test_hysteresis_locks_while_robot_or_human_is_near_and_releases_when_both_left():
    params = load_params()
    strand_a = _line([0.40, -0.15, 0.006], [0, 1, 0])  # x = 0.40
    strand_b = _line([0.47, -0.15, 0.006], [0, 1, 0])  # 7 cm away, beyond r_step = 5 cm
    pts = np.vstack([strand_a, strand_b])
    est = IntentEstimator(params.intent)
    first = est.select(pts, np.array([0.40, 0.0, 0.05]), np.array([0.40, 0.0, 0.3]))
    assert first.position[0] == pytest.approx(0.40) and not first.locked
    # the human jumps to over strand b; the robot is still at the old target -> locked to strand a
    x_h = np.array([0.47, 0.0, 0.02])
    t = est.select(pts, x_h, first.position + np.array([0.0, 0.0, 0.01]))
    assert t.locked and t.position[0] == pytest.approx(0.40)
    assert np.linalg.norm(t.position - first.position) <= params.intent.r_step_m
    # robot far, human still within eps_human of the previous target -> still locked
    t = est.select(pts, t.position + np.array([0.0, 0.0, 0.04]), np.array([0.0, 0.5, 0.5]))
    assert t.locked and t.position[0] == pytest.approx(0.40)
    # both have left -> global reselection onto strand b
    t = est.select(pts, x_h, np.array([0.0, 0.5, 0.5]))
    assert not t.locked and t.position[0] == pytest.approx(0.47)


def test_tangent_yaw_and_quaternion_follow_the_strand():
    params = load_params()
    for angle_deg in (0.0, 30.0, 75.0, 120.0, -45.0):
        a = math.radians(angle_deg)
        pts = _line([0.3, 0.0, 0.006], [math.cos(a), math.sin(a), 0.0])
        t = IntentEstimator(params.intent).select(pts, pts[10] + [0, 0, 0.05], np.ones(3), yaw_reference=a)
        assert abs(abs(t.tangent @ [math.cos(a), math.sin(a), 0.0]) - 1.0) < 1e-12
        assert t.yaw == pytest.approx(a, abs=1e-9)
        expected = Rotation.from_euler("xyz", (0.0, 0.0, a)).as_quat()
        assert abs(abs(t.quaternion @ expected) - 1.0) < 1e-12
        # top-down: roll = pitch = 0, so the gripper z axis stays vertical
        np.testing.assert_allclose(Rotation.from_quat(t.quaternion).apply([0, 0, 1]), [0, 0, 1], atol=1e-12)


def test_yaw_never_flips_by_pi():
    params = load_params()
    est = IntentEstimator(params.intent)
    th = np.linspace(0.0, 2.0 * np.pi, 120, endpoint=False)
    circle = np.column_stack([0.4 + 0.1 * np.cos(th), 0.1 * np.sin(th), np.full_like(th, 0.006)])
    prev = None
    for k in range(0, 240):
        i = k % 120
        pts = circle if k % 2 == 0 else circle[::-1].copy()  # reversed order flips PCA signs
        t = est.select(pts, circle[i] + [0, 0, 0.02], circle[i])
        if prev is not None:
            turn = abs(math.remainder(t.yaw - prev, 2 * math.pi))
            assert turn < math.radians(10.0)
        prev = t.yaw


def test_empty_cloud_gives_no_target_and_forgets():
    est = IntentEstimator(load_params().intent)
    pts = _line([0.3, 0, 0.006], [1, 0, 0])
    est.select(pts, pts[3], pts[3])
    assert est.previous_position is not None
    assert est.select(np.zeros((0, 3)), np.zeros(3), np.zeros(3)) is None
    assert est.previous_position is None


def test_fixed_target_ignores_the_human():
    params = load_params()
    pts = _line([0.3, 0, 0.006], [1, 0, 0])
    est = FixedTarget(params.intent, pts[20] + [0.001, 0, 0])
    for x_h in ([0.3, 0.0, 0.1], [0.0, 0.3, 0.2]):
        assert est.select(pts, np.array(x_h), np.array(x_h)).index == 20


def test_quat_slerp_matches_scipy():
    rng = np.random.default_rng(3)
    for _ in range(200):
        r = Rotation.random(2, random_state=int(rng.integers(1 << 31)))
        q = r.as_quat()
        for t in (0.0, 0.1, 0.5, 0.93, 1.0):
            ours = quat_slerp(q[0], q[1], t)
            ref = Slerp([0.0, 1.0], r)(t).as_quat()
            assert abs(abs(ours @ ref) - 1.0) < 1e-12
    # nearly identical rotations take the linear branch
    q0 = yaw_quaternion(0.3)
    q1 = yaw_quaternion(0.3 + 1e-4)
    np.testing.assert_allclose(quat_slerp(q0, q1, 0.5), yaw_quaternion(0.3 + 5e-5), atol=1e-12)


def test_yaw_helpers():
    assert yaw_of(yaw_quaternion(1.2)) == pytest.approx(1.2)
    assert nearest_equivalent_yaw(0.1 + math.pi, 0.0) == pytest.approx(0.1)
    # -3.0 is already 0.28 rad from 3.0 across the +-pi seam: kept (wrapped)
    assert nearest_equivalent_yaw(-3.0, 3.0) == pytest.approx(-3.0)
    # 0.2 and 0.2 + pi are the same strand; 0.2 + pi (wrapped to -2.94) is nearer to 3.0
    assert nearest_equivalent_yaw(0.2, 3.0) == pytest.approx(0.2 + math.pi - 2 * math.pi)
    assert nearest_equivalent_yaw(0.2, 2.0 * math.pi + 0.25) == pytest.approx(0.2)
