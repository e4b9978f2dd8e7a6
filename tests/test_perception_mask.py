"""B(I) (HSV + Otsu), M = S AND B, mask clean-up and the segmenter registry."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from assistdlo.errors import BackendUnavailable, InputError
from assistdlo.params import load_params
from assistdlo.perception.mask import clean_mask, hsv_otsu_mask, refine_mask
from assistdlo.perception.segment import (
    ColourModelSegmenter,
    Segmenter,
    available_segmenters,
    make_segmenter,
    register_segmenter,
    registered_segmenters,
)
from assistdlo.ropes import load_ropes

PP = load_params().perception
H, W = 240, 320
ROPES = load_ropes()


def scene_image(rope_rgb, seed: int = 0, distractor_rgb=(60, 170, 200), shift: int = 0):
    """A beige, noisy low-saturation table with a shaded rope and a saturated box.

    Returns (rgb, rope_mask, box_mask).
    """
    rng = np.random.default_rng(seed)
    table = np.array([176.0, 164.0, 148.0]) * (0.9 + 0.1 * rng.random((H, W, 1)))
    img = table + rng.normal(0, 3, (H, W, 3))
    rope = np.zeros((H, W), np.uint8)
    t = np.linspace(0, 1, 400)
    pts = np.column_stack([20 + 280 * t + shift, 120 + 60 * np.sin(2 * np.pi * t)])
    cv2.polylines(rope, [np.rint(pts).astype(np.int32)], False, 1, thickness=9)
    # Lambertian-like shading across the rope: darker flanks
    dist = cv2.distanceTransform(rope, cv2.DIST_L2, 3)
    shade = 0.55 + 0.45 * np.clip(dist / 4.5, 0, 1)
    img[rope > 0] = np.asarray(rope_rgb, float) * shade[rope > 0, None]
    box = np.zeros((H, W), np.uint8)
    cv2.rectangle(box, (250, 170), (300, 210), 1, -1)
    img[box > 0] = distractor_rgb
    return np.clip(img, 0, 255).astype(np.uint8), rope > 0, box > 0


@pytest.mark.parametrize("name", ["Blue", "Green", "Red", "Orange"])
def test_hsv_otsu_separates_each_rope_colour_from_the_table(name: str) -> None:
    rgb, rope, box = scene_image(ROPES[name].colour_rgb)
    B = hsv_otsu_mask(rgb, PP)
    table = ~rope & ~box
    assert B[rope].mean() >= 0.95
    assert B[table].mean() <= 0.01
    assert B[box].mean() >= 0.9  # a saturated distractor is in B: S must remove it


def test_hsv_otsu_on_a_plain_table_finds_nothing() -> None:
    rng = np.random.default_rng(1)
    img = (np.array([170.0, 160.0, 150.0]) + rng.normal(0, 4, (H, W, 3))).clip(0, 255).astype(np.uint8)
    # Otsu alone would split the noise; the saturation floor keeps B empty
    assert hsv_otsu_mask(img, PP).sum() == 0


def test_refine_mask_is_logical_and() -> None:
    a = np.array([[True, False], [True, True]])
    b = np.array([[True, True], [False, True]])
    np.testing.assert_array_equal(refine_mask(a, b), np.array([[True, False], [False, True]]))
    np.testing.assert_array_equal(refine_mask(a.astype(np.uint8), b), a & b)
    with pytest.raises(InputError, match="same shape"):
        refine_mask(a, np.ones((3, 3), bool))
    with pytest.raises(InputError, match="dtype"):
        refine_mask(a.astype(float), b)


def test_clean_mask_removes_specks_and_blobs_keeps_rope_and_loops() -> None:
    _, rope, box = scene_image(ROPES["Blue"].colour_rgb)
    m = rope | box
    m[200, 10] = True  # a speck
    ring = np.zeros((H, W), np.uint8)
    cv2.circle(ring, (60, 200), 25, 1, thickness=8)  # a closed loop: its hole must stay
    m |= ring > 0
    m[rope.nonzero()[0][100], rope.nonzero()[1][100]] = False  # a 1-px hole in the rope
    out = clean_mask(m, PP)
    assert not out[box].any()  # area / r_max^2 ~ 4-5: a blob
    assert not out[200, 10]
    assert out[rope].all()  # the pinhole is filled
    assert out[ring > 0].all() and not out[200, 60]  # loop kept, its hole too


@pytest.mark.parametrize("name", ["Blue", "Green", "Red", "Orange"])
def test_colour_segmenter_from_prompts_rejects_distractor(name: str) -> None:
    rgb, rope, _ = scene_image(ROPES[name].colour_rgb, seed=2)
    ys, xs = np.nonzero(cv2.erode(rope.astype(np.uint8), np.ones((7, 7), np.uint8)))
    pick = np.linspace(0, len(xs) - 1, 5).astype(int)
    seg = ColourModelSegmenter.from_rgb(rgb, np.column_stack([xs[pick], ys[pick]]), params=PP)
    # apply to a different image of the same rope (new noise, shifted)
    rgb2, rope2, box2 = scene_image(ROPES[name].colour_rgb, seed=3, shift=4)
    S = seg.segment(rgb2)
    M = clean_mask(refine_mask(S, hsv_otsu_mask(rgb2, PP)), PP)
    assert M[rope2].mean() >= 0.95
    assert M[~rope2].mean() <= 0.002
    assert not M[box2].any()


def test_colour_segmenter_tracking_roi_ignores_far_same_colour_objects() -> None:
    colour = ROPES["Red"].colour_rgb
    rgb, rope, _ = scene_image(colour)
    ys, xs = np.nonzero(rope)
    seg = ColourModelSegmenter.from_rgb(rgb, np.column_stack([xs[::200], ys[::200]]), params=PP)
    first = seg.segment(rgb)
    assert first[rope].mean() > 0.9
    # next frame: a same-coloured object appears far from the rope
    rgb2 = rgb.copy()
    rgb2[5:35, 5:35] = colour
    tracked = seg.segment(rgb2)
    assert not tracked[5:35, 5:35].any()
    seg.reset()  # without the tracking prior, the whole frame is searched
    assert seg.segment(rgb2)[5:35, 5:35].all()


def test_colour_segmenter_negative_prompts_and_validation() -> None:
    rgb, rope, box = scene_image(ROPES["Blue"].colour_rgb, distractor_rgb=(40, 90, 150))
    ys, xs = np.nonzero(cv2.erode(rope.astype(np.uint8), np.ones((7, 7), np.uint8)))
    pos = np.column_stack([xs[::300], ys[::300]])
    neg = np.array([[265, 40]])
    seg = ColourModelSegmenter(PP)
    seg.prompt(rgb, np.concatenate([pos, neg]), np.r_[np.ones(len(pos), int), 0])
    S = seg.segment(rgb)
    assert S[rope].mean() > 0.9 and S[box].mean() < 0.1
    with pytest.raises(InputError, match="labels"):
        seg.prompt(rgb, pos, np.full(len(pos), 2))
    with pytest.raises(InputError, match="inside the 320x240 image"):
        seg.prompt(rgb, np.array([[400.0, 10.0]]))
    with pytest.raises(InputError, match="at least one positive"):
        ColourModelSegmenter(PP).prompt(rgb, neg, np.array([0]))
    with pytest.raises(InputError, match=r"\(H, W, 3\) uint8"):
        seg.segment(rgb.astype(np.float32))


def test_unprompted_colour_segmenter_passes_everything() -> None:
    seg = make_segmenter("colour", params=PP)
    assert isinstance(seg, ColourModelSegmenter) and not seg.is_prompted
    assert seg.segment(np.zeros((5, 6, 3), np.uint8)).all()


def test_from_prompt_file(tmp_path) -> None:
    rgb, rope, _ = scene_image(ROPES["Green"].colour_rgb)
    cv2.imwrite(str(tmp_path / "ref.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    ys, xs = np.nonzero(rope)
    pts = np.column_stack([xs[::250], ys[::250]]).tolist()
    (tmp_path / "prompts.json").write_text(json.dumps({"points": pts, "image": "ref.png"}))
    a = ColourModelSegmenter.from_prompt_file(tmp_path / "prompts.json", PP)
    b = ColourModelSegmenter.from_rgb(rgb, np.array(pts, float), params=PP)
    np.testing.assert_array_equal(a.segment(rgb), b.segment(rgb))
    (tmp_path / "bad.json").write_text(json.dumps({"points": pts}))
    with pytest.raises(InputError, match="'points' and 'image'"):
        ColourModelSegmenter.from_prompt_file(tmp_path / "bad.json")
    (tmp_path / "missing.json").write_text(json.dumps({"points": pts, "image": "nope.png"}))
    with pytest.raises(InputError, match="cannot be read"):
        ColourModelSegmenter.from_prompt_file(tmp_path / "missing.json")


def test_registry() -> None:
    assert "colour" in available_segmenters()
    assert {"colour", "sam2"} <= set(registered_segmenters())
    with pytest.raises(InputError, match="'nope' is not registered; choose 'colour'"):
        make_segmenter("nope")


def test_sam2_raises_backend_unavailable_with_install_hint(tmp_path) -> None:
    from assistdlo.params import load_params
    from assistdlo.perception.pipeline import CameraPipeline

    # the error names the pip extra and the checkpoint parameter, whichever is missing
    for ckpt in ("", str(tmp_path / "missing.pt")):
        params = load_params(overrides={"perception": {"segmenter": "sam2", "sam2_checkpoint": ckpt}})
        with pytest.raises(BackendUnavailable, match=r"assistdlo\[sam2\].*perception\.sam2_checkpoint|"
                           r"perception\.sam2_checkpoint.*assistdlo\[sam2\]"):
            CameraPipeline("left", params.perception)
    if "sam2" not in available_segmenters():
        with pytest.raises(BackendUnavailable, match="pip install 'assistdlo\\[sam2\\]'"):
            make_segmenter("sam2")


def test_register_custom_segmenter_plugs_in() -> None:
    class Everything(Segmenter):
        name = "everything"

        def prompt(self, rgb, points_xy, labels=None) -> None:
            pass

        def segment(self, rgb):
            return np.ones(rgb.shape[:2], bool)

        def reset(self) -> None:
            pass

    register_segmenter("everything_test", Everything)
    assert isinstance(make_segmenter("everything_test"), Everything)
    register_segmenter("needs_missing_pkg_test", Everything, requires="no_such_module_xyz")
    assert "needs_missing_pkg_test" not in available_segmenters()
    with pytest.raises(BackendUnavailable, match="no_such_module_xyz"):
        make_segmenter("needs_missing_pkg_test")


def test_unsaturated_cable_uses_the_value_channel_when_prompted() -> None:
    """A white cable on a dark grey desk: saturation cannot see it, the prompted value channel can."""
    rng = np.random.default_rng(4)
    img = np.array([72.0, 70.0, 68.0]) + rng.normal(0, 2, (H, W, 3))
    cable = np.zeros((H, W), np.uint8)
    t = np.linspace(0, 1, 300)
    pts = np.column_stack([20 + 280 * t, 120 + 50 * np.sin(2 * np.pi * t)])
    cv2.polylines(cable, [np.rint(pts).astype(np.int32)], False, 1, thickness=9)
    img[cable > 0] = 225
    rgb = np.clip(img, 0, 255).astype(np.uint8)
    assert hsv_otsu_mask(rgb, PP).sum() == 0  # the saturation rule sees nothing
    seg = ColourModelSegmenter.from_rgb(rgb, pts[::60], params=PP)
    assert seg.rope_hsv is not None and seg.rope_hsv[1] < PP.otsu_min_saturation
    B = hsv_otsu_mask(rgb, PP, seg.rope_hsv)
    M = clean_mask(refine_mask(seg.segment(rgb), B), PP)
    assert M[cable > 0].mean() >= 0.95 and M[cable == 0].mean() <= 0.002
    # a dark cable on a light desk: the dark side of the threshold
    dark = np.repeat(np.where(cable[:, :, None] > 0, 25, 200), 3, axis=2).astype(np.uint8)
    seg_d = ColourModelSegmenter.from_rgb(dark, pts[::60], params=PP)
    assert (hsv_otsu_mask(dark, PP, seg_d.rope_hsv) == (cable > 0)).mean() >= 0.99


@pytest.mark.parametrize("name", ["Blue", "Green", "Red", "Orange"])
def test_colour_segmenter_from_known_rope_colour(name: str) -> None:
    rgb, rope, box = scene_image(ROPES[name].colour_rgb, seed=6)
    seg = ColourModelSegmenter.from_colour(ROPES[name].colour_rgb, PP)
    M = clean_mask(refine_mask(seg.segment(rgb), hsv_otsu_mask(rgb, PP, seg.rope_hsv)), PP)
    assert M[rope].mean() >= 0.95 and M[~rope].mean() <= 0.002 and not M[box].any()
    with pytest.raises(InputError, match="colour_rgb must be 3 values"):
        ColourModelSegmenter.from_colour((300, 0, 0))


def test_prompts_on_the_image_border_are_accepted_and_outside_rejected():
    # Pixel centres are integers: the image spans [-0.5, W - 0.5) x [-0.5, H - 0.5).
    from assistdlo.errors import InputError
    from assistdlo.perception.segment import ColourModelSegmenter

    rgb = np.zeros((20, 30, 3), np.uint8)
    rgb[:, :, 0] = 200
    seg = ColourModelSegmenter.from_rgb(rgb, np.array([[-0.4, 5.0], [29.4, -0.49]]))
    assert seg.is_prompted
    with pytest.raises(InputError, match=r"points_xy must lie inside the 30x20 image.*\[\[29\.5, 3\.0\]\]"):
        ColourModelSegmenter.from_rgb(rgb, np.array([[29.5, 3.0]]))


def _cable_and_box(touching: bool, seed: int = 0) -> np.ndarray:
    """A red cable (10 px) on a grey table running into (or stopping short of) a red box."""
    rng = np.random.default_rng(seed)
    img = np.full((360, 640, 3), 180.0)
    cv2.rectangle(img, (330, 60), (620, 330), (200, 30, 30), -1)
    cv2.line(img, (20, 200), (330 if touching else 290, 200), (200, 30, 30), 10)
    return np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)


def test_cable_touching_a_same_coloured_box_keeps_its_elongated_remainder() -> None:
    from assistdlo.perception.single import perceive_image

    prompts = np.array([[60.0, 200.0], [150.0, 200.0], [250.0, 200.0]])
    res = perceive_image(_cable_and_box(touching=True), PP, prompts_xy=prompts)
    nodes = res.trace.nodes_px
    assert not res.implausible and len(res.trace.paths) == 1
    off = np.abs(nodes[:, 1] - 200)  # the cut end is an arc around the blob: its tip may veer a little
    assert np.mean(off <= 2) >= 0.95 and off.max() <= 5 and nodes[:, 0].max() < 330  # none on the box
    assert res.trace.path_length_px() > 250  # 15..330 px minus the margin cut next to the box
    # the box alone is still a blob: nothing of it is kept
    box = np.zeros((360, 640), bool)
    box[60:331, 330:621] = True
    assert not clean_mask(box, PP).any()
    apart = perceive_image(_cable_and_box(touching=False), PP, prompts_xy=prompts)
    assert apart.trace.path_length_px() > 260 and not apart.implausible


def test_components_take_the_perception_section_only() -> None:
    """None gives the paper's defaults; the whole Params or another type is one clear error."""
    from assistdlo.perception.params import PerceptionParams, or_defaults

    assert or_defaults(None) == PerceptionParams()
    assert or_defaults(PP) is PP
    with pytest.raises(InputError, match=r"pass params\.perception, not the whole Params"):
        ColourModelSegmenter(load_params())
    with pytest.raises(InputError, match="must be a PerceptionParams, got dict"):
        or_defaults({"colour_bins": 16})
