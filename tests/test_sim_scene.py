"""Synthetic RGB-D rope scenes: geometry, rendering, ground truth, determinism and errors."""

from __future__ import annotations

import hashlib
import itertools

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from assistdlo.errors import InputError
from assistdlo.params import SimParams
from assistdlo.ropes import load_ropes
from assistdlo.sim.scene import (
    SHAPES,
    Scene,
    default_ee_poses,
    intrinsics,
    look_at,
    main_camera_pose,
    make_centreline,
    make_scene,
    render,
    tube_surface_depth,
    wrist_camera_pose,
)
from assistdlo.types import Pose

K640 = intrinsics(640, 360)


def _hash(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def knot() -> Scene:
    return make_scene("Blue", "knot", seed=2)


@pytest.fixture(scope="module")
def s_curve() -> Scene:
    return make_scene("Orange", "s_curve", seed=5)


# ----------------------------------------------------------------------------- geometry
@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("rope", ["Blue", "Green", "Red", "Orange"])
def test_centreline_length_spacing_and_rest_on_table(rope, shape):
    p = SimParams()
    sc = make_scene(rope, shape, seed=7, params=p)
    seg = np.linalg.norm(np.diff(sc.centreline, axis=0), axis=1)
    assert abs(seg.sum() - p.visible_length_m) <= 0.01 * p.visible_length_m
    assert seg.max() <= 0.002
    r = load_ropes()[rope].radius_m
    assert sc.radius_m == r
    z = sc.centreline[:, 2] - sc.table_height_m
    # the tube rests on the table: lowest centre at exactly r, nothing below
    assert z.min() == pytest.approx(r, abs=1e-9)
    if shape != "knot":
        np.testing.assert_allclose(z, r, atol=1e-9)


def _segment_crossings(xy: np.ndarray, exclude: int):
    """Brute-force 2D segment intersections (i, j, a, b): point = p_i + a (p_i+1 - p_i)."""
    p, d = xy[:-1], np.diff(xy, axis=0)
    n = len(p)
    i, j = np.triu_indices(n, k=exclude)
    den = d[i, 0] * d[j, 1] - d[i, 1] * d[j, 0]
    qp = p[j] - p[i]
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (qp[:, 0] * d[j, 1] - qp[:, 1] * d[j, 0]) / den
        b = (qp[:, 0] * d[i, 1] - qp[:, 1] * d[i, 0]) / den
    hit = (a >= 0) & (a < 1) & (b >= 0) & (b < 1)
    return i[hit], j[hit], a[hit], b[hit]


def _tube_clearance(pts: np.ndarray, exclude_arc: float) -> float:
    """Smallest 3D distance between centreline points more than exclude_arc apart (arc)."""
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    dist = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    far = np.abs(s[:, None] - s[None]) > exclude_arc
    return float(dist[far].min())


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_knot_crossings_lifted_and_tube_never_self_intersects(seed):
    sc = make_scene("Red", "knot", seed=seed)
    d = 2 * sc.radius_m
    pts = sc.centreline
    i, j, a, b = _segment_crossings(pts[:, :2], exclude=10)
    assert len(i) >= 3  # an overhand knot's diagram has three crossings
    for ii, jj, aa, bb in zip(i, j, a, b, strict=True):
        zi = pts[ii, 2] + aa * (pts[ii + 1, 2] - pts[ii, 2])
        zj = pts[jj, 2] + bb * (pts[jj + 1, 2] - pts[jj, 2])
        assert abs(zi - zj) >= 0.8 * d
    # over/under alternates along the rope (a real knot, not three loose overlaps)
    enc = sorted([(ii, pts[ii, 2] > pts[jj, 2]) for ii, jj in zip(i, j, strict=True)]
                 + [(jj, pts[jj, 2] > pts[ii, 2]) for ii, jj in zip(i, j, strict=True)])
    overs = [o for _, o in enc]
    assert all(x != y for x, y in itertools.pairwise(overs))
    # Scene.crossings lists the same crossings as (over, under), over being higher
    assert len(sc.crossings) == len(i)
    assert np.all(pts[sc.crossings[:, 0], 2] - pts[sc.crossings[:, 1], 2] >= 0.8 * d)
    found = {tuple(sorted(x)) for x in zip(i, j, strict=True)}
    for over, under in sc.crossings:
        assert any(abs(min(over, under) - a_) <= 1 and abs(max(over, under) - b_) <= 1
                   for a_, b_ in found)
    # tubes of radius r never overlap (pairs closer than 2 diameters along the rope are neighbours)
    assert _tube_clearance(pts, exclude_arc=2 * d) >= d * (1 - 1e-3)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), shape=st.sampled_from(SHAPES),
       rope=st.sampled_from(["Blue", "Green", "Red", "Orange"]),
       length=st.floats(0.5, 1.0))
def test_any_seed_gives_a_valid_rope(seed, shape, rope, length):
    min_knot = SimParams().knot_min_length_diameters * load_ropes()[rope].diameter_m
    if shape == "knot" and length < min_knot:
        with pytest.raises(InputError, match="too short for a loose knot"):
            make_scene(rope, shape, seed=seed, length_m=length)
        length = min_knot
    sc = make_scene(rope, shape, seed=seed, length_m=length)
    seg = np.linalg.norm(np.diff(sc.centreline, axis=0), axis=1)
    assert abs(seg.sum() - length) <= 0.01 * length and seg.max() <= 0.002
    d = 2 * sc.radius_m
    assert _tube_clearance(sc.centreline, 2 * d) >= d * (1 - 1e-3)
    n_cross = len(_segment_crossings(sc.centreline[:, :2], exclude=10)[0])
    assert n_cross == (3 if shape == "knot" else 0)
    assert sc.centreline[:, 2].min() - sc.table_height_m == pytest.approx(sc.radius_m, abs=1e-9)


@pytest.mark.parametrize("shape", ["straight", "s_curve"])
def test_unknotted_shapes_do_not_cross(shape):
    for seed in range(3):
        sc = make_scene("Green", shape, seed=seed)
        assert len(_segment_crossings(sc.centreline[:, :2], exclude=10)[0]) == 0
        assert len(sc.crossings) == 0
        assert _tube_clearance(sc.centreline, 4 * sc.radius_m) >= 2 * sc.radius_m


def test_make_centreline_direct():
    pts = make_centreline("s_curve", 0.6, 0.005, np.random.default_rng(0), spacing_m=0.001)
    assert pts.ndim == 2 and pts.shape[1] == 3
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert seg.sum() == pytest.approx(0.6, rel=1e-3)
    assert seg.max() <= 0.001 + 1e-12
    knot = make_centreline("knot", 0.9, 0.006, np.random.default_rng(1), table_height_m=0.1)
    assert knot[:, 2].min() == pytest.approx(0.106, abs=1e-9)


def test_distractors_keep_clear_of_the_rope(s_curve):
    p = SimParams()
    assert len(s_curve.distractors) == 3
    for obj in s_curve.distractors:
        dist = np.min(np.linalg.norm(s_curve.centreline[:, :2] - np.asarray(obj.centre_xy), axis=1))
        assert dist >= obj.footprint_radius_m + p.distractor_clearance_m
        hue_rope = cv2.cvtColor(np.uint8([[s_curve.rope.colour_rgb]]), cv2.COLOR_RGB2HSV)[0, 0, 0]
        hue_obj = cv2.cvtColor(np.uint8([[obj.colour_rgb]]), cv2.COLOR_RGB2HSV)[0, 0, 0]
        dh = abs(int(hue_rope) - int(hue_obj))
        assert min(dh, 180 - dh) >= 40  # OpenCV hue is 0-180: >= 80 degrees apart


# ----------------------------------------------------------------------------- determinism
def test_scene_and_render_are_deterministic():
    a = make_scene("Blue", "knot", seed=11)
    b = make_scene("Blue", "knot", seed=11)
    c = make_scene("Blue", "knot", seed=12)
    assert _hash(a.centreline, a.table_texture) == _hash(b.centreline, b.table_texture)
    assert a.distractors == b.distractors
    assert _hash(a.centreline) != _hash(c.centreline)
    T = wrist_camera_pose(default_ee_poses(a)["left"])
    va, vb = render(a, T, K640, seed=4), render(b, T, K640, seed=4)
    vc = render(a, T, K640, seed=5)
    key = lambda v: _hash(v.frame.rgb, v.depth_mm, v.mask, v.centreline_px, v.centreline_visible)  # noqa: E731
    assert key(va) == key(vb)
    assert _hash(va.frame.rgb) != _hash(vc.frame.rgb)
    assert _hash(va.mask) == _hash(vc.mask)  # ground truth is noise-free


# ----------------------------------------------------------------------------- cameras
def test_look_at_optical_frame():
    T = look_at([1.0, 0.0, 0.5], [0.0, 0.0, 0.5])
    R = T[:3, :3]
    np.testing.assert_allclose(R[:, 2], [-1, 0, 0], atol=1e-12)  # z forward
    np.testing.assert_allclose(R[:, 1], [0, 0, -1], atol=1e-12)  # y down
    np.testing.assert_allclose(R[:, 0], [0, 1, 0], atol=1e-12)  # x right (looking along -x)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_look_at_straight_down_uses_world_y_as_up():
    T = look_at([0.4, 0.1, 0.5], [0.4, 0.1, 0.0])
    R = T[:3, :3]
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_intrinsics_fov():
    K = intrinsics(1280, 720, 90.0)
    # hfov 90 deg: fx = (W/2) / tan(45 deg) = 640
    assert K[0, 0] == pytest.approx(640.0) and K[1, 1] == pytest.approx(640.0)
    assert (K[0, 2], K[1, 2]) == (639.5, 359.5)


@pytest.mark.parametrize("shape", SHAPES)
def test_default_wrist_cameras_look_down_and_each_see_part(shape):
    p = SimParams()
    sc = make_scene("Blue", shape, seed=3)
    ee = default_ee_poses(sc)
    vis = {}
    for arm in ("left", "right"):
        T = wrist_camera_pose(ee[arm])
        # optical axis = gripper approach axis (EE z), pointing down
        np.testing.assert_allclose(T[:3, 2], ee[arm].as_matrix()[:3, 2], atol=1e-12)
        assert T[2, 2] == pytest.approx(-1.0)
        assert 0.35 <= T[2, 3] - sc.table_height_m <= 0.45
        np.testing.assert_allclose(T[2, 3] - sc.table_height_m, p.wrist_camera_height_m)
        vis[arm] = render(sc, T, K640, camera=arm).centreline_visible
    for arm in ("left", "right"):
        assert 0.2 < vis[arm].mean() < 0.95
    union = (vis["left"] | vis["right"]).mean()
    assert union > max(vis["left"].mean(), vis["right"].mean())
    assert union > 0.85  # a 0.8 m straight rope is longer than the two short image sides


def test_main_camera_sees_the_whole_rope(s_curve):
    v = render(s_curve, main_camera_pose(s_curve), K640, camera="main")
    assert v.centreline_visible.mean() > 0.9


# ----------------------------------------------------------------------------- rendering
def _top_down(scene: Scene, height_m: float = 0.4) -> np.ndarray:
    c = scene.centreline.mean(axis=0)
    return look_at([c[0], c[1], scene.table_height_m + height_m], [c[0], c[1], scene.table_height_m])


@pytest.mark.parametrize("size", [(640, 360), (1280, 720)])
def test_view_dtypes_and_shapes(knot, size):
    w, h = size
    K = intrinsics(w, h)
    v = render(knot, _top_down(knot), K, width=w, height=h, stamp=1.5, camera="right")
    n = len(knot.centreline)
    assert v.frame.rgb.shape == (h, w, 3) and v.frame.rgb.dtype == np.uint8
    assert v.frame.depth_m.shape == (h, w) and v.frame.depth_m.dtype == np.float32
    assert v.depth_mm.shape == (h, w) and v.depth_mm.dtype == np.uint16
    assert v.mask.shape == (h, w) and v.mask.dtype == bool
    assert v.centreline_px.shape == (n, 2) and v.centreline_px.dtype == np.float64
    assert v.centreline_visible.shape == (n,) and v.centreline_visible.dtype == bool
    assert v.frame.stamp == 1.5 and v.frame.camera == "right"
    valid = v.depth_mm > 0
    np.testing.assert_array_equal(np.isnan(v.frame.depth_m), ~valid)
    np.testing.assert_allclose(v.frame.depth_m[valid], v.depth_mm[valid] * 1e-3, rtol=1e-6)
    assert 0.01 < valid.mean() and valid.mean() > 0.9  # dropouts only near edges


def test_projection_matches_opencv_and_lies_on_mask(s_curve):
    T = wrist_camera_pose(default_ee_poses(s_curve)["left"])
    v = render(s_curve, T, K640)
    T_cw = np.linalg.inv(T)
    rvec = Rotation.from_matrix(T_cw[:3, :3]).as_rotvec()
    uv, _ = cv2.projectPoints(s_curve.centreline, rvec, T_cw[:3, 3], K640, None)
    vis = v.centreline_visible
    assert vis.sum() > 100
    np.testing.assert_allclose(v.centreline_px[vis], uv[vis, 0], atol=1e-6)
    iu, iv = np.rint(uv[vis, 0]).astype(int).T
    assert v.mask[iv, iu].all()
    # every rope pixel is within the projected tube: distance to the projected centreline
    # <= projected radius (f r / z, z >= 0.39 m here) + 1 px of pixel rounding
    vv, uu = np.nonzero(v.mask)
    proj = uv[:, 0]
    d = np.min(np.hypot(uu[:, None] - proj[None, :, 0], vv[:, None] - proj[None, :, 1]), axis=1)
    z_min = (s_curve.centreline @ T_cw[:3, :3].T + T_cw[:3, 3])[:, 2].min()
    assert d.max() <= K640[0, 0] * s_curve.radius_m / z_min + 1.0
    # and the mask is not thinner than the tube: about 2 f r / z pixels wide
    width_px = v.mask.sum() / (vis.sum() * 0.0015 * K640[0, 0] / 0.4)
    assert width_px == pytest.approx(2 * K640[0, 0] * s_curve.radius_m / 0.394, rel=0.25)


def test_depth_at_visible_centreline_is_the_tube_surface(s_curve):
    """Depth noise std is depth_noise_m * z^2 = 1 mm * 0.4^2 = 0.16 mm at 0.4 m; values are
    rounded to 1 mm (error <= 0.5 mm); the pixel centre is up to 0.71 px = 0.85 mm off the
    projected centre, moving the tube surface by <= 0.85^2 / (2 r) = 0.1 mm. Tolerance:
    0.5 mm + 5 sigma (0.8 mm) + 0.2 mm = 1.5 mm."""
    p = SimParams()
    T = wrist_camera_pose(default_ee_poses(s_curve)["right"])
    v = render(s_curve, T, K640, seed=9)
    T_cw = np.linalg.inv(T)
    cam = s_curve.centreline @ T_cw[:3, :3].T + T_cw[:3, 3]
    tang = np.gradient(cam, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    vis = np.flatnonzero(v.centreline_visible)
    # a ray through the axis at angle alpha enters the tube r / sin(alpha) before the axis
    dist = np.linalg.norm(cam[vis], axis=1)
    sin_a = np.linalg.norm(np.cross(cam[vis] / dist[:, None], tang[vis]), axis=1)
    z_surf = cam[vis, 2] * (1 - s_curve.radius_m / (sin_a * dist))
    np.testing.assert_allclose(tube_surface_depth(s_curve, T)[vis], z_surf, atol=1e-9)
    iu, iv = np.rint(v.centreline_px[vis]).astype(int).T
    d = v.depth_mm[iv, iu]
    ok = d > 0
    assert ok.mean() > 0.95  # the tube's centre is no depth edge
    sigma = p.depth_noise_m * z_surf.max() ** 2
    tol = 0.5e-3 + 5 * sigma + 0.2e-3
    err = d[ok] * 1e-3 - z_surf[ok]
    assert np.abs(err).max() <= tol
    # noise-free buffer: only the pixel-centre offset remains
    np.testing.assert_allclose(v.depth_true_m[iv, iu], z_surf, atol=0.2e-3)


def test_table_depth_and_noise_statistics(s_curve):
    """Far from everything the table is a plane: a straight-down camera at height H sees it at
    depth H. At H = 1.2005 m the noise std is 1 mm * 1.2005^2 = 1.441 mm, large against the
    1 mm rounding, which then adds variance 1/12 mm^2 (uniform): total std
    sqrt(1.441^2 + 1/12) = 1.470 mm; the mean stays H (std of the mean over 6400 pixels:
    0.018 mm)."""
    c = np.array([1.0, 0.6, 0.0])  # on the table (1.6 m square around (0.45, 0)), no objects
    H = 1.2005
    v = render(s_curve, look_at(c + np.array([0.0, 0.0, H]), c), K640, seed=1)
    d = v.depth_mm[140:220, 280:360].astype(float) * 1e-3  # +-0.14 m around c
    assert np.all(d > 0)
    np.testing.assert_allclose(v.depth_true_m[140:220, 280:360], H, atol=1e-6)
    assert abs(d.mean() - H) < 4 * 0.018e-3 + 1e-9
    sigma = 1e-3 * H**2
    assert d.std() == pytest.approx(np.sqrt(sigma**2 + 1e-6 / 12), rel=0.05)


def test_depth_edges_drop_out():
    """On depth edges (the rope's rim against the table) about depth_dropout_edge of the
    pixels are invalid; away from edges none are."""
    p = SimParams()
    sc = make_scene("Red", "straight", seed=4, n_distractors=0)
    v = render(sc, _top_down(sc), K640, seed=3)
    z = v.depth_true_m
    zz = np.nan_to_num(z, nan=1e3)
    rng_ = cv2.dilate(zz, np.ones((3, 3))) - cv2.erode(zz, np.ones((3, 3)))
    edge = rng_ > p.depth_edge_jump_m
    assert edge.sum() > 500
    assert (v.depth_mm[edge] == 0).mean() == pytest.approx(p.depth_dropout_edge, abs=0.05)
    assert (v.depth_mm[~edge] == 0).sum() == 0


def test_occlusion_at_knot_crossings(knot):
    T = _top_down(knot)
    v = render(knot, T, K640)
    assert len(knot.crossings) >= 3
    for over, under in knot.crossings:
        assert v.centreline_visible[over]
        assert not v.centreline_visible[under]
        iu, iv = np.rint(v.centreline_px[under]).astype(int)
        assert v.mask[iv, iu]  # the upper strand covers that pixel
        # the z-buffer there is about one diameter (lift) nearer than the lower tube's top
        T_cw = np.linalg.inv(T)
        z_under = (T_cw[:3, :3] @ knot.centreline[under] + T_cw[:3, 3])[2] - knot.radius_m
        assert z_under - v.depth_true_m[iv, iu] >= 0.8 * 2 * knot.radius_m


def test_distractor_occludes_rope_samples_behind_it(s_curve):
    """Look from low over a distractor's top at the rope behind it: those samples are hidden."""
    obj = s_curve.distractors[0]
    top = np.array([*obj.centre_xy, s_curve.table_height_m + obj.size_m[2] * 0.5])
    k = int(np.argmin(np.linalg.norm(s_curve.centreline[:, :2] - top[:2], axis=1)))
    target = s_curve.centreline[k]
    eye = target + 4.0 * (top - target)  # the distractor lies between eye and rope
    eye[2] = max(eye[2], s_curve.table_height_m + 0.05)
    v = render(s_curve, look_at(eye, target), K640)
    assert not v.centreline_visible[k]


def test_rgb_rope_is_saturated_table_is_not(s_curve):
    v = render(s_curve, wrist_camera_pose(default_ee_poses(s_curve)["left"]), K640)
    hsv = cv2.cvtColor(v.frame.rgb, cv2.COLOR_RGB2HSV)
    inner = cv2.erode(v.mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    back = ~cv2.dilate(v.mask.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    assert np.median(hsv[..., 1][inner]) > 150
    assert np.median(hsv[..., 1][back]) < 60
    # Lambertian shading: the rope's middle is brighter than its flanks (it looks round)
    assert hsv[..., 2][inner].std() > 5


# ----------------------------------------------------------------------------- errors
def test_errors_name_the_argument():
    with pytest.raises(InputError, match=r"unknown shape 'spiral'.*'straight', 's_curve' or 'knot'"):
        make_scene("Blue", "spiral")
    with pytest.raises(InputError, match=r"unknown rope 'Purple'.*'Blue'"):
        make_scene("Purple", "knot")
    sc = make_scene("Blue", "straight", seed=0, n_distractors=0)
    assert sc.distractors == ()
    T = _top_down(sc)
    with pytest.raises(InputError, match=r"K must have shape \(3, 3\)"):
        render(sc, T, np.eye(4))
    skew = K640.copy()
    skew[0, 1] = 0.5
    with pytest.raises(InputError, match=r"K must be \[\[fx, 0, cx\]"):
        render(sc, T, skew)
    with pytest.raises(InputError, match="K must be finite"):
        render(sc, T, np.full((3, 3), np.nan))
    bad = T.copy()
    bad[0, 3] = np.inf
    with pytest.raises(InputError, match="T_world_camera must be finite"):
        render(sc, bad, K640)
    with pytest.raises(InputError, match=r"T_world_camera must have shape \(4, 4\)"):
        render(sc, T[:3], K640)
    with pytest.raises(InputError, match="rotation"):
        render(sc, np.diag([2.0, 1, 1, 1]), K640)
    with pytest.raises(InputError, match=r"Pose\.position must be finite"):
        wrist_camera_pose(Pose(np.array([np.nan, 0, 0])))
    with pytest.raises(InputError, match=r"ee must be an assistdlo\.types\.Pose"):
        wrist_camera_pose(np.eye(4))
    with pytest.raises(InputError, match="width must be a positive integer"):
        intrinsics(0, 360)
    with pytest.raises(InputError, match="n_distractors must be an integer >= 0, got -1"):
        make_scene("Blue", n_distractors=-1)
    with pytest.raises(InputError, match="length_m must be a positive"):
        make_scene("Blue", length_m=-1.0)
    with pytest.raises(InputError, match="scene must be a Scene"):
        render("scene", T, K640)
    with pytest.raises(InputError, match="unknown shape"):
        make_centreline("loop", 1.0, 0.005, np.random.default_rng(0))


def test_demo_writes_contact_sheets(tmp_path):
    from assistdlo.params import load_params
    from assistdlo.sim.preview import demo

    p = load_params()
    lines = demo(tmp_path, p.sim)
    assert len(lines) == len(SHAPES)
    for shape in SHAPES:
        img = cv2.imread(str(tmp_path / "figures" / f"sim_{shape}.png"))
        assert img.shape == (3 * p.sim.height_px, 3 * p.sim.width_px, 3)
    assert "3 crossings" in lines[SHAPES.index("knot")]
