"""Perceive one image (any size, a real photo or a synthetic frame): mask, strands, crossings, 3D.

Used by ``assistdlo perceive``. Mask source, in order of preference:

``"given"``
    a mask supplied by the caller (nonzero = rope), traced and traversed;
``"instance"``
    prompts given: the prompted cable only (:func:`~assistdlo.perception.instance.segment_instance`:
    the foreground's strands through crossings, chosen by the prompts and confirmed by
    the prompt-initialised colour model);
``"foreground"``
    no prompts: every cable-like pixel (:func:`~assistdlo.perception.instance.foreground_mask`),
    every strand and every crossing of the scene (saturated or bright non-rope
    objects are kept, which the result says in ``notes``).

The result carries the ordered strands (``trace.paths``, through crossings),
the crossing list and a :class:`~assistdlo.perception.instance.Confidence`;
an implausible mask is said in ``notes`` and flagged, never reported as a
confident rope.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from assistdlo.errors import InputError
from assistdlo.perception.instance import (
    Confidence,
    foreground_mask,
    instance_trace,
    mask_confidence,
    segment_instance,
    traversal_trace,
)
from assistdlo.perception.mask import check_mask, clean_mask
from assistdlo.perception.params import PerceptionParams, or_defaults
from assistdlo.perception.project import backproject, check_intrinsics
from assistdlo.perception.segment import _check_points, check_rgb
from assistdlo.perception.trace import Trace, extract_trace
from assistdlo.perception.traverse import Crossing, traverse

__all__ = ["ImageResult", "draw_overlay", "perceive_image"]


@dataclass(frozen=True)
class ImageResult:
    """What :func:`perceive_image` found."""

    mask: np.ndarray  # (H, W) bool
    trace: Trace      # ordered strands: trace.paths, trace.path the longest
    mask_source: str
    points_cam: np.ndarray | None = None  # (K, 3) metres, camera optical frame (0 where invalid)
    valid: np.ndarray | None = None  # (K,) bool
    notes: tuple[str, ...] = field(default_factory=tuple)
    crossings: tuple[Crossing, ...] = ()  # indices refer to trace.paths; () when implausible
    confidence: Confidence | None = None
    scene_crossings: int | None = None  # every crossing of the foreground (prompted, plausible runs)

    @property
    def implausible(self) -> bool:
        return self.confidence is not None and self.confidence.implausible

    @property
    def n_crossings(self) -> int | None:
        """The crossing count, None when the mask is implausible (it cannot judge topology)."""
        return None if self.implausible else len(self.crossings)

    def to_json(self) -> dict:
        """JSON-ready summary: nodes in pixels, paths, edges, crossings, confidence and 3D points."""
        t = self.trace
        h, w = self.mask.shape
        doc: dict = {
            "image_size": [w, h],
            "mask_source": self.mask_source,
            "mask_pixels": int(self.mask.sum()),
            "notes": list(self.notes),
            "implausible": self.implausible,
            "confidence": None if self.confidence is None else self.confidence.to_json(),
            "n_nodes": len(t.nodes_px),
            "nodes_px": np.round(t.nodes_px, 3).tolist(),
            "path": t.path.tolist(),
            "paths": [p.tolist() for p in t.paths],
            "edges": t.edges.tolist(),
            "path_length_px": round(t.path_length_px(), 3),
            "n_crossings": self.n_crossings,
            "crossings": [c.to_json() for c in self.crossings],
        }
        if self.scene_crossings is not None:
            doc["n_scene_crossings"] = self.scene_crossings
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
    params: PerceptionParams | None = None,
    *,
    mask: np.ndarray | None = None,
    prompts_xy: np.ndarray | None = None,
    depth_m: np.ndarray | None = None,
    K: np.ndarray | None = None,
) -> ImageResult:
    """Mask (unless ``mask`` is given), trace through crossings, and back-project (with ``depth_m`` and ``K``)."""
    pp = or_defaults(params)
    rgb = check_rgb(rgb)
    notes: list[str] = []
    if depth_m is not None:
        if K is None:
            raise InputError("depth_m needs intrinsics K (fx, fy, cx, cy)")
        check_intrinsics(K)
        if depth_m.shape != rgb.shape[:2]:
            raise InputError(f"depth must have the image's shape {rgb.shape[:2]}, got {depth_m.shape}")
    prompts = None
    scene_crossings = None
    if mask is not None:
        m = check_mask(mask)
        if m.shape != rgb.shape[:2]:
            raise InputError(f"mask must have the image's shape {rgb.shape[:2]}, got {m.shape}")
        source = "given"
    elif prompts_xy is not None and len(prompts_xy):
        prompts = _check_points(prompts_xy, rgb, "prompts_xy")
        inst = segment_instance(rgb, prompts, pp, depth_m=depth_m)
        m, tv = inst.mask, inst.traversal
        trace = instance_trace(inst, pp)
        scene_crossings = len(inst.scene.crossings)
        source = "instance"
    else:
        m = clean_mask(foreground_mask(rgb, pp), pp)
        source = "foreground"
        notes.append(
            "no prompts: the mask is every cable-like pixel (Otsu on HSV saturation or value); "
            "other bright or saturated objects are kept. Give --prompt u,v on the rope to select it."
        )
    if source != "instance":
        full = extract_trace(m, pp)
        tv = traverse(full, pp, depth_m=depth_m)
        trace = traversal_trace(tv, full.contour_px) if tv.paths else full
    if source == "instance":  # judged on the prompted foreground: the mask is its tube by construction
        conf = inst.confidence(pp, prompts)
    else:
        conf = mask_confidence(m, sum(tv.length_px(i) for i in range(len(tv.paths))) if tv.paths
                               else trace.path_length_px(), tv.width_px or 1.0, pp, prompts)
    if trace.is_empty:
        notes.append("no rope trace found (empty or all-background mask)")
    if conf.implausible and not trace.is_empty:
        notes.append("implausible mask: " + "; ".join(conf.reasons))
    crossings = tv.crossings
    if conf.implausible:  # a count on a wrong mask would judge topology wrongly: none is reported
        if crossings:
            notes.append(f"crossings not counted: the mask is implausible ({len(crossings)} found on it)")
        crossings, scene_crossings = (), None
    points = valid = None
    if depth_m is not None:
        points, valid = backproject(trace.nodes_px, depth_m, K, pp, mask=m)
    return ImageResult(m, trace, source, points, valid, tuple(notes), crossings, conf, scene_crossings)


def draw_overlay(
    rgb: np.ndarray, mask: np.ndarray, trace: Trace, crossings: tuple[Crossing, ...] | list = ()
) -> np.ndarray:
    """The image with the mask in green, contour samples in blue, the strands and the crossings.

    The chosen (longest) path is drawn in red with its two ends circled, the
    other strands in yellow; each crossing is circled in white and numbered
    (its index in the crossing list). Returns an RGB uint8 image of the same
    size; marker sizes scale with the image.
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
    if len(trace.path) >= 2:
        pts = np.rint(trace.nodes_px[trace.path]).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [pts], False, (255, 40, 40), 2 * s)
    for u, v in np.rint(trace.endpoints).astype(int):
        cv2.circle(out, (int(u), int(v)), 4 * s, (255, 0, 0), s)
    for i, c in enumerate(crossings):
        u, v = (round(x) for x in c.pixel_uv)
        cv2.circle(out, (u, v), 6 * s, (255, 255, 255), s)
        cv2.putText(out, str(i), (u + 7 * s, v - 7 * s), cv2.FONT_HERSHEY_SIMPLEX, 0.5 * s,
                    (255, 255, 255), s, cv2.LINE_AA)
    return out
