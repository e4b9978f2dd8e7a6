"""Accuracy of the whole pipeline on seeded synthetic scenes (issue 2, section 4).

For every rope colour (4) x shape (straight, s_curve, knot) x seed (0, 1):
both wrist views are rendered by :mod:`assistdlo.sim.scene` (default depth
noise), the colour segmenter is prompted on a separate reference scene of the
rope (seed 1000), and the two-camera estimator is run. Asserted, per the issue:

* 2D trace precision (nodes within 3 px of the projected visible centreline)
  >= 0.97 and recall (visible centreline samples within 3 px of a node) >= 0.95,
  per camera, for unknotted ropes;
* fused 3D mean distance from points to the true centreline <= 5 mm;
* fused coverage of the true centreline (samples within 1 cm of a fused point)
  strictly greater than either camera's alone where each camera sees only part.

Knotted scenes are reported (``pytest -s`` prints the table) and only
sanity-checked: crossings hide the lower strand, so recall there is lower.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("assistdlo.sim.scene")

from assistdlo.params import load_params
from assistdlo.sim.evaluate import SceneResult, evaluate_scene, reference_segmenter

ROPES = ("Blue", "Green", "Red", "Orange")
SHAPES = ("straight", "s_curve", "knot")
SEEDS = (0, 1)
CASES = [(r, s, k) for r in ROPES for s in SHAPES for k in SEEDS]


@pytest.fixture(scope="module")
def results() -> dict[tuple[str, str, int], SceneResult]:
    params = load_params()
    segs = {r: reference_segmenter(r, params) for r in ROPES}
    out = {c: evaluate_scene(c[0], c[1], c[2], params, segmenter=segs[c[0]]) for c in CASES}
    print("\nperception accuracy (P/R: 2D precision/recall at 3 px; cov: centreline within 1 cm)")
    for (r, s, k), res in out.items():
        print(f"  {r:6s} {s:8s} seed {k}: {res.summary()}")
    for shape in SHAPES:
        sel = [v for (_, s, _), v in out.items() if s == shape]
        p = np.mean([v.precision[c] for v in sel for c in v.precision])
        rec = np.mean([v.recall[c] for v in sel for c in v.recall])
        err = np.mean([v.fused_error_m for v in sel])
        cov = np.mean([v.fused_coverage for v in sel])
        print(f"  mean {shape:8s}: P={p:.3f} R={rec:.3f} fused err={1e3 * err:.2f} mm cov={cov:.3f}")
    return out


@pytest.mark.slow
@pytest.mark.parametrize("case", [c for c in CASES if c[1] != "knot"], ids=lambda c: f"{c[0]}-{c[1]}-{c[2]}")
def test_trace_precision_and_recall_unknotted(results, case) -> None:
    res = results[case]
    for cam in ("left", "right"):
        assert res.precision[cam] >= 0.97, (cam, res.summary())
        assert res.recall[cam] >= 0.95, (cam, res.summary())


@pytest.mark.slow
@pytest.mark.parametrize("case", [c for c in CASES if c[1] != "knot"], ids=lambda c: f"{c[0]}-{c[1]}-{c[2]}")
def test_fused_points_lie_on_the_centreline(results, case) -> None:
    res = results[case]
    assert res.state is not None and not res.state.is_empty
    assert res.fused_error_m <= 0.005, res.summary()
    assert set(res.state.sources) == {"left", "right"}


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}-{c[1]}-{c[2]}")
def test_two_cameras_cover_more_than_either(results, case) -> None:
    res = results[case]
    partial = all(0.05 < res.visible_share[c] < 0.95 for c in ("left", "right"))
    if not partial:
        pytest.skip(f"a camera sees all or none of the rope: {res.visible_share}")
    assert res.fused_coverage > max(res.coverage["left"], res.coverage["right"]), res.summary()


@pytest.mark.slow
@pytest.mark.parametrize("case", [c for c in CASES if c[1] == "knot"], ids=lambda c: f"{c[0]}-{c[2]}")
def test_knotted_scenes_sanity(results, case) -> None:
    """Knots: reported, not held to the unknotted targets; the trace must still be mostly right."""
    res = results[case]
    for cam in ("left", "right"):
        assert res.precision[cam] >= 0.8, res.summary()
        assert res.recall[cam] >= 0.5, res.summary()
    assert res.fused_error_m <= 0.02, res.summary()
    assert res.fused_coverage >= 0.8, res.summary()


@pytest.mark.slow
def test_perception_is_deterministic() -> None:
    params = load_params()
    seg = reference_segmenter("Green", params)
    a = evaluate_scene("Green", "knot", 1, params, segmenter=seg)
    b = evaluate_scene("Green", "knot", 1, params, segmenter=seg)
    assert a.state.coarse.tobytes() == b.state.coarse.tobytes()
    assert a.state.fine.tobytes() == b.state.fine.tobytes()
    for cam in ("left", "right"):
        assert a.observations[cam].nodes_px.tobytes() == b.observations[cam].nodes_px.tobytes()
        assert a.observations[cam].mask.tobytes() == b.observations[cam].mask.tobytes()


def test_metrics_hand_computed() -> None:
    from assistdlo.sim.evaluate import cloud_metrics, trace_metrics

    x = np.arange(100.0)
    cl = np.column_stack([x, np.zeros(100)])
    visible = x < 50
    nodes = np.array([[10.0, 1.0], [20.0, 5.0], [60.0, 0.0]])
    prec, rec = trace_metrics(nodes, cl, visible, 3.0)
    # (10, 1) is 1 px off; (20, 5) 5 px; (60, 0) is 11 px from the visible part (ends at x = 49)
    assert prec == pytest.approx(1 / 3)
    # visible samples within 3 px of (10, 1): |x - 10| <= sqrt(8) -> x = 8..12, 5 of 50
    assert rec == pytest.approx(5 / 50)
    cl3 = np.column_stack([x * 0.001, np.zeros(100), np.zeros(100)])  # 99 mm along x
    pts = np.array([[0.0105, 0.002, 0.0], [0.05, 0.0, 0.004]])
    err, cov = cloud_metrics(pts, cl3, tol_m=0.01)
    assert err == pytest.approx(0.003)  # mean of 2 mm and 4 mm
    # samples within 10 mm: |x - 10.5| <= sqrt(100 - 4) = 9.80 -> x = 1..20 mm (20 samples),
    # |x - 50| <= sqrt(100 - 16) = 9.17 -> x = 41..59 mm (19 samples)
    assert cov == pytest.approx(39 / 100)
