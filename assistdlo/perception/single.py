"""Perceive one image (any size, a real photo or a synthetic frame): mask, trace, 3D, overlay.

Used by ``assistdlo perceive``. Mask source, in order of preference:

``"given"``
    a mask supplied by the caller (nonzero = rope);
``"colour+hsv_otsu"``
    prompts given: the prompt-initialised colour segmenter ``S`` AND ``B(I)``;
``"hsv_otsu"``
    no prompts: ``B(I)`` alone (saturated distractors are then kept, which the
    result says in ``notes``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from assistdlo.errors import InputError
from assistdlo.params import Params, PerceptionParams
from assistdlo.perception.mask import check_mask, clean_mask, hsv_otsu_mask, refine_mask
from assistdlo.perception.project import backproject, check_intrinsics
from assistdlo.perception.segment import ColourModelSegmenter, check_rgb, perception_params
from assistdlo.perception.trace import Trace, extract_trace

__all__ = ["ImageResult", "draw_overlay", "perceive_image"]


@dataclass(frozen=True)
class ImageResult:
    """What :func:`perceive_image` found."""

    mask: np.ndarray  # (H, W) bool
    trace: Trace
    mask_source: str
    points_cam: np.ndarray | None = None  # (K, 3) metres, camera optical frame (0 where invalid)
    valid: np.ndarray | None = None  # (K,) bool
    notes: tuple[str, ...] = field(default_factory=tuple)

    def to_json(self) -> dict:
        """JSON-ready summary: nodes in pixels, paths, edges and 3D points when depth was given."""
        t = self.trace
        h, w = self.mask.shape
        doc: dict = {
            "image_size": [w, h],
            "mask_source": self.mask_source,
            "mask_pixels": int(self.mask.sum()),
            "notes": list(self.notes),
            "n_nodes": len(t.nodes_px),
            "nodes_px": np.round(t.nodes_px, 3).tolist(),
            "path": t.path.tolist(),
            "paths": [p.tolist() for p in t.paths],
            "edges": t.edges.tolist(),
            "path_length_px": round(t.path_length_px(), 3),
        }
        if self.points_cam is not None and self.valid is not None:
            doc["frame"] = "camera optical frame (x right, y down, z forward), metres"
            doc["points_cam"] = [
                np.round(p, 6).tolist() if ok else None
                for p, ok in zip(self.points_cam, self.valid, strict=True)
            ]
            doc["n_valid_points"] = int(self.valid.sum())
        return doc


def perceive_image(
    rgb: np.ndarray,
    params: Params | PerceptionParams | None = None,
    *,
    mask: np.ndarray | None = None,
    prompts_xy: np.ndarray | None = None,
    depth_m: np.ndarray | None = None,
    K: np.ndarray | None = None,
) -> ImageResult:
    """Mask (unless ``mask`` is given), trace, and back-project (when ``depth_m`` and ``K`` are)."""
    pp = perception_params(params)
    rgb = check_rgb(rgb)
    notes: list[str] = []
    if mask is not None:
        m = check_mask(mask)
        if m.shape != rgb.shape[:2]:
            raise InputError(f"mask must have the image's shape {rgb.shape[:2]}, got {m.shape}")
        source = "given"
    elif prompts_xy is not None and len(prompts_xy):
        seg = ColourModelSegmenter.from_rgb(rgb, np.asarray(prompts_xy, dtype=np.float64), params=pp)
        m = clean_mask(refine_mask(seg.segment(rgb), hsv_otsu_mask(rgb, pp, seg.rope_hsv)), pp)
        source = "colour+hsv_otsu"
    else:
        m = clean_mask(hsv_otsu_mask(rgb, pp), pp)
        source = "hsv_otsu"
        notes.append(
            "no prompts: mask is B(I) (HSV saturation + Otsu) alone; saturated non-rope "
            "objects are kept. Give --prompt u,v on the rope to use the colour segmenter."
        )
    trace = extract_trace(m, pp)
    if trace.is_empty:
        notes.append("no rope trace found (empty or all-background mask)")
    points = valid = None
    if depth_m is not None:
        if K is None:
            raise InputError("depth_m needs intrinsics K (fx, fy, cx, cy)")
        check_intrinsics(K)
        if depth_m.shape != rgb.shape[:2]:
            raise InputError(f"depth must have the image's shape {rgb.shape[:2]}, got {depth_m.shape}")
        points, valid = backproject(trace.nodes_px, depth_m, K, pp, mask=m)
    return ImageResult(m, trace, source, points, valid, tuple(notes))


def draw_overlay(rgb: np.ndarray, mask: np.ndarray, trace: Trace) -> np.ndarray:
    """The image with the mask in green, contour samples in blue, trace edges and nodes in yellow.

    Returns an RGB uint8 image of the same size; marker sizes scale with the image.
    """
    rgb = check_rgb(rgb)
    m = check_mask(mask)
    out = rgb.copy()
    green = np.array([0, 200, 0], dtype=np.float64)
    out[m] = (0.55 * out[m] + 0.45 * green).astype(np.uint8)
    s = max(1, round(max(rgb.shape[:2]) / 640))
    for u, v in np.rint(trace.contour_px).astype(int):
        cv2.circle(out, (int(u), int(v)), s, (40, 90, 255), -1)
    if len(trace.edges):
        a = np.rint(trace.nodes_px[trace.edges[:, 0]]).astype(np.int32)
        b = np.rint(trace.nodes_px[trace.edges[:, 1]]).astype(np.int32)
        for p, q in zip(a, b, strict=True):
            cv2.line(out, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), (255, 220, 0), s)
    for u, v in np.rint(trace.nodes_px).astype(int):
        cv2.circle(out, (int(u), int(v)), s, (255, 255, 0), -1)
    for u, v in np.rint(trace.endpoints).astype(int):
        cv2.circle(out, (int(u), int(v)), 4 * s, (255, 0, 0), s)
    return out
