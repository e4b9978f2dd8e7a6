"""Control modes PT, VA, SA-LB, SA-CBF: formulas, safety rules, transitions, handover."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assistdlo.assist.bimanual import BimanualAssist
from assistdlo.assist.intent import FixedTarget
from assistdlo.assist.modes import ALL_MODES, MODE_CLASSES, MODES, make_mode, mode_class
from assistdlo.assist.rotations import quat_slerp, yaw_quaternion
from assistdlo.errors import InputError
from assistdlo.params import load_params
from assistdlo.types import ArmInput, Pose, RopeState
from tests.test_assist_qp import solve_exact

PARAMS = load_params()
DT = 1.0 / PARAMS.control.control_rate_hz
V_MAX = PARAMS.sa_cbf.v_max_m_per_s


def _rope(t: float = 0.0) -> RopeState:
    y = np.arange(-0.15, 0.151, 0.01)
    pts = np.column_stack([np.full_like(y, 0.5), y, np.full_like(y, 0.006)])
    return RopeState(t, pts, pts)


def _inp(t, x_h, x_r=None, closed=False, q=(0, 0, 0, 1)):
    x_r = x_h if x_r is None else x_r
    return ArmInput(t, "left", Pose(np.asarray(x_h, float), np.asarray(q, float)), Pose(np.asarray(x_r, float)), closed)


def test_make_mode_names_and_errors():
    assert MODES == ("pt", "va", "sa-lb", "sa-cbf")
    for name in MODES:
        assert make_mode(name, "left", PARAMS).name == name
        assert mode_class(name.upper()) is type(make_mode(name, "left", PARAMS))
    assert MODE_CLASSES.names() == sorted(ALL_MODES)  # the public registry
    with pytest.raises(InputError, match=r"mode must be 'pt', 'va', 'sa-lb' or 'sa-cbf', got 'magic'"):
        make_mode("magic", "left", PARAMS)
    with pytest.raises(InputError, match=r"arm must be 'left' or 'right', got 'middle'"):
        make_mode("pt", "middle", PARAMS)


def test_pt_and_va_pass_the_human_through():
    x_h = [0.3, 0.1, 0.2]
    q = yaw_quaternion(0.4)
    for name in ("pt", "va"):
        cmd = make_mode(name, "left", PARAMS).step(_rope(), _inp(0.0, x_h, q=q), 0.0)
        np.testing.assert_array_equal(cmd.pose.position, x_h)
        np.testing.assert_allclose(cmd.pose.quaternion, q)
        assert not cmd.engaged and cmd.target is None
        assert ("display_fine_cloud" in cmd.flags) == (name == "va")


def test_sa_lb_blend_matches_the_sigmoid():
    mode = make_mode("sa-lb", "left", PARAMS)
    # human 0.24 m above the rope point (0.5, 0, 0.006): d / h = 0.4 = r, so alpha = 1/2
    x_h = np.array([0.5, 0.0, 0.246])
    q_h = yaw_quaternion(1.0)
    cmd = mode.step(_rope(), _inp(0.0, x_h, q=q_h), 0.0)
    x_a = np.array([0.5, 0.0, 0.006])
    assert cmd.diagnostics["alpha"] == pytest.approx(0.5, abs=1e-12)
    np.testing.assert_allclose(cmd.pose.position, 0.5 * x_h + 0.5 * x_a, atol=1e-12)
    # the strand runs along y: q_a = Euler(0, 0, +-pi/2); SLERP(q_a, q_h; 1/2)
    np.testing.assert_allclose(cmd.target.position, x_a, atol=1e-15)
    expected = quat_slerp(cmd.target.quaternion, q_h, 0.5)
    assert abs(abs(cmd.pose.quaternion @ expected) - 1.0) < 1e-12
    assert cmd.engaged and "display_fine_cloud" in cmd.flags
    # d = 0.06 m: alpha = 1 / (1 + exp(-10 (0.1 - 0.4))) = 1 / (1 + e^3)
    cmd = make_mode("sa-lb", "left", PARAMS).step(_rope(), _inp(0.0, [0.5, 0.0, 0.066]), 0.0)
    assert cmd.diagnostics["alpha"] == pytest.approx(1.0 / (1.0 + math.exp(3.0)), rel=1e-12)


def test_sa_cbf_hand_computed_step_with_breakaway():
    params = load_params(overrides={"sa_cbf": {"attraction_dt_s": 1.0}})
    mode = make_mode("sa-cbf", "left", params)
    rope = _rope()
    x0 = np.array([0.5, 0.0, 0.05])  # straight above the rope point (0.5, 0, 0.006)
    c0 = mode.step(rope, _inp(0.0, x0), 0.0)
    x_r = c0.pose.position
    # human moves up (away from the target) at 0.05 m/s: breakaway
    x1 = x0 + np.array([0.0, 0.0, 0.0005])
    c1 = mode.step(rope, _inp(DT, x1), DT)
    v_h = np.array([0.0, 0.0, 0.05])
    v_target = (np.array([0.5, 0.0, 0.006]) - x_r) / 1.0
    assert v_h @ v_target < 0
    v_des = 2.0 * v_h + v_target
    barrier = mode.last_barrier
    h, grad = barrier.evaluate(x_r)
    kappa = 100.0 * h + 20.0 * h**3
    v, _, _ = solve_exact(grad, -kappa, v_des, V_MAX)
    np.testing.assert_allclose(c1.pose.position, x_r + v * DT, atol=1e-15)
    assert c1.diagnostics["breakaway"] == 1.0
    # moving towards the target: no breakaway, v_des = v_h + v_target
    c2 = mode.step(rope, _inp(2 * DT, x1 - np.array([0.0, 0.0, 0.001])), 2 * DT)
    assert c2.diagnostics["breakaway"] == 0.0


def test_sa_cbf_orientation_slerps_from_the_previous_command():
    # the paper's SLERP exactly, with the angular cap out of the way (100 rad/s)
    fast = PARAMS.replace(control={"max_angular_speed_rad_s": 100.0})
    mode = make_mode("sa-cbf", "left", fast)
    rope = _rope()
    x_h = np.array([0.5, 0.0, 0.106])  # d = 0.1 m: alpha = (1 - 0.1 / 0.3) * 0.1 = 1/15
    q_h = yaw_quaternion(0.0)
    c0 = mode.step(rope, _inp(0.0, x_h, q=q_h), 0.0)
    assert c0.diagnostics["alpha"] == pytest.approx((1.0 - 0.1 / 0.3) * 0.1)
    expected = quat_slerp(q_h, c0.target.quaternion, c0.diagnostics["alpha"])
    assert abs(abs(c0.pose.quaternion @ expected) - 1.0) < 1e-12
    c1 = mode.step(rope, _inp(DT, x_h, q=q_h), DT)
    expected = quat_slerp(c0.pose.quaternion, c1.target.quaternion, c1.diagnostics["alpha"])
    assert abs(abs(c1.pose.quaternion @ expected) - 1.0) < 1e-12
    assert "turn_limited" not in c0.flags | c1.flags


def test_sa_cbf_orientation_turns_at_most_the_angular_limit():
    # defaults: 1/15 of the ~90 deg gap (0.105 rad) would be 10.5 rad/s; the command turns
    # 1 rad/s * 10 ms = 0.01 rad along the same great circle, flagged; a gap whose SLERP step
    # is under the cap is the paper's SLERP exactly
    turn = PARAMS.control.max_angular_speed_rad_s * DT
    mode = make_mode("sa-cbf", "left", PARAMS)
    x_h = np.array([0.5, 0.0, 0.106])
    q_h = yaw_quaternion(0.0)
    c0 = mode.step(_rope(), _inp(0.0, x_h, q=q_h), 0.0)
    full = quat_slerp(q_h, c0.target.quaternion, c0.diagnostics["alpha"])
    gap = 2 * np.arccos(min(1.0, abs(full @ q_h)))
    assert gap > 5 * turn
    expected = quat_slerp(q_h, full, turn / gap)
    assert abs(abs(c0.pose.quaternion @ expected) - 1.0) < 1e-12
    assert "turn_limited" in c0.flags and "handover" not in c0.flags
    near = make_mode("sa-cbf", "left", PARAMS)
    q_t = c0.target.quaternion
    q_close = quat_slerp(q_t, q_h, 0.05)  # 4.5 deg from the grasp yaw: a step of 0.3 deg
    c = near.step(_rope(), _inp(0.0, x_h, q=q_close), 0.0)
    expected = quat_slerp(q_close, c.target.quaternion, c.diagnostics["alpha"])
    assert abs(abs(c.pose.quaternion @ expected) - 1.0) < 1e-12 and "turn_limited" not in c.flags


def test_sa_cbf_outside_the_engagement_zone_passes_through():
    cmd = make_mode("sa-cbf", "left", PARAMS).step(_rope(), _inp(0.0, [0.1, 0.0, 0.3]), 0.0)
    np.testing.assert_array_equal(cmd.pose.position, [0.1, 0.0, 0.3])
    assert not cmd.engaged and cmd.target is not None and cmd.diagnostics["d"] >= 0.3


@pytest.mark.parametrize("name", ["sa-lb", "sa-cbf"])
@pytest.mark.parametrize("rope", [None, RopeState.empty(0.0), _rope(-5.0)], ids=["none", "empty", "stale"])
def test_no_rope_falls_back_to_pt_with_a_flag(name, rope):
    x_h = [0.48, 0.0, 0.05]
    cmd = make_mode(name, "left", PARAMS).step(rope, _inp(0.0, x_h), 0.0)
    np.testing.assert_array_equal(cmd.pose.position, x_h)
    assert "assist_unavailable" in cmd.flags and not cmd.engaged


@pytest.mark.parametrize("name", ["sa-lb", "sa-cbf"])
def test_losing_and_regaining_the_rope_never_jumps(name):
    mode = make_mode(name, "left", PARAMS)
    x = np.array([0.40, 0.0, 0.05])
    last = None
    jumps = {}
    for k in range(300):
        t = k * DT
        x_h = x + np.array([0.0003 * k, 0.0002 * k, 0.0])
        rope = None if 100 <= k < 160 else _rope(t)  # 0.6 s without perception
        cmd = mode.step(rope, _inp(t, x_h, x_r=last if last is not None else x_h), t)
        if last is not None:
            jumps[k] = float(np.max(np.abs(cmd.pose.position - last)))
        last = cmd.pose.position
        if k == 130:
            assert "assist_unavailable" in cmd.flags
        if k == 100 or (k == 160 and name == "sa-lb"):
            assert "handover" in cmd.flags  # catching up with the new command
        # SA-CBF regains through x_r + v* dt, rate limited by the QP box itself
    # at the switches (lost at k = 100, regained at k = 160) the command moves by at most
    # v_max dt per axis; away from them SA-LB may move faster (it follows target switches)
    assert max(jumps[k] for k in (100, 101, 160, 161)) <= V_MAX * DT + 1e-12


def test_commands_are_clamped_to_the_workspace():
    w = PARAMS.workspace
    for name in MODES:
        cmd = make_mode(name, "left", PARAMS).step(_rope(), _inp(0.0, [5.0, -3.0, -0.2]), 0.0)
        p = cmd.pose.position
        assert w.x_min_m <= p[0] <= w.x_max_m and w.y_min_m <= p[1] <= w.y_max_m
        assert p[2] >= w.table_height_m + w.min_height_above_table_m
        assert "clamped" in cmd.flags


def test_post_grasp_handover_ramps_back_to_the_human():
    mode = make_mode("sa-cbf", "left", PARAMS, intent=FixedTarget(PARAMS.intent, [0.5, 0.0, 0.006]))
    rope = _rope()
    x_h = np.array([0.5, 0.0, 0.08])
    t = 0.0
    for k in range(100):  # approach: the robot slides down the funnel while the human floats
        t = k * DT
        cmd = mode.step(rope, _inp(t, x_h), t)
    x_grasp = cmd.pose.position.copy()
    assert x_grasp[2] < 0.01
    T = PARAMS.sa_cbf.handover_s
    t0 = t + DT
    c = mode.step(rope, _inp(t0, x_h, closed=True), t0)
    np.testing.assert_allclose(c.pose.position, x_grasp, atol=1e-15)  # eta = 0
    assert "handover" in c.flags and c.gripper_closed
    c = mode.step(rope, _inp(t0 + T / 2, x_h, closed=True), t0 + T / 2)
    np.testing.assert_allclose(c.pose.position, 0.5 * x_grasp + 0.5 * x_h, atol=1e-12)
    c = mode.step(rope, _inp(t0 + T + DT, x_h + np.array([0.05, 0, 0]), closed=True), t0 + T + DT)
    np.testing.assert_allclose(c.pose.position, x_h + np.array([0.05, 0, 0]))  # free tracking
    assert "handover" not in c.flags and not c.engaged


def test_stale_human_input_holds_the_last_command():
    mode = make_mode("pt", "left", PARAMS)
    c0 = mode.step(None, _inp(0.0, [0.3, 0.0, 0.2]), 0.0)
    c1 = mode.step(None, _inp(0.0, [0.6, 0.0, 0.2]), 0.5)  # input 0.5 s old > 0.1 s timeout
    np.testing.assert_array_equal(c1.pose.position, c0.pose.position)
    assert "input_stale" in c1.flags


def test_bimanual_runs_both_arms_and_resets_on_mode_switch():
    b = BimanualAssist("sa-cbf", PARAMS)
    rope = _rope()
    inputs = {
        "left": ArmInput(0.0, "left", Pose([0.5, -0.1, 0.05]), Pose([0.5, -0.1, 0.05])),
        "right": ArmInput(0.0, "right", Pose([0.5, 0.1, 0.05]), Pose([0.5, 0.1, 0.05])),
    }
    out = b.step(rope, inputs, 0.0)
    assert set(out) == {"left", "right"} and out["left"].arm == "left"
    assert out["left"].target.position[1] == pytest.approx(-0.1)
    assert out["right"].target.position[1] == pytest.approx(0.1)
    assert b.arms["left"].cache is b.arms["right"].cache
    b.set_mode("pt")
    assert b.mode == "pt" and b.arms["left"].name == "pt"
    out = b.step(rope, inputs, 0.01)
    np.testing.assert_array_equal(out["right"].pose.position, [0.5, 0.1, 0.05])
    with pytest.raises(InputError, match="inputs keys must be"):
        b.step(rope, {"middle": inputs["left"]}, 0.0)


finite = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(
    name=st.sampled_from(MODES),
    path=st.lists(st.tuples(finite, finite, finite), min_size=2, max_size=12),
    rope_pts=st.lists(st.tuples(st.floats(0.2, 0.8), st.floats(-0.4, 0.4), st.floats(0.0, 0.05)), min_size=1, max_size=20),
    closed=st.lists(st.booleans(), min_size=12, max_size=12),
)
def test_commands_are_always_finite_and_inside_the_box(name, path, rope_pts, closed):
    mode = make_mode(name, "left", PARAMS)
    rope = RopeState(0.0, np.array(rope_pts), np.array(rope_pts))
    w = PARAMS.workspace
    for k, x in enumerate(path):
        t = k * DT
        cmd = mode.step(rope, _inp(t, x, closed=closed[k]), t)
        p = cmd.pose.position
        assert np.all(np.isfinite(p)) and np.all(np.isfinite(cmd.pose.quaternion))
        assert w.x_min_m <= p[0] <= w.x_max_m and w.y_min_m <= p[1] <= w.y_max_m
        assert w.table_height_m <= p[2] <= w.table_height_m + w.z_max_m


def test_trees_are_built_once_per_rope_state_and_target_funnels_follow_the_rope():
    b = BimanualAssist("sa-cbf", load_params(overrides={"sa_cbf": {"funnels": "target"}}))
    rope = _rope()
    inp = ArmInput(0.0, "left", Pose([0.5, 0.0, 0.05]), Pose([0.5, 0.0, 0.05]))
    b.step_arm(rope, inp, 0.0)
    index = b.cache.get(rope)
    b.step_arm(rope, ArmInput(0.01, "right", Pose([0.5, 0.1, 0.05]), Pose([0.5, 0.1, 0.05])), 0.01)
    assert b.cache.get(rope) is index  # shared by both arms and steps
    left = b.arms["left"]
    xy0 = left.last_barrier.funnel_points_xy.copy()
    assert np.all(np.linalg.norm(xy0 - [0.5, 0.0], axis=1) <= PARAMS.intent.r_step_m + 1e-12)
    moved = RopeState(0.02, rope.coarse + np.array([0.01, 0.0, 0.0]), rope.fine)
    b.step_arm(moved, ArmInput(0.02, "left", Pose([0.5, 0.0, 0.05]), Pose([0.5, 0.0, 0.05])), 0.02)
    np.testing.assert_allclose(left.last_barrier.funnel_points_xy[:, 0], xy0[:, 0] + 0.01)
    assert b.last_barrier() is left.last_barrier  # the left arm's first
    with pytest.raises(InputError, match=r"ArmInput\.arm must be"):
        b.step_arm(rope, ArmInput(0.0, "middle", Pose([0.5, 0.0, 0.05]), Pose([0.5, 0.0, 0.05])), 0.0)


def test_last_barrier_is_the_first_engaged_arms():
    b = BimanualAssist("sa-cbf", PARAMS)
    assert b.last_barrier() is None  # no engaged step yet
    rope = _rope()
    b.step_arm(rope, ArmInput(0.0, "right", Pose([0.5, 0.1, 0.05]), Pose([0.5, 0.1, 0.05])), 0.0)
    assert b.arms["left"].last_barrier is None
    assert b.last_barrier() is b.arms["right"].last_barrier is not None
    b.step_arm(rope, ArmInput(0.01, "left", Pose([0.5, 0.0, 0.05]), Pose([0.5, 0.0, 0.05])), 0.01)
    assert b.last_barrier() is b.arms["left"].last_barrier is not b.arms["right"].last_barrier
    b.set_mode("pt")
    assert b.last_barrier() is None


def test_x_r_source_robot_integrates_from_the_measured_pose():
    params = load_params(overrides={"sa_cbf": {"x_r_source": "robot"}})
    mode = make_mode("sa-cbf", "left", params)
    rope = _rope()
    mode.step(rope, _inp(0.0, [0.5, 0.0, 0.1]), 0.0)
    robot = np.array([0.49, 0.01, 0.07])  # the arm lags somewhere else
    cmd = mode.step(rope, _inp(DT, [0.5, 0.0, 0.1], x_r=robot), DT)
    assert float(np.max(np.abs(cmd.pose.position - robot))) <= V_MAX * DT + 1e-15
    h, grad = mode.last_barrier.evaluate(robot)
    v_des = (np.array([0.5, 0.0, 0.006]) - robot) / DT  # the human is still: v_h = 0
    v, _, _ = solve_exact(grad, -(100.0 * h + 20.0 * h**3), v_des, V_MAX)
    np.testing.assert_allclose(cmd.pose.position, robot + v * DT, atol=1e-15)


def test_the_modes_read_only_the_assist_sections():
    # AssistConfig: an object with just the sections the assist layer reads drives every mode to the
    # same commands as the whole Params (nothing else of the aggregate is used)
    from types import SimpleNamespace

    p = PARAMS
    config = SimpleNamespace(intent=p.intent, sa_lb=p.sa_lb, sa_cbf=p.sa_cbf, adaptive=p.adaptive,
                             control=p.control, workspace=p.workspace,
                             perception=SimpleNamespace(voxel_coarse_m=p.perception.voxel_coarse_m,
                                                        rate_hz=p.perception.rate_hz))
    rope = _rope()
    for name in (*MODES, "adaptive"):
        cmds = []
        for params in (p, config):
            b = BimanualAssist(name, params)
            cmds.append([b.step_arm(rope, _inp(k * DT, [0.5, 0.02 * k, 0.05]), k * DT).pose.position.tolist()
                         for k in range(5)])
        assert cmds[0] == cmds[1], name
