"""Back-projection, task-frame transform, fusion and the per-camera pipeline."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assistdlo.errors import InputError
from assistdlo.params import load_params
from assistdlo.perception.fusion import RopeFusion, voxel_downsample
from assistdlo.perception.pipeline import CameraPipeline, Observation, RopeEstimator
from assistdlo.perception.project import backproject, depth_at, to_world
from assistdlo.perception.segment import ColourModelSegmenter
from assistdlo.types import CameraFrame

PARAMS = load_params()
PP = PARAMS.perception
RAW = replace(PP, surface_offset_m=0.0)  # surface points, no radius correction
K = np.array([[500.0, 0.0, 320.0], [0.0, 400.0, 180.0], [0.0, 0.0, 1.0]])
H, W = 360, 640


def plane(z: float) -> np.ndarray:
    return np.full((H, W), z, np.float32)


def test_backproject_hand_computed() -> None:
    # u=420, v=280: x = (420-320)/500 * 0.5 = 0.1, y = (280-180)/400 * 0.5 = 0.125, z = 0.5
    pts, ok = backproject(np.array([[420.0, 280.0], [320.0, 180.0]]), plane(0.5), K, RAW)
    assert ok.all()
    np.testing.assert_allclose(pts, [[0.1, 0.125, 0.5], [0.0, 0.0, 0.5]], atol=1e-7)


def test_surface_offset_moves_points_along_the_ray() -> None:
    # ray (0.2, 0.25, 1), |ray| = 1.05: the point moves 6 mm along it
    pts, _ = backproject(np.array([[420.0, 280.0]]), plane(0.5), K, PP)
    expected = np.array([0.1, 0.125, 0.5]) + PP.surface_offset_m * np.array([0.2, 0.25, 1.0]) / 1.05
    np.testing.assert_allclose(pts[0], expected, atol=1e-7)


def test_depth_window_median_skips_holes_and_outliers() -> None:
    d = plane(0.5)
    d[100, 100] = np.nan  # hole right at the node
    d[98:103, 98:100] = 0.9  # 10 of the 25 window pixels far: the median stays 0.5
    assert depth_at(np.array([[100.0, 100.0]]), d, PP)[0] == pytest.approx(0.5)
    # even count: 24 valid values, 12 at 0.4 and 12 at 0.6 -> median 0.5
    d2 = plane(0.6)
    d2[198:203, 198:200] = 0.4
    d2[198:200, 200] = 0.4
    d2[200, 200] = np.nan
    assert depth_at(np.array([[200.0, 200.0]]), d2, PP)[0] == pytest.approx(0.5, abs=1e-6)


def test_invalid_depths_drop_nodes() -> None:
    d = plane(0.5)
    d[0:20, 0:20] = 0.0  # a 16UC1 zero
    d[0:20, 100:120] = 3.0  # beyond depth_max_m
    d[0:20, 200:220] = np.nan
    nodes = np.array([[10.0, 10.0], [110.0, 10.0], [210.0, 10.0], [700.0, 10.0], [300.0, 100.0]])
    pts, ok = backproject(nodes, d, K, PP)
    assert ok.tolist() == [False, False, False, False, True]
    assert np.all(pts[~ok] == 0.0)


def test_mask_restricts_the_depth_window() -> None:
    d = plane(0.55)  # table
    d[:, 198:203] = 0.5  # a thin rope column, as wide as the window
    m = np.zeros((H, W), bool)
    m[:, 199:202] = True
    node = np.array([[200.0, 100.0]])
    assert depth_at(node, d, PP, m)[0] == pytest.approx(0.5)
    shifted = np.array([[201.0, 100.0]])  # window now covers 2 table columns of 5
    assert depth_at(shifted, d, PP, m)[0] == pytest.approx(0.5)


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(-0.3, 0.3), y=st.floats(-0.2, 0.2), z=st.floats(0.2, 1.5),
    f=st.floats(300.0, 900.0),
)
def test_project_backproject_round_trip(x, y, z, f) -> None:
    Kf = np.array([[f, 0.0, 319.5], [0.0, f, 179.5], [0.0, 0.0, 1.0]])
    u, v = f * x / z + 319.5, f * y / z + 179.5
    if not (0 <= u <= W - 1 and 0 <= v <= H - 1):
        return
    pts, ok = backproject(np.array([[u, v]]), plane(z), Kf, RAW)
    assert ok[0]
    np.testing.assert_allclose(pts[0], [x, y, z], atol=1e-5)


def test_to_world_hand_computed() -> None:
    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]  # 90 deg about z
    T[:3, 3] = [1.0, 2.0, 3.0]
    np.testing.assert_allclose(to_world(np.array([[1.0, 0.0, 0.0]]), T), [[1.0, 3.0, 3.0]])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"K": np.array([[np.nan, 0, 1], [0, 1, 1], [0, 0, 1]])}, "K must be finite"),
        ({"K": np.eye(2)}, r"K must have shape \(3, 3\)"),
        ({"K": np.diag([-1.0, 1.0, 1.0])}, "focal lengths must be > 0"),
        ({"depth_m": np.zeros((H, W), np.uint16)}, "float32 or float64"),
        ({"depth_m": np.zeros((H, W, 1), np.float32)}, "2-D"),
        ({"nodes_px": np.zeros((3, 3))}, r"nodes_px must have shape \(K, 2\)"),
        ({"nodes_px": np.array([[np.inf, 1.0]])}, "nodes_px must be finite"),
    ],
)
def test_backproject_bad_input(kwargs, match) -> None:
    args = {"nodes_px": np.array([[1.0, 1.0]]), "depth_m": plane(0.5), "K": K} | kwargs
    with pytest.raises(InputError, match=match):
        backproject(args["nodes_px"], args["depth_m"], args["K"], PP)


def test_empty_nodes_give_empty_points() -> None:
    pts, ok = backproject(np.zeros((0, 2)), plane(0.5), K, PP)
    assert pts.shape == (0, 3) and ok.shape == (0,)


# --------------------------------------------------------------------------- fusion
def line(x0: float, n: int = 100, y: float = 0.0) -> np.ndarray:
    return np.column_stack([x0 + 0.001 * np.arange(n), np.full(n, y), np.full(n, 0.8)])


def test_fusion_timeout_union_and_sources() -> None:
    f = RopeFusion(PP)
    f.add("left", 0.0, line(0.0))
    f.add("right", 0.5, line(0.2))
    both = f.state(0.9)
    assert both.sources == {"left": 0.0, "right": 0.5} and both.stamp == 0.5
    assert both.coarse[:, 0].min() < 0.01 and both.coarse[:, 0].max() > 0.29
    only_right = f.state(1.2)  # left is 1.2 s old > 1.0 s timeout
    assert only_right.sources == {"right": 0.5}
    assert only_right.coarse[:, 0].min() > 0.19
    assert not only_right.flags


def test_fusion_all_stale_and_never_fed() -> None:
    f = RopeFusion(PP)
    none = f.state(3.0)
    assert none.flags == {"empty"} and none.stamp == 3.0
    f.add("left", 0.0, line(0.0))
    stale = f.state(2.0)
    assert stale.flags == {"empty", "stale"} and stale.stamp == 0.0 and stale.is_empty


def test_fusion_ignores_older_cloud_and_accepts_empty() -> None:
    f = RopeFusion(PP)
    f.add("left", 1.0, line(0.0))
    f.add("left", 0.5, line(0.5))  # arrives late: ignored
    assert f.state(1.0).coarse[:, 0].max() < 0.11
    f.add("left", 1.1, np.zeros((0, 3)))  # the camera sees no rope now
    s = f.state(1.1)
    assert s.is_empty and s.sources == {"left": 1.1}


def test_voxel_downsample_counts_and_determinism() -> None:
    pts = line(0.0, 100)  # 99 mm of rope, 1 mm spacing
    coarse = voxel_downsample(pts, 0.01)
    fine = voxel_downsample(pts, 0.004)
    assert 10 <= len(coarse) <= 11  # 99 mm / 10 mm voxels, +1 for the grid offset
    assert 25 <= len(fine) <= 26  # 99 mm / 4 mm
    # sorted rows, byte-identical for a shuffled input
    rng = np.random.default_rng(0)
    again = voxel_downsample(pts[rng.permutation(len(pts))], 0.01)
    np.testing.assert_allclose(again, coarse, atol=1e-12)
    assert np.all(np.diff(coarse[:, 0]) > 0)


def test_fusion_bad_input() -> None:
    f = RopeFusion(PP)
    with pytest.raises(InputError, match=r"points_world must have shape \(N, 3\)"):
        f.add("left", 0.0, np.zeros((4, 2)))
    with pytest.raises(InputError, match="stamp must be finite"):
        f.add("left", float("nan"), line(0.0))
    with pytest.raises(InputError, match="camera must be a non-empty string"):
        f.add("", 0.0, line(0.0))


# --------------------------------------------------------------------------- pipeline
def rope_frame(camera: str = "left", stamp: float = 0.0, rope: bool = True) -> tuple[CameraFrame, np.ndarray]:
    """A blue rope (10 px, shaded) on a beige table, depth 0.4 m (rope top) / 0.412 m (table)."""
    rng = np.random.default_rng(5)
    img = np.array([176.0, 164.0, 148.0]) + rng.normal(0, 3, (H, W, 3))
    depth = plane(0.412)
    cl = np.column_stack([np.linspace(60, 580, 500), 180 + 60 * np.sin(np.linspace(0, 6, 500))])
    m = np.zeros((H, W), np.uint8)
    if rope:
        cv2.polylines(m, [np.rint(cl).astype(np.int32)], False, 1, thickness=10)
        shade = 0.6 + 0.4 * np.clip(cv2.distanceTransform(m, cv2.DIST_L2, 3) / 5, 0, 1)
        img[m > 0] = np.array([30.0, 80.0, 200.0]) * shade[m > 0, None]
        depth[m > 0] = 0.4
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.0, 1.0]
    frame = CameraFrame(stamp, camera, np.clip(img, 0, 255).astype(np.uint8), depth, K, T)
    return frame, cl


def test_camera_pipeline_on_a_synthetic_frame() -> None:
    frame, cl = rope_frame()
    pipe = CameraPipeline("left", PP)  # unprompted colour segmenter: M = B(I)
    obs = pipe.process(frame)
    assert isinstance(obs, Observation)
    assert obs.points_world.shape[1] == 3 and len(obs.points_world) == len(obs.nodes_px) > 200
    assert set(obs.timings_s) == {"mask", "trace", "traverse", "project"}
    assert len(obs.traversal.paths) == 1 and not obs.traversal.crossings and not obs.implausible
    # every point: camera z = 0.4 + offset along the ray; world = camera + (0.1, 0, 1)
    cam = obs.points_world - [0.1, 0.0, 1.0]
    ray = np.column_stack([(obs.nodes_px[:, 0] - 320) / 500, (obs.nodes_px[:, 1] - 180) / 400,
                           np.ones(len(cam))])
    expect = 0.4 * ray + PP.surface_offset_m * ray / np.linalg.norm(ray, axis=1, keepdims=True)
    np.testing.assert_allclose(cam, expect, atol=1e-6)
    d = np.min(np.linalg.norm(obs.nodes_px[:, None] - cl[None], axis=2), axis=1)
    assert np.mean(d <= 3) >= 0.97


def test_prompted_pipeline_and_estimator_fuse_two_cameras() -> None:
    fl, cl = rope_frame("left", 0.0)
    fr, _ = rope_frame("right", 0.1)
    seg = ColourModelSegmenter.from_rgb(fl.rgb, cl[::100], params=PP)
    est = RopeEstimator(PP, segmenters={"left": seg})
    ol = est.process(fl)
    orr = est.process(fr)
    assert not ol.is_empty and not orr.is_empty
    s = est.state(0.5)
    assert s.sources == {"left": 0.0, "right": 0.1} and not s.flags
    assert len(s.fine) > len(s.coarse) > 10
    assert est.state(1.05).sources == {"right": 0.1}


def test_all_background_frame_gives_empty_state_not_error() -> None:
    frame, _ = rope_frame(rope=False)
    est = RopeEstimator(PP)
    obs = est.process(frame)
    assert obs.is_empty and obs.trace is not None and obs.trace.is_empty
    assert not obs.mask.any()
    assert est.state(0.0).is_empty


def test_frame_without_depth_gives_trace_but_no_points() -> None:
    frame, _ = rope_frame()
    nodepth = CameraFrame(0.0, "left", frame.rgb, None, K, np.eye(4))
    obs = CameraPipeline("left", PP).process(nodepth)
    assert obs.is_empty and obs.trace is not None and not obs.trace.is_empty


def test_pipeline_camera_mismatch_and_unknown_camera() -> None:
    frame, _ = rope_frame("right")
    with pytest.raises(InputError, match="this pipeline is for 'left'"):
        CameraPipeline("left", PP).process(frame)
    main, _ = rope_frame("main")
    with pytest.raises(InputError, match="'main' is not one of 'left' or 'right'"):
        RopeEstimator(PP).process(main)
    with pytest.raises(InputError, match="segmenters names camera"):
        RopeEstimator(PP, segmenters={"top": ColourModelSegmenter(PP)})


@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 10_000), n=st.integers(1, 300), voxel=st.floats(0.002, 0.05),
)
def test_voxel_downsample_invariants(seed, n, voxel) -> None:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-0.2, 0.2, (n, 3))
    out = voxel_downsample(pts, voxel)
    assert 1 <= len(out) <= n
    # one centroid per occupied voxel: each lies within a voxel diagonal of an input point
    d = np.min(np.linalg.norm(out[:, None] - pts[None], axis=2), axis=1)
    assert np.all(d <= np.sqrt(3) * voxel + 1e-12)
    # and every input point is within a voxel diagonal of some output
    d_in = np.min(np.linalg.norm(pts[:, None] - out[None], axis=2), axis=1)
    assert np.all(d_in <= np.sqrt(3) * voxel + 1e-12)
