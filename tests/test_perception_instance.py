"""Prompted instance segmentation and the mask confidence (synthetic photos)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from assistdlo.params import load_params
from assistdlo.perception.instance import foreground_mask, mask_confidence, segment_instance
from assistdlo.perception.single import perceive_image

PP = load_params().perception


def _scene(colours, curves, background=(12, 12, 12), size=(360, 480), width=10, seed=0) -> np.ndarray:
    """Cables (RGB colours) along ``curves`` on a plain background, lightly noisy."""
    h, w = size
    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.float64)
    img[:] = background
    img += rng.normal(0, 2, img.shape)
    for colour, curve in zip(colours, curves, strict=True):
        m = np.zeros((h, w), np.uint8)
        cv2.polylines(m, [np.rint(curve * 16).astype(np.int32)], False, 1, width, shift=4)
        shade = 0.6 + 0.4 * np.clip(cv2.distanceTransform(m, cv2.DIST_L2, 3) / (width / 2), 0, 1)
        img[m > 0] = np.asarray(colour, float) * shade[m > 0, None]
    return np.clip(img, 0, 255).astype(np.uint8)


def _sine(y0, amp, n=600, w=480):
    x = np.linspace(20, w - 20, n)
    return np.column_stack([x, y0 + amp * np.sin(x / 60.0)])


def _near(a: np.ndarray, b: np.ndarray, tol=3.0) -> float:
    return float(np.mean(cKDTree(b).query(a)[0] <= tol))


def test_prompts_choose_the_cable_not_its_colour() -> None:
    # two cables of the SAME colour crossing: only the prompted one comes back, whole
    a, b = _sine(180, 60), np.column_stack([np.linspace(20, 460, 600), np.linspace(60, 300, 600)])
    red = (200, 60, 60)
    rgb = _scene([red, red], [a, b])
    prompts = a[[100, 250, 400, 550]]
    res = perceive_image(rgb, PP, prompts_xy=prompts)
    assert res.mask_source == "instance" and not res.implausible
    nodes = res.trace.nodes_px
    assert _near(nodes, a) >= 0.97 and _near(a[5:-5], nodes) >= 0.95  # precision, recall on cable a
    assert _near(b[40:-40], nodes, 3.0) < 0.2  # cable b is not swallowed
    assert len(res.trace.paths) == 1  # one ordered path through both crossings
    assert len(res.crossings) == 1 and res.scene_crossings == 1
    (x,) = res.crossings
    assert sorted(x.paths) == [-1, 0] and not x.is_self  # with the other cable, which is not traced
    assert np.min(np.hypot(*(a - np.array(x.pixel_uv)).T)) < 5 and np.min(np.hypot(*(b - x.pixel_uv).T)) < 5


def test_prompt_near_a_crossing_is_outvoted_by_colour() -> None:
    a, b = _sine(180, 60), np.column_stack([np.full(400, 240.0), np.linspace(20, 340, 400)])
    rgb = _scene([(40, 90, 210), (220, 200, 40)], [a, b])
    i = int(np.argmin(np.abs(a[:, 0] - 240)))
    prompts = np.vstack([a[[80, 200, 500]], [[240.0, a[i, 1] + 3.0]]])  # the last one on the crossing
    res = perceive_image(rgb, PP, prompts_xy=prompts)
    assert _near(res.trace.nodes_px, a) >= 0.97


def test_implausible_mask_is_flagged_with_reasons() -> None:
    # a big bright panel covering 40 % of the image, prompted: not a rope
    rgb = np.full((200, 300, 3), 10, np.uint8)
    rgb[:, :120] = (200, 200, 190)
    res = perceive_image(rgb, PP, prompts_xy=np.array([[60.0, 100.0], [30.0, 50.0]]))
    assert res.implausible and res.trace.is_empty  # the blob is no strand: nothing, flagged
    assert "2 of 2 prompt(s) outside the mask" in res.confidence.reasons
    doc = res.to_json()
    assert doc["implausible"] is True and doc["confidence"]["reasons"]
    # a mask over 20 % of the image, or far wider than its traced tube, is implausible too
    big = np.zeros((200, 300), bool)
    big[:, :120] = True
    conf = mask_confidence(big, 200.0, 120.0, PP)
    assert conf.implausible and "covers 40% of the image" in conf.reasons[0]
    wide = np.zeros((200, 300), bool)
    wide[90:110, 20:280] = True
    assert "x its traced tube" in mask_confidence(wide, 260.0, 5.0, PP).reasons[0]


def test_confidence_counts_prompts_outside_the_mask() -> None:
    m = np.zeros((100, 100), bool)
    m[48:53, 10:90] = True
    conf = mask_confidence(m, 80.0, 5.0, PP, np.array([[50.0, 50.0], [50.0, 90.0]]))
    assert conf.prompts_covered == 0.5 and conf.implausible and "1 of 2 prompt" in conf.reasons[0]
    ok = mask_confidence(m, 80.0, 5.0, PP, np.array([[50.0, 50.0]]))
    assert not ok.implausible and abs(ok.area_ratio - 1.0) < 0.05  # 400 px over an 80 x 5 tube


def test_foreground_picks_value_on_a_dark_background_and_saturation_on_a_grey_table() -> None:
    a = _sine(180, 60)
    dark = _scene([(170, 120, 120)], [a])  # desaturated pink cord on black (the mBEST photos)
    grey = _scene([(30, 80, 200)], [a], background=(150, 150, 145))
    for rgb in (dark, grey):
        f = foreground_mask(rgb, PP)
        truth = np.zeros(f.shape, np.uint8)
        cv2.polylines(truth, [np.rint(a * 16).astype(np.int32)], False, 1, 10, shift=4)
        iou = (f & (truth > 0)).sum() / (f | (truth > 0)).sum()
        assert iou > 0.8, iou


def test_segment_instance_without_any_cable_is_empty() -> None:
    rgb = np.full((120, 160, 3), 128, np.uint8)
    res = segment_instance(rgb, np.array([[80.0, 60.0]]), PP)
    assert not res.mask.any() and res.traversal.paths == ()


def test_camera_pipeline_tracks_the_prompted_cable_among_same_coloured_ones() -> None:
    from assistdlo.perception.pipeline import CameraPipeline
    from assistdlo.perception.segment import ColourModelSegmenter
    from assistdlo.types import CameraFrame

    params = load_params(overrides={"perception": {"instance_tracking": True}}).perception
    red = (200, 60, 60)
    K = np.array([[400.0, 0, 240], [0, 400.0, 180], [0, 0, 1]])
    seg = None
    pipe = None
    for k in range(4):  # both cables drift a few pixels per frame
        a = _sine(180 + 3 * k, 60)
        b = np.column_stack([np.linspace(20, 460, 600), np.linspace(60, 300, 600) - 2 * k])
        rgb = _scene([red, red], [a, b], seed=k)
        if pipe is None:
            seg = ColourModelSegmenter.from_rgb(rgb, a[[100, 300, 500]], params=params)
            pipe = CameraPipeline("left", params, seg)
            pipe.prompt_frame(a[[100, 300, 500]])
        obs = pipe.process(CameraFrame(float(k), "left", rgb, np.full(rgb.shape[:2], 0.5, np.float32),
                                       K, np.eye(4)))
        nodes = obs.trace.nodes_px
        assert _near(nodes, a) >= 0.97 and _near(a[5:-5], nodes) >= 0.95, k
        assert _near(b[40:-40], nodes) < 0.2, k
        assert len(obs.points_world) > 100 and not obs.implausible
    # without instance tracking the colour mask swallows both cables
    plain = CameraPipeline("left", PP, seg)
    obs = plain.process(CameraFrame(0.0, "left", rgb, None, K, np.eye(4)))
    assert _near(b[40:-40], obs.trace.nodes_px) > 0.8


def _dark_scene(seed: int = 0) -> np.ndarray:
    """A black cable (polyline) over darker and lighter blobs on a dark grey table (grey RGB)."""
    rng = np.random.default_rng(seed)
    img = np.full((360, 640), 40.0)
    for x, y, r, v in [(150, 230, 42, 25), (255, 160, 52, 48), (408, 220, 48, 30), (20, 282, 30, 12),
                       (490, 140, 22, 30), (610, 260, 32, 30), (225, 345, 20, 10)]:
        cv2.circle(img, (x, y), r, v, -1)
    cv2.polylines(img, [np.array([[50, 300], [200, 100], [350, 250], [600, 80]], np.int32)], False, 8, 9)
    img += rng.normal(0, 2, img.shape)
    return np.repeat(np.clip(img, 0, 255).astype(np.uint8)[:, :, None], 3, axis=2)


def test_implausible_mask_reports_no_crossing_count() -> None:
    # the cable has no crossing; the dark blobs make the mask implausible and give spurious ones
    res = perceive_image(_dark_scene(), PP, prompts_xy=np.array([[125.0, 200.0], [275.0, 175.0],
                                                                 [475.0, 165.0]]))
    assert res.implausible
    doc = res.to_json()
    assert doc["n_crossings"] is None and doc["crossings"] == [] and res.n_crossings is None
    assert "n_scene_crossings" not in doc
    assert any(n.startswith("crossings not counted: the mask is implausible") for n in res.notes)


def test_confidence_judges_the_prompted_foreground_not_the_tube_cut_from_it() -> None:
    # a bright cable ends on a bright stripe across the image (22 % of it): the instance mask is
    # the cable's tube (4 %), plausible by construction; the foreground the prompts touch is not
    rng = np.random.default_rng(0)
    img = np.full((360, 640, 3), 25.0)
    img[220:300, :] = (205, 200, 195)
    cv2.polylines(img, [np.array([[30, 60], [300, 120], [420, 232]], np.int32)], False, (210, 205, 200), 10)
    img = np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
    res = perceive_image(img, PP, prompts_xy=np.array([[100.0, 76.0], [250.0, 109.0], [350.0, 165.0]]))
    assert res.mask.mean() < 0.06 and res.confidence.prompts_covered == 1.0
    assert res.implausible and res.confidence.region_px > 0.22 * img.shape[0] * img.shape[1]
    assert res.confidence.reasons == ("the prompted foreground covers 24% of the image (> 20%)",)
    assert res.to_json()["confidence"]["region_px"] == res.confidence.region_px


def test_tracking_works_on_the_region_of_interest_only(monkeypatch) -> None:
    # while tracking, the foreground is traced in the box around the previous mask grown by
    # tracking_dilate_px (not the whole frame); the result matches a whole-frame run
    from assistdlo.perception import instance
    from assistdlo.perception.pipeline import CameraPipeline
    from assistdlo.perception.segment import ColourModelSegmenter
    from assistdlo.types import CameraFrame

    params = load_params(overrides={"perception": {"instance_tracking": True}}).perception
    K = np.array([[400.0, 0, 240], [0, 400.0, 180], [0, 0, 1]])
    a = np.column_stack([np.linspace(40, 300, 400), 120 + 20 * np.sin(np.linspace(0, 3, 400))])
    far = np.column_stack([np.linspace(60, 420, 400), np.full(400, 300.0)])  # same colour, far away
    rgb = _scene([(200, 60, 60)] * 2, [a, far])
    seg = ColourModelSegmenter.from_rgb(rgb, a[[50, 200, 350]], params=params)
    pipe = CameraPipeline("left", params, seg)
    pipe.prompt_frame(a[[50, 200, 350]])
    frame = CameraFrame(0.0, "left", rgb, np.full(rgb.shape[:2], 0.5, np.float32), K, np.eye(4))
    first = pipe.process(frame)
    shapes = []
    real = instance.extract_trace
    monkeypatch.setattr(instance, "extract_trace", lambda m, pp: shapes.append(m.shape) or real(m, pp))
    second = pipe.process(CameraFrame(0.1, "left", rgb, frame.depth_m, K, np.eye(4)))
    (h, w), d = shapes[0], params.tracking_dilate_px
    assert len(shapes) == 1 and h * w < 0.5 * rgb.shape[0] * rgb.shape[1]
    assert h <= np.ptp(a[:, 1]) + 2 * d + 12 and w <= np.ptp(a[:, 0]) + 2 * d + 12
    assert _near(second.trace.nodes_px, a) >= 0.97 and _near(a[5:-5], second.trace.nodes_px) >= 0.95
    assert _near(far[20:-20], second.trace.nodes_px) == 0.0
    np.testing.assert_array_equal(second.mask, first.mask)  # the same cable, placed back in the frame
    assert second.confidence.image_frac == pytest.approx(first.confidence.image_frac)


def test_colour_at_is_the_untracked_segmentation_at_those_pixels() -> None:
    from assistdlo.perception.segment import ColourModelSegmenter

    a = _sine(180, 60)
    rgb = _scene([(40, 90, 210), (220, 200, 40)], [a, _sine(100, 30)])
    seg = ColourModelSegmenter.from_rgb(rgb, a[[100, 300, 500]], params=PP)
    uv = np.random.default_rng(0).integers(0, [480, 360], size=(500, 2))
    S = seg.segment(rgb)
    np.testing.assert_array_equal(seg.colour_at(rgb, uv), S[uv[:, 1], uv[:, 0]])


def test_instance_constants_are_parameters() -> None:
    # the tube margin widens the mask where F is wider than the strand (the crossing cable);
    # the prompt margin decides whether a click beside the cable selects it
    from assistdlo.perception.instance import select_strands

    a, b = _sine(180, 60), np.column_stack([np.linspace(20, 460, 600), np.linspace(60, 300, 600)])
    rgb = _scene([(200, 60, 60)] * 2, [a, b])
    prompts = a[[100, 300, 500]]
    res = segment_instance(rgb, prompts, PP)
    wide = load_params(overrides={"perception": {"instance_tube_margin_px": 30}}).perception
    assert segment_instance(rgb, prompts, wide).mask.sum() > res.mask.sum() + 100
    off = a[[300]] + [0.0, 17.0]  # 17 px below the centreline: beyond one width (10.6 px) + 2 px
    colour = np.ones(len(res.scene.paths))
    assert select_strands(res.scene, colour, PP, off) == []
    lenient = load_params(overrides={"perception": {"prompt_hit_margin_px": 10.0}}).perception
    assert select_strands(res.scene, colour, lenient, off) == [res.selected[0]]
