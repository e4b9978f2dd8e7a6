"""SA-CBF with rope memory: remembered points get funnels, never become the target; PT fallback unchanged."""

from __future__ import annotations

import math

import numpy as np

from assistdlo.assist.modes import make_mode
from assistdlo.params import load_params
from assistdlo.types import ArmInput, Pose, RopeState

PARAMS = load_params(overrides={"sa_cbf": {"funnels": "all"}})


def _state(t: float, with_memory: bool) -> RopeState:
    y = np.arange(-0.15, 0.151, 0.01)
    seen = np.column_stack([np.full_like(y, 0.5), y, np.full_like(y, 0.006)])  # in view
    x = np.arange(0.52, 0.70, 0.01)
    gone = np.column_stack([x, np.full_like(x, 0.15), np.full_like(x, 0.006)])  # out of view
    if not with_memory:
        return RopeState(t, seen, seen)
    return RopeState(t, seen, seen, remembered=gone, remembered_age_s=np.full(len(gone), 3.0))


def _inp(t: float, x_h) -> ArmInput:
    p = Pose(np.asarray(x_h, float))
    return ArmInput(t, "left", p, p)


def test_remembered_points_get_funnels_in_the_barrier() -> None:
    x_h = [0.58, 0.15, 0.03]  # above a remembered point, 8 cm from the nearest seen one
    hs = {}
    for memory in (False, True):
        mode = make_mode("sa-cbf", "left", PARAMS)
        mode.step(_state(0.0, memory), _inp(0.0, x_h), 0.0)
        hs[memory] = mode.last_barrier.compute_barrier(np.array([0.60, 0.15, 0.03]))
    c = PARAMS.sa_cbf
    z0 = PARAMS.workspace.table_height_m + c.z0_above_table_m
    # without memory the place is far from every funnel: h = z - z0 - eps; with memory a full funnel
    assert math.isclose(hs[False], 0.03 - z0 - c.epsilon_m, abs_tol=1e-4)
    assert math.isclose(hs[True], 0.03 - (z0 - c.zeta_m) - c.epsilon_m, abs_tol=1e-9)


def test_remembered_points_are_never_the_intent_target() -> None:
    mode = make_mode("sa-cbf", "left", PARAMS)
    rope = _state(0.0, True)
    seen = {tuple(p) for p in rope.coarse.tolist()}
    for k in range(30):  # hover over the remembered strand, nearer to it than to any seen point
        t = k / PARAMS.control.control_rate_hz
        cmd = mode.step(rope, _inp(t, [0.55 + 0.004 * k, 0.15, 0.04]), t)
        assert cmd.target is not None and tuple(cmd.target.position.tolist()) in seen


def test_stale_seen_points_fall_back_to_pt_even_with_memory() -> None:
    mode = make_mode("sa-cbf", "left", PARAMS)
    rope = _state(0.0, True)
    stale_t = PARAMS.control.rope_timeout_s + 0.5
    x_h = [0.5, 0.0, 0.05]
    cmd = mode.step(rope, _inp(stale_t, x_h), stale_t)
    assert "assist_unavailable" in cmd.flags and not cmd.engaged
    np.testing.assert_allclose(cmd.pose.position, x_h)
