"""Prompted instance segmentation: the cable the prompts are on, not every pixel of its colour.

Real photographs break a colour-only mask: prompts choose a colour, so a
second cable of similar colour, a background blob or (on a dark background)
most of the image come back as "rope". Here colour only *confirms*; geometry
decides which pixels belong to the prompted cable::

    F = clean(foreground(I))            every cable-like pixel (one Otsu split, below)
    trace(F) -> traverse(...)           one ordered strand per cable through each crossing
    prompts -> nearest strand           (each prompt votes for the strand it lies on)
    keep voted strands on colour S      (a prompt near another cable's crossing is outvoted)
    mask = F within half a width of the kept strands
    region = the components of F the prompts (and kept strands) touch: judged by the confidence

Growing along the traversal's strands follows the tube's direction through
crossings (minimal bending), so a same-coloured cable that touches or crosses
the prompted one stays a different strand, and parts of the cable cut off by
an occluding cable are still reached.

:func:`foreground_mask` is Otsu's split of the HSV channel that separates the
image best: saturation (kept only on pixels brighter than ``otsu_min_value``) or value,
chosen by Otsu's separability ``eta = between-class / total variance``,
thresholded midway between the two classes' means. The
rope side is the prompts' side, or without prompts the minority side (cables
are thin). On the development photos (coloured cords on a black background)
value wins in all 60 images (eta 0.95-0.98 against 0.63-0.95).

:func:`mask_confidence` reports the mask area against the tube area of its
trace and the prompts covered; a mask over ``implausible_area_frac`` of the
image, far larger than its tube, empty, or missing a prompt is *implausible*.
In instance mode the mask is ``F`` cut to the strands' tube, so its area
matches the tube by construction: area, image share and tube ratio are taken
on the *region* instead, the components of ``F`` that the prompts (or the
kept strands) touch, against the tube of every strand of the scene in it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from scipy.spatial import cKDTree

from assistdlo.errors import InputError
from assistdlo.perception.mask import check_mask, clean_mask
from assistdlo.perception.params import PerceptionParams, or_defaults
from assistdlo.perception.segment import ColourModelSegmenter, check_rgb
from assistdlo.perception.trace import Trace, contour_samples, extract_trace
from assistdlo.perception.traverse import Traversal, traverse

__all__ = [
    "Confidence",
    "InstanceResult",
    "colour_shares",
    "foreground_mask",
    "instance_trace",
    "mask_confidence",
    "segment_instance",
    "select_strands",
    "traversal_trace",
]


def _otsu(values: np.ndarray) -> tuple[float, float]:
    """Threshold of uint8 ``values`` (N,) and Otsu's separability eta in [0, 1].

    Otsu's split gives the two classes; the threshold returned is the midpoint
    of their means (the Ridler-Calvard fixed point started from Otsu's). Otsu's
    own threshold sits at the edge of a narrow class: a rope of nearly constant
    saturation (178-179) would be split in two by it.
    """
    if values.size == 0:
        return 0.0, 0.0
    flat = np.ascontiguousarray(values).reshape(-1, 1)
    thr, _ = cv2.threshold(flat, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    p = cv2.calcHist([flat], [0], None, [256], [0, 256]).ravel().astype(np.float64)  # = bincount, faster
    p /= p.sum()
    x = np.arange(256.0)
    k = int(thr) + 1
    w0 = p[:k].sum()
    if w0 <= 0.0 or w0 >= 1.0:
        return float(thr), 0.0
    m0, m1 = (p[:k] @ x[:k]) / w0, (p[k:] @ x[k:]) / (1.0 - w0)
    var = p @ (x - p @ x) ** 2
    eta = float(w0 * (1.0 - w0) * (m0 - m1) ** 2 / var) if var > 0 else 0.0
    return 0.5 * float(m0 + m1), eta


def foreground_mask(
    rgb: np.ndarray, params: PerceptionParams | None = None, prompts_xy: np.ndarray | None = None,
    rope_px: np.ndarray | None = None,
) -> np.ndarray:
    """Every cable-like pixel: Otsu's best split of HSV saturation or value (see module doc).

    Parameters
    ----------
    rgb : ndarray, shape (H, W, 3), uint8
    prompts_xy : ndarray, shape (P, 2), optional
        Pixels on the rope: the rope side is the side most prompts fall on.
    rope_px : ndarray, shape (H, W), bool, optional
        Pixels that were rope (the previous frame's mask, when tracking): the
        rope side is the side most of them fall on (after ``prompts_xy``).

    Returns
    -------
    ndarray, shape (H, W), bool
    """
    pp = or_defaults(params)
    rgb = check_rgb(rgb)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    k = int(pp.hsv_blur_px) | 1
    sat, val = (cv2.medianBlur(hsv[:, :, c], k) if k > 1 else hsv[:, :, c] for c in (1, 2))
    bright = val >= pp.otsu_min_value
    thr_s, eta_s = _otsu(sat)
    thr_s = max(thr_s, float(pp.otsu_min_saturation))
    thr_v, eta_v = _otsu(val)
    high = (sat > thr_s) & bright if eta_s >= eta_v else val > thr_v
    if prompts_xy is not None and len(prompts_xy):
        uv = np.rint(np.asarray(prompts_xy, dtype=np.float64)).astype(int)
        on = high[np.clip(uv[:, 1], 0, high.shape[0] - 1), np.clip(uv[:, 0], 0, high.shape[1] - 1)]
        return high if on.mean() >= 0.5 else ~high
    if rope_px is not None and rope_px.any():
        return high if high[rope_px].mean() >= 0.5 else ~high
    return high if high.mean() <= 0.5 else ~high


@dataclass(frozen=True)
class Confidence:
    """How plausible a rope mask is.

    Attributes
    ----------
    mask_px : int
        Mask area, pixels.
    image_frac : float
        Judged area (the region, else the mask) / image area.
    tube_px : float
        Expected tube area: trace length x rope width, pixels.
    area_ratio : float
        Judged area / ``tube_px`` (about 1 for a clean rope; inf without a trace).
    prompts_covered : float or None
        Share of the prompts inside the mask (None without prompts).
    reasons : tuple of str
        Why the mask is implausible (empty when plausible).
    region_px : int or None
        Instance mode: area of the foreground components the prompts touch,
        which the area tests judge (None: the mask itself is judged).
    """

    mask_px: int
    image_frac: float
    tube_px: float
    area_ratio: float
    prompts_covered: float | None = None
    reasons: tuple[str, ...] = field(default_factory=tuple)
    region_px: int | None = None

    @property
    def implausible(self) -> bool:
        return bool(self.reasons)

    def to_json(self) -> dict:
        return {
            "mask_px": self.mask_px,
            "image_frac": round(self.image_frac, 5),
            "tube_px": round(self.tube_px, 1),
            "area_ratio": round(self.area_ratio, 3) if np.isfinite(self.area_ratio) else None,
            "prompts_covered": None if self.prompts_covered is None else round(self.prompts_covered, 3),
            "region_px": self.region_px,
            "implausible": self.implausible,
            "reasons": list(self.reasons),
        }


def mask_confidence(
    mask: np.ndarray, length_px: float, width_px: float,
    params: PerceptionParams | None = None, prompts_xy: np.ndarray | None = None,
    region: np.ndarray | None = None,
) -> Confidence:
    """Area against the tube ``length_px x width_px`` and prompts covered (see module doc).

    ``region`` (H, W) bool, when given, is the area judged instead of ``mask``
    (instance mode: the foreground components the prompts touch, with
    ``length_px`` the length of every strand in them); prompts are always
    checked against ``mask``.
    """
    pp = or_defaults(params)
    m = check_mask(mask)
    judged = m if region is None else check_mask(region, "region")
    what = "mask" if region is None else "the prompted foreground"
    mask_px = int(np.count_nonzero(m))
    area = mask_px if region is None else int(np.count_nonzero(judged))
    frac = area / float(m.size)
    tube = float(length_px) * max(float(width_px), 1.0)
    ratio = area / tube if tube > 0 else float("inf")
    reasons = []
    if mask_px == 0:
        reasons.append("empty mask")
    if frac > pp.implausible_area_frac:
        reasons.append(f"{what} covers {100 * frac:.0f}% of the image (> {100 * pp.implausible_area_frac:.0f}%)")
    if area > 0 and mask_px > 0 and ratio > pp.implausible_tube_ratio:
        reasons.append(f"{what} area is {ratio:.1f}x its traced tube (> {pp.implausible_tube_ratio:g}x): "
                       "not one rope")
    covered = None
    if prompts_xy is not None and len(prompts_xy):
        grown = cv2.dilate(m.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        uv = np.rint(np.asarray(prompts_xy, dtype=np.float64)).astype(int)
        uv[:, 0] = np.clip(uv[:, 0], 0, m.shape[1] - 1)
        uv[:, 1] = np.clip(uv[:, 1], 0, m.shape[0] - 1)
        covered = float(grown[uv[:, 1], uv[:, 0]].mean())
        if covered < 1.0:
            reasons.append(f"{round((1 - covered) * len(uv))} of {len(uv)} prompt(s) outside the mask")
    return Confidence(mask_px, frac, tube, ratio, covered, tuple(reasons),
                      None if region is None else area)


def traversal_trace(tv: Traversal, contour_px: np.ndarray) -> Trace:
    """A :class:`Trace` whose paths are the traversal's strands (nodes in path order, chained edges)."""
    if not tv.paths:
        return Trace.empty(contour_px)
    sizes = [len(p) for p in tv.paths]
    start = np.cumsum(sizes) - sizes
    paths = tuple(np.arange(s, s + n) for s, n in zip(start.tolist(), sizes, strict=True))
    edges = np.concatenate([np.column_stack([p[:-1], p[1:]]) for p in paths])
    return Trace(np.concatenate(tv.paths), edges, paths[0], paths, contour_px)


@dataclass(frozen=True)
class InstanceResult:
    """The prompted cable: its mask, its strands, the whole scene's traversal and the judged region."""

    mask: np.ndarray          # (H, W) bool
    traversal: Traversal      # the selected strands (crossings among them and with themselves)
    scene: Traversal          # every strand of the foreground, all crossings
    selected: tuple[int, ...]  # indices of the selected strands in ``scene.paths``
    foreground: np.ndarray    # (H, W) bool, F
    region: np.ndarray | None = None  # (H, W) bool: the components of F the prompts / kept strands touch
    region_length_px: float = 0.0     # length of every scene strand lying in ``region``, pixels

    def crossings_of_selection(self) -> list:
        """Every scene crossing that a selected strand takes part in."""
        sel = set(self.selected)
        return [c for c in self.scene.crossings if c.paths[0] in sel or c.paths[1] in sel]

    def confidence(self, params: PerceptionParams | None = None,
                   prompts_xy: np.ndarray | None = None) -> Confidence:
        """:func:`mask_confidence` of the region (area, share, tube ratio) and the mask (prompts)."""
        return mask_confidence(self.mask, self.region_length_px, self.scene.width_px, params, prompts_xy,
                               region=self.region if self.region is not None else self.mask)

    def placed(self, x0: int, y0: int, shape: tuple[int, int]) -> InstanceResult:
        """This result of a crop whose top-left pixel is ``(x0, y0)``, in an image of ``shape`` (H, W)."""
        def paste(m: np.ndarray | None) -> np.ndarray | None:
            if m is None:
                return None
            out = np.zeros(shape, dtype=bool)
            out[y0 : y0 + m.shape[0], x0 : x0 + m.shape[1]] = m
            return out

        return InstanceResult(paste(self.mask), _shifted(self.traversal, x0, y0), _shifted(self.scene, x0, y0),
                              self.selected, paste(self.foreground), paste(self.region), self.region_length_px)


def _shifted(tv: Traversal, dx: float, dy: float) -> Traversal:
    """``tv`` with every pixel moved by ``(dx, dy)``."""
    if dx == 0 and dy == 0:
        return tv
    off = np.array([dx, dy], dtype=np.float64)
    cr = tuple(replace(c, pixel_uv=(c.pixel_uv[0] + dx, c.pixel_uv[1] + dy)) for c in tv.crossings)
    return Traversal(tuple(p + off for p in tv.paths), cr, tv.width_px)


def _strand_mask(shape: tuple[int, int], paths: list[np.ndarray], width: float, pp: PerceptionParams) -> np.ndarray:
    """Pixels within ``(width + instance_tube_margin_px) / 2`` of the polylines ``paths`` (K_i, 2)."""
    out = np.zeros(shape, dtype=np.uint8)
    thick = max(1, round(width) + int(pp.instance_tube_margin_px))
    for p in paths:
        cv2.polylines(out, [np.rint(p).astype(np.int32).reshape(-1, 1, 2)], False, 1, thick)
    return out > 0


def _pixels(shape: tuple[int, int], path: np.ndarray) -> np.ndarray:
    """The pixels (K, 2) int ``(u, v)`` of the points (K, 2) of ``path``, clipped to ``shape`` (H, W)."""
    h, w = shape
    uv = np.rint(path).astype(np.int64)
    np.clip(uv[:, 0], 0, w - 1, out=uv[:, 0])
    np.clip(uv[:, 1], 0, h - 1, out=uv[:, 1])
    return uv


def _share_on(mask: np.ndarray, path: np.ndarray) -> float:
    """Share of the points (K, 2) of ``path`` that fall on ``mask`` (H, W)."""
    uv = _pixels(mask.shape, path)
    return float(mask[uv[:, 1], uv[:, 0]].mean())


def colour_shares(segmenter, rgb: np.ndarray, paths: tuple[np.ndarray, ...]) -> np.ndarray:
    """Share (n,) of each path's points on the segmenter's colour model.

    A :class:`ColourModelSegmenter` is asked only at the paths' pixels
    (:meth:`~ColourModelSegmenter.colour_at`); any other segmenter segments the image.
    """
    if not paths:
        return np.zeros(0)
    if hasattr(segmenter, "colour_at"):
        uv = [_pixels(rgb.shape[:2], p) for p in paths]
        on = segmenter.colour_at(rgb, np.concatenate(uv)).astype(np.float64)
        cuts = np.cumsum([len(u) for u in uv])[:-1]
        return np.array([part.mean() for part in np.split(on, cuts)])
    S = segmenter.segment(rgb)
    return np.array([_share_on(S, p) for p in paths])


def select_strands(
    scene: Traversal, colour: np.ndarray, pp: PerceptionParams, prompts_xy: np.ndarray | None = None,
    prior: np.ndarray | None = None,
) -> list[int]:
    """Indices of the strands of ``scene`` that are the prompted cable, longest first.

    ``colour`` (n,) is each strand's share on the prompted colour model
    (:func:`colour_shares`). With prompts, each prompt votes for its nearest
    strand (within ``prompt_hit_widths`` widths plus ``prompt_hit_margin_px``);
    without, a strand is a candidate when at least ``instance_prior_min`` of it
    lies on ``prior`` (the previous frame's mask, dilated), or, with no prior
    either, always. A candidate is kept when at least ``instance_colour_min``
    of it lies on the colour model; if no voted strand passes, the most voted
    one is kept.
    """
    if not scene.paths:
        return []
    n = len(scene.paths)
    votes = np.zeros(n, dtype=np.int64)
    if prompts_xy is not None and len(prompts_xy):
        d = np.column_stack([cKDTree(p).query(prompts_xy)[0] for p in scene.paths])  # (P, n)
        near = d.min(axis=1) <= pp.prompt_hit_widths * scene.width_px + pp.prompt_hit_margin_px
        np.add.at(votes, np.argmin(d, axis=1)[near], 1)
    elif prior is not None:
        votes[[i for i, p in enumerate(scene.paths) if _share_on(prior, p) >= pp.instance_prior_min]] = 1
    else:
        votes[:] = 1
    keep = [i for i in np.flatnonzero(votes).tolist() if colour[i] >= pp.instance_colour_min]
    if not keep and votes.any() and prompts_xy is not None and len(prompts_xy):
        keep = [int(np.argmax(votes))]
    return sorted(keep, key=lambda i: -scene.length_px(i))


def _region(F: np.ndarray, seeds: np.ndarray, scene: Traversal) -> tuple[np.ndarray, float]:
    """The components of ``F`` holding a seed pixel (K, 2) and the length of the scene strands on them."""
    n, lab = cv2.connectedComponents(F.astype(np.uint8), connectivity=8)
    if n <= 1 or not len(seeds):
        return np.zeros_like(F), 0.0
    uv = _pixels(F.shape, seeds)
    ids = np.unique(lab[uv[:, 1], uv[:, 0]])
    ids = ids[ids > 0]
    lut = np.zeros(n, dtype=bool)
    lut[ids] = True
    region = lut[lab]
    # a strand belongs to the region when most of it lies there (a gap joins strands across components)
    length = sum(scene.length_px(i) for i, p in enumerate(scene.paths) if _share_on(region, p) > 0.5)
    return region, float(length)


def segment_instance(
    rgb: np.ndarray,
    prompts_xy: np.ndarray | None,
    params: PerceptionParams | None = None,
    segmenter: ColourModelSegmenter | None = None,
    depth_m: np.ndarray | None = None,
    prior: np.ndarray | None = None,
    rope_px: np.ndarray | None = None,
) -> InstanceResult:
    """The cable under ``prompts_xy`` (P, 2) in ``rgb`` (see module doc).

    ``segmenter`` is the prompted colour model (built from the prompts on
    ``rgb`` when omitted). Without prompts (tracking), ``prior`` (H, W) bool is
    the region the cable was in (the previous mask, dilated; see
    :func:`select_strands`) and ``rope_px`` (H, W) bool the previous mask
    itself, which tells the foreground's rope side (:func:`foreground_mask`).
    """
    pp = or_defaults(params)
    rgb = check_rgb(rgb)
    prompts = None if prompts_xy is None else np.asarray(prompts_xy, dtype=np.float64).reshape(-1, 2)
    if segmenter is None:
        if prompts is None:
            raise InputError("segment_instance needs prompts_xy or a prompted segmenter, got neither")
        segmenter = ColourModelSegmenter.from_rgb(rgb, prompts, params=pp)
    F = clean_mask(foreground_mask(rgb, pp, prompts, rope_px), pp)
    scene = traverse(extract_trace(F, pp), pp, depth_m=depth_m)
    keep = select_strands(scene, colour_shares(segmenter, rgb, scene.paths), pp, prompts, prior) \
        if scene.paths else []
    if not keep:
        return InstanceResult(np.zeros_like(F), scene.select([]), scene, (), F, np.zeros_like(F), 0.0)
    mask = F & _strand_mask(F.shape, [scene.paths[i] for i in keep], scene.width_px, pp)
    seeds = np.concatenate([*(scene.paths[i] for i in keep), *([] if prompts is None else [prompts])])
    region, length = _region(F, seeds, scene)
    return InstanceResult(mask, scene.select(keep), scene, tuple(keep), F, region, length)


def instance_trace(res: InstanceResult, params: PerceptionParams | None = None) -> Trace:
    """The selected strands as a :class:`Trace` (contour samples of the instance mask)."""
    pp = or_defaults(params)
    return traversal_trace(res.traversal, contour_samples(res.mask, pp.contour_step_px))
