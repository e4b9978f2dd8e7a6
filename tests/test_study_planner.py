"""The simulated participant's planner (follow-the-leader prediction) and the in-silico comparisons."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from assistdlo.sim.centreline import find_crossings_2d
from assistdlo.study.compare import against_best_fixed, sensitivity_table
from assistdlo.study.layout import layout_points
from assistdlo.study.planner import count_crossings_batch, drag, drag_many, plan_move

R = 0.006
BOUNDS = (-0.08, 0.88, -0.48, 0.48)


def _layout(seed, k):
    return layout_points(36, 1.2, R, np.array([0.45, 0.0]), seed, k)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_batch_crossing_count_is_the_ground_truth_count(k):
    for seed in range(4):
        xy = _layout(seed, k)[:, :2]
        # 1.2 m / 36 = 33 mm segments: index separation 2 is the ground truth's 8 radii (48 mm) rule
        assert count_crossings_batch(xy[None])[0] == len(find_crossings_2d(xy, 8 * R)) == k


def test_drag_moves_the_grasped_joint_and_never_stretches_the_rope():
    xy = _layout(3, 2)[:, :2]
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    carries = np.array([[0.0, 0.0], [0.2, 0.0], [-0.1, 0.25], [0.0, -0.3]])
    pred = drag(xy, 10, carries)  # (4, 37, 2)
    assert pred.shape == (4, 37, 2)
    np.testing.assert_allclose(pred[:, 10], xy[10] + carries, atol=1e-12)
    np.testing.assert_array_equal(pred[0], xy)  # no carry: nothing moves
    assert np.all(np.linalg.norm(np.diff(pred, axis=1), axis=2) <= seg + 1e-12)
    # a short carry leaves the slack far end where it lay
    np.testing.assert_array_equal(drag(xy, 10, np.array([[0.005, 0.0]]))[0, 30:], xy[30:])


def _all_pairs_reference(xy):
    """The crossing test on every non-neighbouring pair (the planner's definition), (C,)."""
    n = xy.shape[1] - 1
    i, j = np.triu_indices(n, k=2)
    p, r = xy[:, i], xy[:, i + 1] - xy[:, i]
    q, w = xy[:, j], xy[:, j + 1] - xy[:, j]
    den = r[..., 0] * w[..., 1] - r[..., 1] * w[..., 0]
    qp = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = (qp[..., 0] * w[..., 1] - qp[..., 1] * w[..., 0]) / den
        tb = (qp[..., 0] * r[..., 1] - qp[..., 1] * r[..., 0]) / den
    return ((np.abs(den) > 1e-15) & (ta >= 0) & (ta < 1) & (tb >= 0) & (tb < 1)).sum(axis=1)


def _random_ropes(rng, n_ropes, n_points, seg_m, wiggle):
    ang = np.cumsum(rng.normal(0.0, wiggle, (n_ropes, n_points - 1)), axis=1)
    steps = seg_m * rng.uniform(0.5, 1.0, (n_ropes, n_points - 1, 1)) * np.stack([np.cos(ang), np.sin(ang)], -1)
    return np.concatenate([np.zeros((n_ropes, 1, 2)), np.cumsum(steps, axis=1)], axis=1) + rng.normal(0, 1, 2)


def test_broad_phase_crossing_count_equals_the_all_pairs_test_exactly():
    # the broad phase (midpoint distances) must drop only pairs the exact test rejects: equal counts,
    # for tangled random walks, grid-snapped ones (collinear overlaps, crossings through vertices,
    # touching segments), long segments (the bound gives up: every pair is tested) and NaN points
    rng = np.random.default_rng(14)
    checked = 0
    for case in range(120):
        seg_m = 10 ** rng.uniform(-3, 0.5)
        xy = _random_ropes(rng, int(rng.integers(1, 300)), int(rng.integers(2, 50)), seg_m, rng.uniform(0.2, 2.5))
        if case % 4 == 0:
            xy = np.round(xy / seg_m * 2) * seg_m / 2
        if case % 10 == 0:
            xy[0, len(xy[0]) // 2, 0] = np.nan
        got, want = count_crossings_batch(xy), _all_pairs_reference(xy)
        assert got.dtype == want.dtype and got.shape == want.shape
        np.testing.assert_array_equal(got, want)
        checked += int(want.sum())
    assert checked > 1000  # the ropes are tangled: the test compares real crossings, not zeros


def _drag_reference(xy, joint, carry):
    """Follow-the-leader, one joint after the other (the planner's definition), (C, N, 2)."""
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    out = np.broadcast_to(xy, (len(carry), *xy.shape)).copy()
    out[:, joint] = xy[joint] + carry
    for step, rng in ((1, range(joint + 1, len(xy))), (-1, range(joint - 1, -1, -1))):
        for i in rng:
            prev = out[:, i - step]
            v = xy[i] - prev
            d = np.linalg.norm(v, axis=1)
            rest = seg[i - 1] if step == 1 else seg[i]
            taut = d > rest
            out[taut, i] = prev[taut] + v[taut] * (rest / d[taut])[:, None]
    return out


def test_drag_many_is_the_joint_by_joint_drag_to_the_bit():
    xy = _layout(2, 3)[:, :2]
    carries = np.random.default_rng(3).normal(0.0, 0.15, (25, 2))
    carries[0] = 0.0
    joints = np.array([0, 1, 7, 18, 35, 36])
    many = drag_many(xy, joints, carries)
    assert many.shape == (len(joints), 25, 37, 2)
    for a, joint in enumerate(joints):
        assert many[a].tobytes() == _drag_reference(xy, int(joint), carries).tobytes()
        assert drag(xy, int(joint), carries).tobytes() == many[a].tobytes()


def test_the_plan_for_a_single_loop_removes_its_crossing_without_pulling_through_it():
    xy = _layout(1, 1)[:, :2]
    from assistdlo.study.layout import crossings

    (over, _under), = crossings(_layout(1, 1), R)
    move = plan_move(xy, [(int(over), 0)], BOUNDS, reach_m=0.25, carry_lengths_m=(0.05, 0.1, 0.2, 0.3),
                     n_directions=16, effort_per_m=0.5, drag_per_m=0.3, hold_m=0.02)
    assert move is not None and move.predicted_crossings == 0
    pred = drag(xy, move.joint, move.carry_m[None])[0]
    assert count_crossings_batch(pred[None])[0] == 0
    far = slice(over + 2, None) if move.joint <= over else slice(0, over)
    assert np.linalg.norm(pred[far] - xy[far], axis=1).max(initial=0.0) <= 0.02 + 1e-12


def _trials(cells):
    rows = []
    for (mode, group, rope), (ok, n) in cells.items():
        rows += [{"mode": mode, "expertise": group, "rope": rope, "success": i < ok,
                  "completion_time_s": 60.0 if i < ok else 180.0, "disturbance_max_m": 0.01} for i in range(n)]
    return pd.DataFrame(rows)


def test_candidate_against_the_best_fixed_mode_per_group():
    t = _trials({("PT", "naive", "Green"): (1, 4), ("VA", "naive", "Green"): (3, 4),
                 ("adaptive", "naive", "Green"): (3, 4),
                 ("PT", "expert", "Green"): (4, 4), ("VA", "expert", "Green"): (2, 4),
                 ("adaptive", "expert", "Green"): (0, 4)})
    table, verdict = against_best_fixed(t, ["PT", "VA"], "adaptive")
    g = table[table.rope == "all"].set_index("expertise")
    assert g.at["naive", "best_fixed"] == "VA" and g.at["expert", "best_fixed"] == "PT"
    assert g.at["naive", "diff"] == 0.0 and bool(g.at["naive", "as_good_within_ci"])
    # 0/4 vs 4/4, Newcombe (1998) method 10: upper = d + sqrt((u1 - p1)^2 + (p2 - l2)^2) with the
    # Wilson bounds u1 = z^2/(n + z^2) = 3.8415/7.8415 = 0.4899 (0/4) and l2 = n/(n + z^2) = 0.5101
    # (4/4): -1 + sqrt(2 * 0.4899^2) = -0.3072
    assert g.at["expert", "diff"] == -1.0
    assert g.at["expert", "diff_ci_high"] == pytest.approx(-0.3072, abs=1e-4)
    assert not verdict["both_groups_as_good"]
    # pooled: PT 5/8, VA 5/8, adaptive 3/8: not better than every fixed mode, by 0.25
    assert not verdict["beats_every_fixed_pooled"]
    assert verdict["shortfall"]["pooled_diff"] == pytest.approx(-0.25)


def test_sensitivity_rows_show_the_change_from_the_base_run():
    base = _trials({("VA", "naive", "Green"): (2, 4)})
    var = _trials({("VA", "naive", "Green"): (3, 4)})
    t = sensitivity_table(base, {("visual_depth_factor", 0.5): var}, ["VA"])
    r = t.iloc[0]
    assert (r.assumption, r.factor, r["mode"]) == ("visual_depth_factor", 0.5, "VA")
    assert r.success_change == pytest.approx(0.25) and r.tct_change_s == pytest.approx(0.0)
