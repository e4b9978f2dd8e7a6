"""Transitions between pass-through and assisted commands, live mode switches, per-arm state.

Every switch of the command's source (SA-CBF leaving or entering its zone, the
rope lost or regained, ``BimanualAssist.set_mode``) is rate limited from the
previous command: at most ``v_max * dt`` per axis in position and
``omega_max * dt`` in angle per control step (flag ``handover``). The angles
are measured independently with scipy's ``Rotation``.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from assistdlo.assist.bimanual import BimanualAssist
from assistdlo.assist.intent import FixedTarget, IntentEstimator
from assistdlo.assist.modes import MODES, make_mode
from assistdlo.assist.qp import OSQPSolver
from assistdlo.assist.ropeindex import IndexCache
from assistdlo.assist.rotations import quat_angle, rotate_towards, yaw_quaternion
from assistdlo.errors import InputError
from assistdlo.params import load_params
from assistdlo.types import ArmInput, Pose, RopeState

PARAMS = load_params()
DT = 1.0 / PARAMS.control.control_rate_hz
V_MAX = PARAMS.sa_cbf.v_max_m_per_s
OMEGA = PARAMS.control.max_angular_speed_rad_s
STEP = V_MAX * DT  # m per axis and step
TURN = OMEGA * DT  # rad per step
Q_ID = (0.0, 0.0, 0.0, 1.0)


def _rope(t: float = 0.0) -> RopeState:
    """A straight rope along y at x = 0.5 on the table: grasp yaw +-pi/2."""
    y = np.arange(-0.15, 0.151, 0.01)
    pts = np.column_stack([np.full_like(y, 0.5), y, np.full_like(y, 0.006)])
    return RopeState(t, pts, pts)


def _inp(t, x_h, q=Q_ID, x_r=None, closed=False, arm="left"):
    x_r = x_h if x_r is None else x_r
    return ArmInput(t, arm, Pose(np.asarray(x_h, float), np.asarray(q, float)), Pose(np.asarray(x_r, float)), closed)


def _angle(q0, q1) -> float:
    """Rotation angle between two quaternions (scipy), radians."""
    return float((Rotation.from_quat(q0).inv() * Rotation.from_quat(q1)).magnitude())


def _steps(cmds):
    """Per-axis position step and angle between consecutive commands, shapes (n - 1,)."""
    dx = [float(np.max(np.abs(b.pose.position - a.pose.position))) for a, b in itertools.pairwise(cmds)]
    da = [_angle(a.pose.quaternion, b.pose.quaternion) for a, b in itertools.pairwise(cmds)]
    return np.array(dx), np.array(da)


# --------------------------------------------------------------------------- rotations helper
def test_rotate_towards_matches_scipy_slerp():
    from scipy.spatial.transform import Slerp

    rng = np.random.default_rng(21)
    for _ in range(500):
        a, b = Rotation.random(2, random_state=rng).as_quat()
        angle = _angle(a, b)
        assert quat_angle(a.tolist(), b.tolist()) == pytest.approx(angle, abs=1e-12)
        limit = float(rng.uniform(0.0, 1.2)) * angle
        q, limited = rotate_towards(a.tolist(), b.tolist(), limit)
        if limit < angle:
            ref = Slerp([0.0, 1.0], Rotation.from_quat([a, b]))(limit / angle)
            assert limited and _angle(q, ref.as_quat()) < 1e-9
            assert _angle(a, q) == pytest.approx(limit, abs=1e-12)
        else:
            assert not limited and q == b.tolist()


# --------------------------------------------------------------------------- defect 1
def test_sa_cbf_leaving_the_zone_turns_at_the_angular_limit():
    # hover 10 cm above the rope with the human's yaw 0: the command turns towards the grasp
    # yaw +-pi/2; then the human rises at 0.1 m/s out of the engagement zone (d > 0.3 m) and stops
    mode = make_mode("sa-cbf", "left", PARAMS)
    x0 = np.array([0.5, 0.0, 0.106])
    cmds = []
    for k in range(700):
        t = k * DT
        x_h = x0 + np.array([0.0, 0.0, 0.1 * min(max(k - 100, 0), 250) * DT])  # stops at z = 0.356 m
        cmds.append(mode.step(_rope(t), _inp(t, x_h), t))
    assert all("assist_unavailable" not in c.flags for c in cmds)  # a zone exit, not a lost rope
    first_out = next(k for k, c in enumerate(cmds) if k > 100 and not c.engaged)
    gap = _angle(cmds[first_out - 1].pose.quaternion, Q_ID)
    assert cmds[first_out - 1].engaged and gap > 1.2  # turned by more than 69 deg
    dx, da = _steps(cmds[first_out - 1:])
    assert np.max(da) <= TURN + 1e-9  # was one snap of ~80 deg at the exit
    assert np.max(dx) <= STEP + 1e-12
    assert "handover" in cmds[first_out].flags
    # the gap closes at exactly the limit: j steps after the exit it is gap - (j + 1) TURN
    n_turn = math.ceil(gap / TURN - 1e-9)
    for j in range(n_turn + 5):
        left = _angle(cmds[first_out + j].pose.quaternion, Q_ID)
        assert left == pytest.approx(max(0.0, gap - (j + 1) * TURN), abs=1e-9)
    # then both position and orientation are the human's, and the catch-up ends
    done = next(c for c in cmds[first_out:] if "handover" not in c.flags)
    np.testing.assert_allclose(done.pose.quaternion, Q_ID, atol=1e-12)
    np.testing.assert_allclose(done.pose.position, x0 + np.array([0.0, 0.0, 0.25]), atol=1e-12)
    assert all("handover" not in c.flags for c in cmds[cmds.index(done):])


@pytest.mark.parametrize("name", ["sa-lb", "sa-cbf"])
def test_losing_and_regaining_the_rope_turns_at_the_angular_limit(name):
    # close above the rope the assisted orientation is near the grasp yaw; losing the rope
    # switches to the human's yaw 0 (turn limited), regaining it switches back (limited too)
    mode = make_mode(name, "left", PARAMS)
    x_h = np.array([0.5, 0.01, 0.05])
    cmds = []
    for k in range(500):
        t = k * DT
        rope = None if 100 <= k < 300 else _rope(t)
        cmds.append(mode.step(rope, _inp(t, x_h), t))
    gap = _angle(cmds[99].pose.quaternion, Q_ID)
    assert gap > 0.5 and all("assist_unavailable" in c.flags for c in cmds[100:300])
    for k in (100, 300):  # first command of each switch, and the catch-up that follows
        dx, da = _steps(cmds[k - 1:k + 200])
        assert np.max(da) <= TURN + 1e-9, (k, np.max(da))
        assert np.max(dx) <= STEP + 1e-12
        # regained under SA-CBF: its own command (from the previous one) with its turn cap
        regained_cbf = name == "sa-cbf" and k == 300
        assert ("turn_limited" if regained_cbf else "handover") in cmds[k].flags
    # caught up with the human after ceil(gap / TURN) steps (the position gap is smaller)
    n_turn = math.ceil(gap / TURN - 1e-9)
    assert "handover" not in cmds[100 + n_turn].flags
    np.testing.assert_allclose(cmds[100 + n_turn].pose.quaternion, Q_ID, atol=1e-12)
    np.testing.assert_allclose(cmds[299].pose.position, x_h, atol=1e-12)
    # regained: back to the assisted command, which for SA-LB is static here
    if name == "sa-lb":
        np.testing.assert_allclose(cmds[-1].pose.quaternion, cmds[99].pose.quaternion, atol=1e-12)


# --------------------------------------------------------------------------- defect 3
PAIRS = [(a, b) for a in MODES for b in MODES if a != b]


@pytest.mark.parametrize(("before", "after"), PAIRS, ids=[f"{a}->{b}" for a, b in PAIRS])
def test_set_mode_continues_from_the_last_command(before, after):
    # the operator hovers 4 cm above the rope with yaw 0.3 rad; assisted modes have pulled the
    # command towards the rope and the grasp yaw, PT/VA show the human: switching never jumps
    b = BimanualAssist(before, PARAMS)
    q_h = yaw_quaternion(0.3)
    arms = {"left": np.array([0.52, -0.05, 0.046]), "right": np.array([0.47, 0.06, 0.05])}

    def inputs(t):
        return {arm: _inp(t, x, q=q_h, arm=arm) for arm, x in arms.items()}

    prev = None
    for k in range(80):
        prev = b.step(_rope(k * DT), inputs(k * DT), k * DT)
    b.set_mode(after)
    seq = {arm: [prev[arm]] for arm in arms}
    for k in range(80, 400):
        out = b.step(_rope(k * DT), inputs(k * DT), k * DT)
        for arm in arms:
            seq[arm].append(out[arm])
    for arm in arms:
        first = seq[arm][1]
        # the first command after the switch is within one step's limits of the last one
        assert float(np.max(np.abs(first.pose.position - prev[arm].pose.position))) <= STEP + 1e-12
        assert _angle(first.pose.quaternion, prev[arm].pose.quaternion) <= TURN + 1e-9
        # and so is every command while it catches up with the new mode
        catching = [c for c in seq[arm][1:] if "handover" in c.flags]
        dx, da = _steps(seq[arm][: len(catching) + 2])
        assert np.max(dx) <= STEP + 1e-12 and np.max(da) <= TURN + 1e-9
        assert "handover" not in seq[arm][-1].flags  # caught up within 3.2 s
    if after in ("pt", "va"):
        for arm, x in arms.items():
            np.testing.assert_allclose(seq[arm][-1].pose.position, x, atol=1e-12)
            assert _angle(seq[arm][-1].pose.quaternion, q_h) < 1e-9
    if after == "sa-lb":  # caught up: the new mode's own (static) command
        fresh = make_mode("sa-lb", "left", PARAMS).step(_rope(), inputs(0.0)["left"], 0.0)
        np.testing.assert_allclose(seq["left"][-1].pose.position, fresh.pose.position, atol=1e-12)
        assert _angle(seq["left"][-1].pose.quaternion, fresh.pose.quaternion) < 1e-9


def test_a_jump_that_used_to_be_7_cm_is_now_rate_limited():
    # the reviewer's case: PT -> SA-LB with the human 20 cm from the rope moved the command
    # by 6.96 cm in one step
    b = BimanualAssist("pt", PARAMS)
    rope = _rope()
    x_h = np.array([0.5, 0.0, 0.206])
    c0 = b.step(rope, {"left": _inp(0.0, x_h)}, 0.0)["left"]
    b.set_mode("sa-lb")
    c1 = b.step(rope, {"left": _inp(DT, x_h)}, DT)["left"]
    unlimited = make_mode("sa-lb", "left", PARAMS).step(rope, _inp(DT, x_h), DT)
    assert float(np.max(np.abs(unlimited.pose.position - c0.pose.position))) > 0.05
    assert float(np.max(np.abs(c1.pose.position - c0.pose.position))) == pytest.approx(STEP, abs=1e-15)
    assert "handover" in c1.flags


# --------------------------------------------------------------------------- defect 4
@pytest.mark.parametrize("name", MODES)
def test_fine_cloud_display_flag_in_every_phase(name):
    # approach, engaged, gripper closed (post-grasp handover, then free tracking), released,
    # rope lost, stale human input: VA, SA-LB and SA-CBF mark the cloud on every command
    mode = make_mode(name, "left", PARAMS, **({"intent": FixedTarget(PARAMS.intent, [0.5, 0.0, 0.006])}
                                              if name in ("sa-lb", "sa-cbf") else {}))
    phases: dict[str, list] = {}
    for k in range(260):
        t = k * DT
        x_h = np.array([0.5, 0.0, 0.08]) if k < 200 else np.array([0.5, 0.0, 0.08 + 0.002 * (k - 200)])
        closed = 100 <= k < 200
        r = None if 230 <= k < 240 else _rope(t)
        stamp = t - 0.5 if k == 250 else t  # one input 0.5 s old: stale
        cmd = mode.step(r, _inp(stamp, x_h, closed=closed), t)
        phase = ("stale" if k == 250 else "no rope" if 230 <= k < 240 else
                 "handover" if 100 <= k < 150 else "tracking" if 160 <= k < 200 else "open")
        phases.setdefault(phase, []).append(cmd)
    if name == "sa-cbf":
        assert all("eta" in c.diagnostics for c in phases["handover"] + phases["tracking"])
        assert phases["handover"][1].engaged and not phases["tracking"][-1].engaged
    assert "input_stale" in phases["stale"][0].flags
    want = name != "pt"
    for phase, cmds in phases.items():
        assert all(("display_fine_cloud" in c.flags) == want for c in cmds), (name, phase)


# --------------------------------------------------------------------------- defect 5
def _run_arms(b_or_modes, rope, n=60):
    """Commands of both arms over a scripted approach (dict arm -> list)."""
    # opposite human yaws: each arm's first selection picks the grasp yaw (+-pi/2) nearest its own
    paths = {"left": (np.array([0.5, -0.1, 0.08]), np.array([0.0, 0.0015, -0.0005]), 1.2),
             "right": (np.array([0.5, 0.1, 0.08]), np.array([0.0, -0.0015, -0.0005]), -1.2)}
    out = {arm: [] for arm in paths}
    x_r = {arm: p[0] for arm, p in paths.items()}
    for k in range(n):
        t = k * DT
        for arm, (x0, v, yaw) in paths.items():
            inp = _inp(t, x0 + k * v, q=yaw_quaternion(yaw), x_r=x_r[arm], arm=arm)
            if isinstance(b_or_modes, BimanualAssist):
                cmd = b_or_modes.step_arm(rope, inp, t)
            else:
                cmd = b_or_modes[arm].step(rope, inp, t)
            out[arm].append(cmd)
            x_r[arm] = cmd.pose.position
    return out


@pytest.mark.parametrize("solver", ["exact", "osqp"])
def test_objects_passed_to_bimanual_assist_are_per_arm(solver):
    # one IntentEstimator and one QP solver instance given to BimanualAssist: each arm must
    # get its own, or one arm's target lock and OSQP warm start leak into the other's
    params = load_params(overrides={"sa_cbf": {"solver": solver}})
    intent = IntentEstimator(params.intent)
    s = OSQPSolver.from_params(params.sa_cbf) if solver == "osqp" else None
    kwargs = {"intent": intent} | ({"solver": s} if s is not None else {})
    b = BimanualAssist("sa-cbf", params, **kwargs)
    left, right = b.arms["left"], b.arms["right"]
    assert left.intent is not right.intent and left.solver is not right.solver
    assert left.cache is right.cache is b.cache  # the KD-tree cache is shared on purpose
    rope = _rope()
    got = _run_arms(b, rope)  # 0.6 s: the rope stays fresh
    # reference: two independent single-arm modes with their own objects
    ref = _run_arms({arm: make_mode("sa-cbf", arm, params) for arm in ("left", "right")}, rope)
    for arm in ("left", "right"):
        # bit for bit: the same history as an arm on its own (a shared OSQP warm start or a
        # shared intent, whose yaw continuity would give the right arm the left's yaw, differ)
        for c, r in zip(got[arm], ref[arm], strict=True):
            assert c.pose.position.tolist() == r.pose.position.tolist()
            assert c.pose.quaternion.tolist() == r.pose.quaternion.tolist()
            assert c.target.quaternion.tolist() == r.target.quaternion.tolist()
    assert got["left"][-1].target.quaternion[2] * got["right"][-1].target.quaternion[2] < 0.0  # +-pi/2
    assert intent.previous_position is None  # the template itself is never stepped
    b.set_mode("sa-lb")  # fresh copies again, per arm
    assert b.arms["left"].intent is not b.arms["right"].intent


def test_a_given_index_cache_is_the_shared_one():
    cache = IndexCache()
    b = BimanualAssist("sa-cbf", PARAMS, cache=cache)
    assert b.cache is cache and b.arms["left"].cache is cache and b.arms["right"].cache is cache


# --------------------------------------------------------------------------- property
@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    schedule=st.lists(
        st.tuples(st.integers(5, 60), st.sampled_from(MODES), st.booleans(), st.booleans()),
        min_size=2, max_size=8,
    ),
)
def test_switches_never_move_faster_than_the_limits(seed, schedule):
    """Random live mode switches, rope dropouts and gripper toggles with a human moving at
    most v_max / 2 per axis and omega_max / 2: the first command after every switch, and
    every command of a catch-up (flag ``handover``), moves by at most v_max dt per axis and
    omega_max dt in angle from the previous command (1e-12 m and 1e-9 rad: rounding)."""
    rng = np.random.default_rng(seed)
    b = BimanualAssist(schedule[0][1], PARAMS)
    x = np.array([0.5, 0.0, 0.0]) + rng.uniform([-0.2, -0.2, 0.02], [0.2, 0.2, 0.3])
    rot = Rotation.from_rotvec(rng.uniform(-np.pi, np.pi, 3) / 2.0)
    v = rng.uniform(-0.5, 0.5, 3) * V_MAX  # per axis <= v_max / 2
    w = rng.normal(size=3)
    w *= 0.5 * OMEGA / np.linalg.norm(w)
    prev = None
    k = 0
    for seg, (n, mode, rope_on, closed) in enumerate(schedule):
        if seg > 0:
            b.set_mode(mode)
        for j in range(n):
            t = k * DT
            x = np.clip(x + v * DT, [0.2, -0.4, 0.01], [0.8, 0.4, 0.4])
            rot = Rotation.from_rotvec(w * DT) * rot
            rope = _rope(t) if rope_on else None
            cmd = b.step(rope, {"left": _inp(t, x, q=rot.as_quat(), closed=closed)}, t)["left"]
            # (SA-CBF's post-grasp ramp, with 'eta' in its diagnostics, shares the 'handover' flag
            # but is timed by sa_cbf.handover_s, not rate limited: only its first step is checked)
            catching_up = "handover" in cmd.flags and "eta" not in cmd.diagnostics
            if prev is not None and (j == 0 or catching_up):
                assert float(np.max(np.abs(cmd.pose.position - prev.pose.position))) <= STEP + 1e-12
                assert _angle(cmd.pose.quaternion, prev.pose.quaternion) <= TURN + 1e-9
            if prev is not None and mode in ("pt", "va") and "handover" not in cmd.flags:
                # caught up in PT/VA: the human's own (slow) motion
                assert float(np.max(np.abs(cmd.pose.position - prev.pose.position))) <= STEP + 1e-12
            prev = cmd
            k += 1


def test_mode_arguments_go_to_the_modes_that_take_them():
    b = BimanualAssist("sa-cbf", PARAMS, solver="osqp", funnels="target")
    assert b.arms["left"].funnels == "target" and b.arms["right"].solver.name == "osqp"
    b.set_mode("pt")  # PT takes no solver: a live switch must not fail on it
    assert b.mode == "pt"
    with pytest.raises(InputError, match=r"mode argument must be 'funnels', 'intent' or 'solver', got 'slover'"):
        BimanualAssist("sa-cbf", PARAMS, slover="osqp")
    arms = dict(b.arms)
    with pytest.raises(InputError, match=r"mode must be 'pt', 'va', 'sa-lb' or 'sa-cbf', got 'autopilot'"):
        b.set_mode("autopilot")
    assert b.arms == arms and b.mode == "pt"  # a refused switch changes nothing


# --------------------------------------------------------------------------- review, session 2
def test_a_non_finite_sa_cbf_command_falls_back_through_the_catch_up(monkeypatch):
    """The NaN guard hands over to the human's pose at the rate limits (it used to jump
    10 cm in one step once SA-CBF's commands ended catch-ups), with only its own flag."""
    from assistdlo.assist.barrier import HeightFieldBarrier

    mode = make_mode("sa-cbf", "left", PARAMS)
    x0 = np.array([0.5, 0.0, 0.106])
    cmds = [mode.step(_rope(k * DT), _inp(k * DT, x0), k * DT) for k in range(5)]
    far = x0 + np.array([0.1, 0.0, 0.0])
    monkeypatch.setattr(HeightFieldBarrier, "evaluate", lambda self, x: (math.nan, (math.nan, math.nan, 1.0)))
    cmds += [mode.step(_rope(k * DT), _inp(k * DT, far), k * DT) for k in range(5, 10)]
    assert cmds[5].flags == {"assist_unavailable", "display_fine_cloud", "handover"}
    dx, da = _steps(cmds)
    assert np.max(dx) <= STEP + 1e-12 and np.max(da) <= TURN + 1e-9
    assert all(np.isfinite(c.pose.quaternion).all() for c in cmds)


def test_a_non_finite_quaternion_during_a_catch_up_gives_a_finite_command():
    from assistdlo.assist.modes import LinearBlend, ModeOutput

    class Broken(LinearBlend):
        calls = 0

        def _compute(self, rope, inp, t):
            Broken.calls += 1
            if Broken.calls == 1:  # an assisted command far from the human: a catch-up follows
                return ModeOutput([0.6, 0.0, 0.1], [0.0, 0.0, 0.0, 1.0], "assist")
            return ModeOutput([0.6, 0.0, 0.1], [math.nan] * 4, "assist")

    mode = Broken("left", PARAMS)
    a = mode.step(None, _inp(0.0, [0.5, 0.0, 0.1]), 0.0)
    b = mode.step(None, _inp(DT, [0.5, 0.0, 0.1]), DT)
    assert np.isfinite(b.pose.quaternion).all() and "assist_unavailable" in b.flags
    assert float(np.max(np.abs(b.pose.position - a.pose.position))) <= STEP + 1e-12
