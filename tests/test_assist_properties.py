"""Hypothesis properties of SA-CBF: forward invariance, the speed cap, and leaving.

Tolerance of the invariance (why h >= -tol and not h >= 0): the CBF constrains
the *linearised* change of h over one control period, while the command moves
by a finite step delta = v* dt. Because h = max_i h_i over the funnels (the
deepest funnel wins), h(x + delta) >= h_i*(x + delta) for the current nearest
point i*, so a switch of the nearest point (a Voronoi boundary) can only help;
the loss is the curvature of the active funnel, whose Hessian in (x, y) is
bounded below by -zeta / sigma^2. With ``|delta_xy|^2 <= 2 (v_max dt)^2`` and
gamma dt <= 1:

    h_{k+1} >= -beta h_k^3 dt - (zeta / (2 sigma^2)) 2 (v_max dt)^2

where h_k is at most the largest one-step decrease, v_max dt (1 + 2 g_max),
g_max = (zeta / sigma) exp(-1/2). With the paper's values this is
2.0e-4 m (+1.7e-8 m): a fifth of a millimetre.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from assistdlo.assist.barrier import HeightFieldBarrier
from assistdlo.assist.intent import FixedTarget
from assistdlo.assist.modes import make_mode
from assistdlo.params import load_params
from assistdlo.types import ArmInput, Pose, RopeState

PARAMS = load_params()
C = PARAMS.sa_cbf
DT = 1.0 / PARAMS.control.control_rate_hz
STEP = C.v_max_m_per_s * DT
G_MAX = C.zeta_m / C.sigma_m * math.exp(-0.5)
H_DROP = STEP * (1.0 + 2.0 * G_MAX)
TOL = C.beta * H_DROP**3 * DT + C.zeta_m / (2.0 * C.sigma_m**2) * 2.0 * STEP**2 + 1e-12


def test_the_stated_tolerance():
    assert C.gamma * DT <= 1.0  # the bound below assumes it
    assert 1.9e-4 < TOL < 2.1e-4


def _random_rope(rng: np.random.Generator) -> np.ndarray:
    """A smooth random rope on the table, one point per centimetre, 10-80 points."""
    n = int(rng.integers(10, 80))
    heading = rng.uniform(0, 2 * np.pi) + np.cumsum(rng.normal(0.0, 0.25, n))
    xy = np.array([0.5, 0.0]) + np.cumsum(0.01 * np.column_stack([np.cos(heading), np.sin(heading)]), axis=0)
    xy -= xy.mean(axis=0) - [0.45, 0.0]
    return np.column_stack([xy, np.full(n, PARAMS.workspace.table_height_m + 0.006)])


def _inp(t, x_h, x_r):
    return ArmInput(t, "left", Pose(x_h), Pose(x_r))


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    funnels=st.sampled_from(["all", "target"]),
    solver=st.sampled_from(["exact", "exact", "osqp"]),
    speed=st.floats(0.01, 0.6),
)
def test_forward_invariance_and_speed_cap(seed, funnels, solver, speed):
    rng = np.random.default_rng(seed)
    pts = _random_rope(rng)
    target = pts[int(rng.integers(len(pts)))]
    # 'target' funnels move with the target; a fixed target keeps the barrier static
    intent = FixedTarget(PARAMS.intent, target) if funnels == "target" else None
    mode = make_mode("sa-cbf", "left", PARAMS, funnels=funnels, solver=solver, intent=intent)
    barrier = HeightFieldBarrier.from_params(pts, PARAMS, funnels=funnels, target=target)
    # start anywhere within 12 cm (xy) of the target point with h >= 0
    x = np.append(target[:2] + rng.uniform(-0.12, 0.12, 2), 0.0)
    x[2] = barrier.surface(x[None, :2])[0] + barrier.eps + rng.uniform(0.0, 0.06)
    assert barrier.compute_barrier(x) >= 0.0
    x_h = x.copy()
    x_r = x.copy()
    h_prev = barrier.compute_barrier(x_r)
    engaged = 0
    for k in range(120):
        t = k * DT
        rope = RopeState(t - t % 0.1, pts, pts)
        x_h = x_h + speed * DT * rng.normal(size=3) / math.sqrt(3.0)
        x_h[2] = max(x_h[2], PARAMS.workspace.table_height_m)
        cmd = mode.step(rope, _inp(t, x_h, x_r), t)
        x_new = cmd.pose.position
        if cmd.engaged and k > 0:
            # |v*|_inf <= v_max: the command moved by at most v_max dt per axis
            assert float(np.max(np.abs(x_new - x_r))) <= STEP + 1e-15
            h_new = barrier.compute_barrier(x_new)
            assert h_new >= min(h_prev, 0.0) - TOL, (k, h_prev, h_new)
            engaged += 1
        x_r = x_new
        h_prev = barrier.compute_barrier(x_r)
    assert engaged > 30  # the property was exercised, not skipped


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), height=st.floats(0.02, 0.15), offset=st.floats(0.0, 0.05))
def test_the_human_can_always_leave(seed, height, offset):
    rng = np.random.default_rng(seed)
    pts = _random_rope(rng)
    mode = make_mode("sa-cbf", "left", PARAMS)
    p = pts[int(rng.integers(len(pts)))]
    ang = rng.uniform(0, 2 * np.pi)
    x_h = p + np.array([offset * math.cos(ang), offset * math.sin(ang), height])
    x_r = x_h.copy()
    # settle: the robot is pulled down the funnel while the human hovers
    for k in range(50):
        t = k * DT
        cmd = mode.step(RopeState(t, pts, pts), _inp(t, x_h, x_r), t)
        x_r = cmd.pose.position
    assert cmd.engaged
    target0 = cmd.target.position
    d0 = float(np.linalg.norm(x_h - target0))
    away = (x_h - target0) / d0
    t0 = 50 * DT
    # the target may be reselected along the rope as the human recedes, so the exit time is
    # measured, not predicted; the zone is left well within 3 s of nominal receding time
    max_exit_steps = int(3.0 * (C.engagement_radius_m - d0) / 0.05 / DT) + 1
    exit_k = None
    for k in range(1, max_exit_steps + 1):
        t = t0 + k * DT
        x_hk = x_h + 0.05 * k * DT * away  # moving away at 5 cm/s
        cmd = mode.step(RopeState(t - t % 0.1, pts, pts), _inp(t, x_hk, x_r), t)
        x_r = cmd.pose.position
        if k == round(1.0 / DT):
            # 1 s later the human is farther from the (possibly re-selected) target
            assert float(np.linalg.norm(x_hk - cmd.target.position)) > d0 + 0.01
        if not cmd.engaged:
            exit_k = k
            break
    assert exit_k is not None and exit_k > round(1.0 / DT)  # the human left the zone
    # out of the zone the command catches up with the receding human at v_max per axis and
    # max_angular_speed in angle: predict the time from the gaps at the exit, plus 2 steps
    gap = float(np.max(np.abs(x_hk - x_r)))
    angle = (Rotation.from_quat(cmd.pose.quaternion).inv() * Rotation.from_quat([0.0, 0.0, 0.0, 1.0])).magnitude()
    n_catch = int(max(gap / (C.v_max_m_per_s - 0.05), angle / PARAMS.control.max_angular_speed_rad_s) / DT) + 2
    for k in range(exit_k + 1, exit_k + n_catch + 1):
        t = t0 + k * DT
        x_hk = x_h + 0.05 * k * DT * away
        cmd = mode.step(RopeState(t - t % 0.1, pts, pts), _inp(t, x_hk, x_r), t)
        x_r = cmd.pose.position
        if cmd.engaged:  # receding from one strand towards another (a curled random rope)
            return
    # once out of the engagement zone the command returns to the human's pose
    assert "handover" not in cmd.flags
    np.testing.assert_allclose(cmd.pose.position, x_hk, atol=1e-12)
    np.testing.assert_allclose(abs(cmd.pose.quaternion[3]), 1.0, atol=1e-12)
