"""The auxiliary colour mask ``B(I)``, the refinement ``M = S AND B`` and mask clean-up.

``B(I)``: the image is converted to HSV and the **saturation** channel
(median-blurred, ``hsv_blur_px``) is split with Otsu's threshold. Saturation
separates all four study ropes (blue, green, red, orange: S > 180 of 255)
from a low-saturation table, whatever their hue, which a hue threshold could
not do with one rule. Two guards keep Otsu honest: the threshold is never
below ``otsu_min_saturation`` (an image without a saturated object would
otherwise split table noise) and pixels darker than ``otsu_min_value`` are
background (hue and saturation of near-black pixels are noise). ``B`` alone
also accepts saturated distractors; the segmenter ``S`` removes them, and
``B`` in turn removes background that ``S`` over-segments inside tight loops.
When the prompted rope itself is unsaturated (a white, grey or black cable in
a real photo; ``rope_hsv`` from the colour segmenter), Otsu splits the value
channel instead and keeps the rope's side.

:func:`clean_mask` removes components smaller than ``min_component_px``,
blob-shaped components (area / max-inscribed-radius^2 < ``min_elongation``:
boxes, cups), but keeps the elongated remainder of a blob-shaped component
outside the blob's opening (a rope touching a box of its colour), and fills holes smaller than ``min_hole_px`` (the inside of a
real loop is larger and stays a hole, so the loop survives tracing). Holes
are the inner contours of ``cv2.findContours(RETR_CCOMP)``; a hole's size is
its contour polygon's area, which runs through the surrounding rope pixels'
centres, so it is the hole's pixel count plus about half its perimeter.
"""

from __future__ import annotations

import cv2
import numpy as np

from assistdlo.errors import InputError
from assistdlo.perception.params import PerceptionParams, or_defaults
from assistdlo.perception.segment import check_rgb

__all__ = ["check_mask", "clean_mask", "hsv_otsu_mask", "refine_mask"]


def _components(m: np.ndarray) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """8-connected components with stats (Grana's BBDT: ~10x faster than the default here)."""
    return cv2.connectedComponentsWithStatsWithAlgorithm(m, 8, cv2.CV_32S, cv2.CCL_GRANA)


def check_mask(mask: object, name: str = "mask") -> np.ndarray:
    """Validate an (H, W) bool or uint8 mask; return it as bool."""
    if not isinstance(mask, np.ndarray):
        raise InputError(f"{name} must be a numpy array (H, W) bool, got {type(mask).__name__}")
    if mask.ndim != 2:
        raise InputError(f"{name} must be 2-D (H, W), got shape {mask.shape}")
    if mask.dtype == np.bool_:
        return mask
    if mask.dtype == np.uint8:
        return mask > 0
    raise InputError(f"{name} must have dtype bool or uint8, got {mask.dtype}")


def hsv_otsu_mask(
    rgb: np.ndarray,
    params: PerceptionParams | None = None,
    rope_hsv: np.ndarray | None = None,
) -> np.ndarray:
    """``B(I)``: Otsu threshold of the HSV saturation channel.

    Parameters
    ----------
    rgb : ndarray, shape (H, W, 3), uint8
    params : PerceptionParams, optional
    rope_hsv : array_like, shape (3,), optional
        The prompted rope's OpenCV HSV (``ColourModelSegmenter.rope_hsv``). An
        unsaturated rope (S <= ``otsu_min_saturation``: a white, grey or black
        cable) is split on the value channel instead, on the rope's side of
        Otsu's threshold.

    Returns
    -------
    ndarray, shape (H, W), bool
    """
    pp = or_defaults(params)
    rgb = check_rgb(rgb)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    k = int(pp.hsv_blur_px)
    if rope_hsv is not None and float(np.asarray(rope_hsv)[1]) <= pp.otsu_min_saturation:
        val = cv2.medianBlur(hsv[:, :, 2], k | 1) if k > 1 else hsv[:, :, 2]
        thr, _ = cv2.threshold(val, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        return val > thr if float(np.asarray(rope_hsv)[2]) > thr else val <= thr
    sat = hsv[:, :, 1]
    if k > 1:
        sat = cv2.medianBlur(sat, k | 1)
    thr, _ = cv2.threshold(sat, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    thr = max(float(thr), float(pp.otsu_min_saturation))
    _, b_sat = cv2.threshold(sat, thr, 1, cv2.THRESH_BINARY)  # 0/1 uint8
    _, b_val = cv2.threshold(hsv[:, :, 2], float(pp.otsu_min_value) - 0.5, 1, cv2.THRESH_BINARY)
    return cv2.bitwise_and(b_sat, b_val).view(np.bool_)  # 0/1 bytes: a valid bool view


def refine_mask(S: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``M = S AND B`` for two (H, W) masks of the same shape."""
    s = check_mask(S, "S")
    b = check_mask(B, "B")
    if s.shape != b.shape:
        raise InputError(f"S and B must have the same shape, got {s.shape} and {b.shape}")
    return s & b


def clean_mask(mask: np.ndarray, params: PerceptionParams | None = None) -> np.ndarray:
    """Drop small and blob-shaped components and fill small holes.

    Parameters
    ----------
    mask : ndarray, shape (H, W), bool or uint8

    Returns
    -------
    ndarray, shape (H, W), bool
    """
    pp = or_defaults(params)
    m = check_mask(mask).astype(np.uint8)
    if pp.min_hole_px > 0:
        # holes are the child contours of a two-level hierarchy; fill the small ones
        contours, hier = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
        if hier is not None:
            small = [
                c for c, hr in zip(contours, hier[0], strict=True)
                if hr[3] >= 0 and cv2.contourArea(c) < pp.min_hole_px
            ]
            if small:
                cv2.drawContours(m, small, -1, 1, thickness=-1)
    n, lab, stats, _ = _components(m)
    if n <= 1:
        return m.astype(bool)
    area = stats[:, cv2.CC_STAT_AREA].astype(np.float64)
    keep = area >= pp.min_component_px
    keep[0] = True  # background: never "removed"
    blobs = []
    if pp.min_elongation > 0:
        dist = cv2.distanceTransform(m, cv2.DIST_L2, 3)
        for i in np.flatnonzero(keep[1:]) + 1:  # max inscribed radius, within each component's box
            x0, y0, bw, bh = stats[i, :4]
            box = lab[y0 : y0 + bh, x0 : x0 + bw] == i
            r_max = float(dist[y0 : y0 + bh, x0 : x0 + bw][box].max())
            keep[i] = area[i] >= pp.min_elongation * max(r_max, 0.5) ** 2
            if not keep[i]:
                blobs.append((i, r_max))
    for i in np.flatnonzero(~keep).tolist():
        _set_component(m, lab, stats[i], i, 0)
    for i, r_max in blobs:  # a rope touching a blob (a box of its colour) survives the blob
        _keep_remainder(m, lab, stats[i], i, dist, r_max, pp)
    return m.astype(bool)


def _keep_remainder(
    m: np.ndarray, lab: np.ndarray, stat: np.ndarray, i: int, dist: np.ndarray, r_max: float,
    pp: PerceptionParams,
) -> None:
    """Put back the rope-like parts of the blob-shaped component ``i`` into ``m`` (in place).

    The blob's *core* is where the inscribed radius exceeds ``blob_core_frac x
    r_max``; a disc opening of that radius (the pixels within it of the core)
    is the blob body. What lies farther than ``(1 + blob_margin_frac)`` radii
    from the core (the margin covers the corners an opening rounds off) is the
    remainder: a thinner rope that touched the blob. Each remainder component
    that is large and elongated enough (the tests of :func:`clean_mask`) is kept.
    """
    x0, y0, bw, bh = (int(v) for v in stat[:4])
    comp = lab[y0 : y0 + bh, x0 : x0 + bw] == i
    r_core = pp.blob_core_frac * r_max
    core = comp & (dist[y0 : y0 + bh, x0 : x0 + bw] > r_core)
    if not core.any():
        return
    to_core = cv2.distanceTransform((~core).view(np.uint8), cv2.DIST_L2, 3)  # px to the nearest core pixel
    rest = (comp & (to_core > (1.0 + pp.blob_margin_frac) * r_core)).view(np.uint8)
    n, rl, st, _ = _components(rest)
    if n <= 1:
        return
    d_rest = cv2.distanceTransform(rest, cv2.DIST_L2, 3)
    sub = m[y0 : y0 + bh, x0 : x0 + bw]
    for j in range(1, n):
        part = rl == j
        a = float(st[j, cv2.CC_STAT_AREA])
        r = float(d_rest[part].max())
        if a >= pp.min_component_px and a >= pp.min_elongation * max(r, 0.5) ** 2:
            sub[part] = 1


def _set_component(m: np.ndarray, lab: np.ndarray, stat: np.ndarray, i: int, value: int) -> None:
    """Set the pixels of component ``i`` (label image ``lab``, stats row ``stat``) to ``value``."""
    x0, y0, bw, bh = (int(v) for v in stat[:4])
    sub = m[y0 : y0 + bh, x0 : x0 + bw]
    sub[lab[y0 : y0 + bh, x0 : x0 + bw] == i] = value
