"""Per-camera pipeline and the two-camera rope estimator.

``CameraPipeline.process(frame)``::

    rgb ──> B(I) = HSV+Otsu ─┐
       └──> S(I) segmenter ──┴─> M = clean(S AND B) ─> Voronoi trace ─> nodes_px
                                        │                   └─> traversal: strands, crossings (+ over/under)
                                        └─> confidence (area vs tube): implausible masks are flagged
    depth ───────────────────────────────────────────────> back-projection ─> T_world_camera ─> points_world

With ``perception.instance_tracking`` the mask step is the prompted instance
segmentation of :mod:`~assistdlo.perception.instance` instead: the foreground's
strands through crossings that lie on the previous frame's mask (dilated by
``tracking_dilate_px``; the whole frame when lost) and on the colour model.

``RopeEstimator`` runs one pipeline per camera and unites their latest clouds
in a :class:`~assistdlo.perception.fusion.RopeFusion`. Results are
deterministic for the same frames; only ``timings_s`` (``time.perf_counter``,
diagnostic) differ between runs.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field

import cv2
import numpy as np

from assistdlo.errors import InputError, format_choices
from assistdlo.perception.fusion import RopeFusion
from assistdlo.perception.instance import (
    Confidence,
    instance_trace,
    mask_confidence,
    segment_instance,
)
from assistdlo.perception.mask import clean_mask, hsv_otsu_mask, refine_mask
from assistdlo.perception.memory import CameraView
from assistdlo.perception.params import PerceptionParams, or_defaults
from assistdlo.perception.project import backproject, to_world
from assistdlo.perception.segment import Segmenter, segmenter_from_params
from assistdlo.perception.trace import Trace, extract_trace
from assistdlo.perception.traverse import Traversal, traverse
from assistdlo.types import CameraFrame, RopeState

__all__ = ["CameraPipeline", "Observation", "RopeEstimator"]


@dataclass(frozen=True)
class Observation:
    """One camera's perception result for one frame.

    Attributes
    ----------
    stamp : float
        The frame's capture time, seconds.
    camera : str
    points_world : ndarray, shape (K, 3)
        Rope points in the task frame, metres (nodes with a valid depth only).
    nodes_px : ndarray, shape (K, 2)
        The pixel nodes of those points, row for row.
    mask : ndarray, shape (H, W), bool
        The refined mask ``M``.
    timings_s : dict[str, float]
        ``"mask"``, ``"trace"``, ``"traverse"``, ``"project"`` wall-clock seconds (diagnostic only).
    trace : Trace or None
        The full 2D trace (including nodes without depth).
    traversal : Traversal or None
        Ordered strands through crossings and the crossing list (over/under from depth).
    confidence : Confidence or None
        Mask area against the traced tube; ``implausible`` masks are not fused.
    view : CameraView or None
        Intrinsics, pose, depth and mask of the frame, with rope memory on (it forgets what
        the view shows empty); None otherwise.
    """

    stamp: float
    camera: str
    points_world: np.ndarray
    nodes_px: np.ndarray
    mask: np.ndarray
    timings_s: dict[str, float] = field(default_factory=dict)
    trace: Trace | None = None
    traversal: Traversal | None = None
    confidence: Confidence | None = None
    view: CameraView | None = None

    @property
    def is_empty(self) -> bool:
        return len(self.points_world) == 0

    @property
    def implausible(self) -> bool:
        return self.confidence is not None and self.confidence.implausible


class CameraPipeline:
    """Mask, trace and back-project the frames of one camera.

    Parameters
    ----------
    camera : str
    params : PerceptionParams, optional
        The perception section (default: the paper's values).
    segmenter : Segmenter, optional
        Default: :func:`~assistdlo.perception.segment.segmenter_from_params` of ``params``.
    """

    def __init__(
        self, camera: str, params: PerceptionParams | None = None, segmenter: Segmenter | None = None
    ) -> None:
        self.camera = camera
        self.pp = pp = or_defaults(params)
        if segmenter is None:
            segmenter = segmenter_from_params(pp)
        self.segmenter = segmenter
        self._prior: np.ndarray | None = None  # previous instance mask (instance_tracking)
        self._prompts_next: np.ndarray | None = None

    def prompt_frame(self, points_xy: np.ndarray) -> None:
        """Point prompts (P, 2) on the *next* frame: the cable ``instance_tracking`` follows from then on."""
        pts = np.asarray(points_xy, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) == 0 or not np.all(np.isfinite(pts)):
            raise InputError(f"points_xy must be finite with shape (P, 2), P >= 1, got shape {pts.shape}")
        self._prompts_next = pts

    def mask(self, rgb: np.ndarray) -> np.ndarray:
        """The refined, cleaned rope mask ``M`` (H, W) bool of one image."""
        pp = self.pp
        B = hsv_otsu_mask(rgb, pp, getattr(self.segmenter, "rope_hsv", None))
        S = self.segmenter.segment(rgb)
        return clean_mask(refine_mask(S, B), pp)

    def process(self, frame: CameraFrame) -> Observation:
        """Run the pipeline on ``frame``; an all-background frame gives an empty observation."""
        if not isinstance(frame, CameraFrame):
            raise InputError(f"frame must be a CameraFrame, got {type(frame).__name__}")
        if frame.camera != self.camera:
            raise InputError(f"frame.camera is {frame.camera!r}, but this pipeline is for {self.camera!r}")
        pp = self.pp
        if pp.instance_tracking:
            return self._process_instance(frame)
        t0 = time.perf_counter()
        M = self.mask(frame.rgb)
        t1 = time.perf_counter()
        trace = extract_trace(M, pp)
        t2 = time.perf_counter()
        tv = traverse(trace, pp, depth_m=frame.depth_m)
        conf = mask_confidence(M, sum(tv.length_px(i) for i in range(len(tv.paths))), tv.width_px, pp)
        t3 = time.perf_counter()
        if frame.depth_m is None or trace.is_empty:
            pts_w, nodes = np.zeros((0, 3)), np.zeros((0, 2))
        else:
            pts_c, valid = backproject(trace.nodes_px, frame.depth_m, frame.K, pp, mask=M)
            pts_w = to_world(pts_c[valid], frame.T_world_camera)
            nodes = trace.nodes_px[valid]
        t4 = time.perf_counter()
        return self._observation(frame, M, trace, tv, conf, pts_w, nodes,
                                 {"mask": t1 - t0, "trace": t2 - t1, "traverse": t3 - t2, "project": t4 - t3})

    def _process_instance(self, frame: CameraFrame) -> Observation:
        """``perception.instance_tracking``: the strands on the previous mask and the colour model.

        While tracking, the work is done on the region of interest only: the
        box around the previous mask grown by ``tracking_dilate_px`` (the
        strands must lie on the previous mask dilated by as much anyway). A
        lost cable is looked for on the whole frame.
        """
        pp = self.pp
        t0 = time.perf_counter()
        h, w = frame.rgb.shape[:2]
        prompts, self._prompts_next = self._prompts_next, None
        inst = None
        prev = self._prior if self._prior is not None and self._prior.shape == (h, w) else None
        if prompts is None and prev is not None:
            d = int(pp.tracking_dilate_px)
            bx, by, bw, bh = cv2.boundingRect(prev.view(np.uint8))
            x0, y0, x1, y1 = max(bx - d, 0), max(by - d, 0), min(bx + bw + d, w), min(by + bh + d, h)
            k = 2 * d + 1
            prev_roi = prev[y0:y1, x0:x1]
            prior = cv2.dilate(prev_roi.view(np.uint8), np.ones((k, k), np.uint8)) > 0
            depth = None if frame.depth_m is None else frame.depth_m[y0:y1, x0:x1]
            roi = segment_instance(frame.rgb[y0:y1, x0:x1], None, pp, self.segmenter, depth,  # type: ignore[arg-type]
                                   prior, prev_roi)
            if roi.selected:
                inst = roi.placed(x0, y0, (h, w))
        if inst is None:  # prompted, first or lost: the whole frame
            inst = segment_instance(frame.rgb, prompts, pp, self.segmenter, frame.depth_m)  # type: ignore[arg-type]
        self._prior = inst.mask if inst.selected else None
        trace = instance_trace(inst, pp)
        tv = inst.traversal
        conf = inst.confidence(pp, prompts)
        t1 = time.perf_counter()
        pts_w, nodes = np.zeros((0, 3)), np.zeros((0, 2))
        if frame.depth_m is not None and not trace.is_empty:
            pts_c, valid = backproject(trace.nodes_px, frame.depth_m, frame.K, pp, mask=inst.mask)
            pts_w = to_world(pts_c[valid], frame.T_world_camera)
            nodes = trace.nodes_px[valid]
        t2 = time.perf_counter()
        return self._observation(frame, inst.mask, trace, tv, conf, pts_w, nodes,
                                 {"mask": t1 - t0, "trace": 0.0, "traverse": 0.0, "project": t2 - t1})

    def _observation(self, frame, M, trace, tv, conf, pts_w, nodes, timings) -> Observation:
        pp = self.pp
        view = None  # only rope memory needs it (and it is pickled across perception processes)
        if pp.memory_max_age_s > 0 and frame.depth_m is not None:
            view = CameraView(frame.K, frame.T_world_camera, frame.depth_m, M)
        return Observation(float(frame.stamp), self.camera, pts_w, nodes, M, timings, trace, tv, conf, view)

    def reset(self) -> None:
        """Forget the segmenter's tracking state."""
        self.segmenter.reset()
        self._prior = None


class RopeEstimator:
    """Both wrist cameras -> fused :class:`RopeState`."""

    def __init__(
        self,
        params: PerceptionParams | None = None,
        cameras: Iterable[str] = ("left", "right"),
        segmenters: dict[str, Segmenter] | None = None,
    ) -> None:
        self.pp = or_defaults(params)
        segs = dict(segmenters or {})
        self.cameras = tuple(cameras)
        unknown = sorted(set(segs) - set(self.cameras))
        if unknown:
            raise InputError(
                f"segmenters names camera(s) {unknown}; valid: {format_choices(self.cameras)}"
            )
        self.pipelines = {c: CameraPipeline(c, self.pp, segs.get(c)) for c in self.cameras}
        self.fusion = RopeFusion(self.pp)

    def process(self, frame: CameraFrame) -> Observation:
        """Perceive ``frame`` with its camera's pipeline and feed the result to fusion."""
        pipe = self.pipelines.get(getattr(frame, "camera", None))  # type: ignore[arg-type]
        if pipe is None:
            raise InputError(
                f"frame.camera {getattr(frame, 'camera', None)!r} is not one of "
                f"{format_choices(self.cameras)}"
            )
        obs = pipe.process(frame)
        self.add_observation(obs)
        return obs

    def add_observation(self, obs: Observation) -> None:
        """Fuse an observation (e.g. one computed elsewhere and delivered later)."""
        self.fusion.add(
            obs.camera, obs.stamp, obs.points_world, view=obs.view,
            crossings=() if obs.traversal is None else obs.traversal.crossings,
            implausible=obs.implausible,
        )

    def state(self, now: float) -> RopeState:
        """The fused rope state at ``now`` (seconds)."""
        return self.fusion.state(now)

    def reset(self) -> None:
        """Forget clouds and tracking state."""
        self.fusion.reset()
        for p in self.pipelines.values():
            p.reset()
