"""Rope segmenters ``S(I)``: a pluggable interface, a registry and the default colour model.

The paper initialises SAM 2 from labelled positive point prompts on reference
images and then tracks. Here the same interface carries two backends:

``"colour"`` (default)
    :class:`ColourModelSegmenter`: a robust Gaussian in CIE Lab fitted to the
    pixels around the positive prompts (negative prompts, if any, give a
    background Gaussian and a pixel must be closer to the rope model). The
    model is evaluated once at the Lab colour of each of ``colour_bins``^3 RGB
    bins; a frame is then classified by one lookup of each pixel's RGB bin
    (about 2 ms per 640x360 frame, no per-frame colour conversion;
    ``cv2.calcBackProject`` would be the OpenCV way, but OpenCV 5's Python
    binding reads a 3-D histogram as a 2-D multi-channel array and returns
    zeros). Temporal tracking:
    the previous mask, dilated by ``tracking_dilate_px``, is the region of
    interest of the next frame; when nothing is found inside it the whole
    frame is searched again (re-detection). An unprompted colour segmenter
    passes every pixel, so ``M = B(I)``.
``"sam2"``
    Registered with ``requires="sam2"``; the user's checkpoint is
    ``perception.sam2_checkpoint`` (:func:`segmenter_from_params`).
    :func:`make_segmenter` raises :class:`~assistdlo.errors.BackendUnavailable`
    naming the ``pip install 'assistdlo[sam2]'`` extra and the checkpoint
    parameter while the package or the checkpoint file is absent.

Backends live in the shared registry :data:`SEGMENTERS` (:class:`assistdlo.registry.Registry`,
as the QP solvers do); add one with :func:`register_segmenter` (qpsolvers-style).
"""

from __future__ import annotations

import json
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from assistdlo.errors import InputError
from assistdlo.perception.params import PerceptionParams, or_defaults
from assistdlo.registry import Registry

__all__ = [
    "SEGMENTERS",
    "ColourModelSegmenter",
    "PromptEntry",
    "Segmenter",
    "available_segmenters",
    "check_rgb",
    "make_segmenter",
    "read_prompt_file",
    "register_segmenter",
    "registered_segmenters",
    "segmenter_from_params",
]


def check_rgb(rgb: object, name: str = "rgb") -> np.ndarray:
    """Validate an ``(H, W, 3)`` uint8 RGB image and return it as an ndarray."""
    if not isinstance(rgb, np.ndarray):
        raise InputError(f"{name} must be a numpy array (H, W, 3) uint8, got {type(rgb).__name__}")
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise InputError(f"{name} must be (H, W, 3) uint8, got shape {rgb.shape} dtype {rgb.dtype}")
    if rgb.shape[0] < 2 or rgb.shape[1] < 2:
        raise InputError(f"{name} must be at least 2x2 pixels, got shape {rgb.shape}")
    return rgb


def _check_points(points_xy: object, rgb: np.ndarray, name: str = "points_xy") -> np.ndarray:
    pts = np.asarray(points_xy, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) == 0:
        raise InputError(f"{name} must have shape (P, 2) with P >= 1, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise InputError(f"{name} must be finite, got {pts.tolist()}")
    h, w = rgb.shape[:2]
    # Pixel centres are integers, so the image covers [-0.5, w - 0.5) x [-0.5, h - 0.5).
    out = (pts[:, 0] < -0.5) | (pts[:, 0] >= w - 0.5) | (pts[:, 1] < -0.5) | (pts[:, 1] >= h - 0.5)
    if np.any(out):
        raise InputError(
            f"{name} must lie inside the {w}x{h} image (pixel centres 0..{w - 1} x 0..{h - 1}, "
            f"edges at -0.5), got {pts[out].tolist()} outside"
        )
    return np.clip(pts, 0.0, [w - 1, h - 1])


class Segmenter(ABC):
    """A rope segmenter ``S(I)``: prompted once, then tracking frame to frame."""

    name: str = "base"

    @abstractmethod
    def prompt(self, rgb: np.ndarray, points_xy: np.ndarray, labels: np.ndarray | None = None) -> None:
        """Initialise from point prompts on a reference image.

        Parameters
        ----------
        rgb : ndarray, shape (H, W, 3), uint8
            Reference image.
        points_xy : array_like, shape (P, 2)
            Prompt pixels ``(u, v)``.
        labels : array_like, shape (P,), optional
            1 = rope (positive), 0 = background (negative); all positive when omitted.
        """

    @abstractmethod
    def segment(self, rgb: np.ndarray) -> np.ndarray:
        """Rope mask of ``rgb`` (H, W, 3) uint8 -> (H, W) bool."""

    @abstractmethod
    def reset(self) -> None:
        """Forget the temporal tracking state (the prompts stay)."""


@dataclass(frozen=True)
class _Gaussian:
    mean: np.ndarray  # (3,)
    cov_inv: np.ndarray  # (3, 3)

    def d2(self, x: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distance of rows of ``x`` (N, 3) -> (N,)."""
        d = x - self.mean
        return np.einsum("ni,ij,nj->n", d, self.cov_inv, d)


def _fit_gaussian(samples: np.ndarray, pp: PerceptionParams) -> _Gaussian:
    """Robust Gaussian of Lab samples (N, 3) with std floors.

    Concentration steps as in the minimum-covariance-determinant estimator:
    refit on the 60% of samples closest to the current fit, three times, so
    table pixels caught by a prompt disc on the rope's edge do not widen the
    model; then keep every sample within the acceptance threshold and refit.
    """
    floor = np.diag(np.array([pp.colour_min_std_L, pp.colour_min_std_ab, pp.colour_min_std_ab]) ** 2)

    def fit(x: np.ndarray) -> _Gaussian:
        cov = np.cov(x, rowvar=False) if len(x) > 3 else np.zeros((3, 3))
        return _Gaussian(x.mean(axis=0), np.linalg.inv(cov + floor))

    g = _Gaussian(np.median(samples, axis=0), np.linalg.inv(floor))
    h = max(4, int(0.6 * len(samples)))
    for _ in range(3):
        g = fit(samples[np.argsort(g.d2(samples), kind="stable")[:h]])
    keep = g.d2(samples) <= pp.colour_threshold_sq
    if keep.sum() >= 4:
        g = fit(samples[keep])
    return g


class PromptEntry(NamedTuple):
    """One reference image of a prompt file and its point prompts."""

    camera: str | None       # the camera it was taken with, when the file says
    rgb: np.ndarray          # (H, W, 3) uint8
    points: np.ndarray       # (P, 2) float64 pixel (u, v)
    labels: list | None      # 1 = rope, 0 = background, per point (None: all rope)


def read_prompt_file(path: str | Path) -> list[PromptEntry]:
    """Read ``{"points": [[u, v], ...], "labels": [1, ...], "image": "ref.png", "camera": ...}``.

    ``image`` is relative to the JSON file; ``labels`` and ``camera`` are
    optional. A list of such objects (several reference images) is accepted too.

    Raises
    ------
    InputError
        Unreadable JSON or image, a malformed entry or points that are not pixels
        (the message names the file and the entry).
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise InputError(f"prompt file {path}: cannot read JSON ({err})") from err
    entries = []
    if doc == [] or doc == {}:
        raise InputError(f"prompt file {path}: holds no prompts ({json.dumps(doc)}); give at least one "
                         "entry with 'points' on the rope and its reference 'image' (make one with "
                         "`assistdlo prompts LOG`)")
    for i, entry in enumerate(doc if isinstance(doc, list) else [doc]):
        if not isinstance(entry, dict) or "points" not in entry or "image" not in entry:
            raise InputError(
                f"prompt file {path}: entry {i} must be an object with 'points' and 'image', "
                f"got {entry!r:.80}"
            )
        image_path = (path.parent / str(entry["image"])).resolve()
        bgr = cv2.imread(str(image_path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise InputError(f"prompt file {path}: image {image_path} cannot be read")
        try:
            points = np.asarray(entry["points"], dtype=np.float64).reshape(-1, 2)
        except (TypeError, ValueError) as err:
            raise InputError(f"prompt file {path}: entry {i} 'points' must be [[u, v], ...] pixel "
                             f"coordinates, got {entry['points']!r:.80}") from err
        if len(points) == 0:
            raise InputError(f"prompt file {path}: entry {i} has no points; give at least one [u, v] "
                             "pixel on the rope")
        camera = entry.get("camera")
        entries.append(PromptEntry(None if camera is None else str(camera),
                                   cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), points, entry.get("labels")))
    return entries


class ColourModelSegmenter(Segmenter):
    """Prompt-initialised Lab colour model with temporal ROI tracking (the default ``S(I)``)."""

    name = "colour"

    def __init__(self, params: PerceptionParams | None = None) -> None:
        self.pp = or_defaults(params)
        if self.pp.colour_bins not in (4, 8, 16, 32):
            raise InputError(f"perception.colour_bins must be 4, 8, 16 or 32, got {self.pp.colour_bins}")
        self._bits = int(self.pp.colour_bins).bit_length() - 1
        self._pos: list[np.ndarray] = []
        self._pos_hsv: list[np.ndarray] = []
        self._neg: list[np.ndarray] = []
        self._lut: np.ndarray | None = None  # (b^3,) uint8 lookup over RGB bins, 255 = rope
        self._previous: np.ndarray | None = None  # (H, W) uint8 previous mask
        self._rope_hsv: np.ndarray | None = None  # (3,) cached median of _pos_hsv

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_rgb(
        cls,
        rgb: np.ndarray,
        points_xy: np.ndarray,
        labels: np.ndarray | None = None,
        params: PerceptionParams | None = None,
    ) -> ColourModelSegmenter:
        """A segmenter prompted with ``points_xy`` (P, 2) on the reference image ``rgb``."""
        seg = cls(params)
        seg.prompt(rgb, points_xy, labels)
        return seg

    @classmethod
    def from_colour(
        cls,
        colour_rgb: tuple[int, int, int],
        params: PerceptionParams | None = None,
        shading: tuple[float, float] = (0.4, 1.0),
    ) -> ColourModelSegmenter:
        """A segmenter for a rope of known dominant colour (e.g. ``Rope.colour_rgb``), no image.

        The model is fitted to the colour under Lambertian shading factors in
        ``shading`` (dark flank to lit top), as prompts on a real rope would
        sample it. For simulation and quick starts; prompts on a reference
        image are the paper's initialisation.
        """
        rgb = np.asarray(colour_rgb, dtype=np.float64)
        if rgb.shape != (3,) or not np.all((rgb >= 0) & (rgb <= 255)):
            raise InputError(f"colour_rgb must be 3 values in 0-255, got {colour_rgb!r}")
        lo, hi = shading
        if not 0.0 < lo <= hi <= 1.5:
            raise InputError(f"shading must satisfy 0 < low <= high <= 1.5, got {shading!r}")
        ramp = np.linspace(lo, hi, 32)[:, None] * rgb[None, :]  # (32, 3)
        seg = cls(params)
        rows = 2 * int(seg.pp.prompt_radius_px) + 2
        img = np.repeat(np.clip(np.rint(ramp), 0, 255).astype(np.uint8)[None], rows, axis=0)
        seg.prompt(img, np.column_stack([np.arange(32.0), np.full(32, rows // 2)]))
        return seg

    @classmethod
    def from_prompt_file(
        cls, path: str | Path, params: PerceptionParams | None = None
    ) -> ColourModelSegmenter:
        """Build from ``{"points": [[u, v], ...], "labels": [1, ...], "image": "ref.png"}``.

        ``image`` is relative to the JSON file; ``labels`` is optional. A list of
        such objects (several reference images) is accepted too.
        """
        seg = cls(params)
        for entry in read_prompt_file(path):
            seg.prompt(entry.rgb, entry.points, entry.labels)
        return seg

    # ----------------------------------------------------------------- interface
    @property
    def is_prompted(self) -> bool:
        """True once at least one positive prompt was given."""
        return self._lut is not None

    @property
    def rope_hsv(self) -> np.ndarray | None:
        """Median OpenCV HSV (3,) of the positive prompt pixels (None before prompting).

        :func:`~assistdlo.perception.mask.hsv_otsu_mask` uses it to pick its channel.
        """
        if not self._pos_hsv:
            return None
        if self._rope_hsv is None:  # cached: read once per frame by the mask step
            self._rope_hsv = np.median(np.concatenate(self._pos_hsv), axis=0)
            self._rope_hsv.setflags(write=False)
        return self._rope_hsv

    def prompt(self, rgb: np.ndarray, points_xy: np.ndarray, labels: np.ndarray | None = None) -> None:
        """Add the pixels within ``prompt_radius_px`` of each prompt to the rope/background model.

        Calls accumulate: several reference images make one model.
        """
        rgb = check_rgb(rgb)
        pts = _check_points(points_xy, rgb)
        if labels is None:
            lab_flags = np.ones(len(pts), dtype=bool)
        else:
            lab_arr = np.asarray(labels)
            if lab_arr.shape != (len(pts),) or not np.all(np.isin(lab_arr, (0, 1))):
                raise InputError(
                    f"labels must be {len(pts)} values of 0 or 1, got {np.asarray(labels).tolist()}"
                )
            lab_flags = lab_arr.astype(bool)
        lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB)
        hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
        r = int(self.pp.prompt_radius_px)
        dy, dx = np.mgrid[-r : r + 1, -r : r + 1]
        disk = dx**2 + dy**2 <= r * r
        dx, dy = dx[disk], dy[disk]
        h, w = rgb.shape[:2]
        for (u, v), positive in zip(pts, lab_flags, strict=True):
            uu = np.clip(np.rint(u).astype(int) + dx, 0, w - 1)
            vv = np.clip(np.rint(v).astype(int) + dy, 0, h - 1)
            samples = lab[vv, uu].astype(np.float64)  # (n, 3)
            (self._pos if positive else self._neg).append(samples)
            if positive:
                self._pos_hsv.append(hsv[vv, uu])
                self._rope_hsv = None
        if not self._pos:
            raise InputError("prompt needs at least one positive point (label 1), got none")
        self._build()
        self._previous = None

    def _build(self) -> None:
        pos = _fit_gaussian(np.concatenate(self._pos), self.pp)
        neg = _fit_gaussian(np.concatenate(self._neg), self.pp) if self._neg else None
        b = int(self.pp.colour_bins)
        centres = np.rint((np.arange(b) + 0.5) * (256.0 / b)).astype(np.uint8)
        grid_rgb = np.stack(np.meshgrid(centres, centres, centres, indexing="ij"), axis=-1)
        grid = cv2.cvtColor(grid_rgb.reshape(-1, 1, 3), cv2.COLOR_RGB2LAB).reshape(-1, 3)
        grid = grid.astype(np.float64)  # (b^3, 3) Lab of each RGB bin centre
        d_pos = pos.d2(grid)
        rope = d_pos <= self.pp.colour_threshold_sq
        if neg is not None:
            rope &= d_pos < neg.d2(grid)
        self._lut = rope.astype(np.uint8) * np.uint8(255)  # (b^3,) flat lookup over RGB bins

    def reset(self) -> None:
        self._previous = None

    def _classify(self, rgb: np.ndarray) -> np.ndarray:
        """Look each pixel's RGB bin up in the model, (H, W, 3) uint8 -> (H, W) uint8 (255 = rope)."""
        bits = self._bits
        q = rgb >> np.uint8(8 - bits)  # (H, W, 3) bin index per channel
        idx = (q[..., 0].astype(np.uint16) << (2 * bits)) | (q[..., 1].astype(np.uint16) << bits)
        return np.take(self._lut, idx | q[..., 2])

    def colour_at(self, rgb: np.ndarray, uv: np.ndarray) -> np.ndarray:
        """The colour model (no tracking ROI) at pixels ``uv`` (K, 2) int of ``rgb``: (K,) bool.

        What :meth:`segment` of an untracked frame gives there, for K pixels
        instead of the whole image (the instance step only asks at its strands).
        """
        if self._lut is None:
            return np.ones(len(uv), dtype=bool)
        px = rgb[uv[:, 1], uv[:, 0]][None]  # (1, K, 3)
        return self._classify(px)[0] > 0

    def segment(self, rgb: np.ndarray) -> np.ndarray:
        rgb = check_rgb(rgb)
        if self._lut is None:
            return np.ones(rgb.shape[:2], dtype=bool)
        raw = self._classify(rgb)
        out = raw
        prev = self._previous
        if prev is not None and prev.shape == raw.shape:
            k = 2 * int(self.pp.tracking_dilate_px) + 1
            roi = cv2.dilate(prev, cv2.getStructuringElement(cv2.MORPH_RECT, (k, k)))
            tracked = cv2.bitwise_and(raw, roi)
            if cv2.countNonZero(tracked) >= self.pp.min_component_px:
                out = tracked
        self._previous = out
        return out > 0


# --------------------------------------------------------------------------- registry
# the shared backend registry (assistdlo.registry); factory(**kw) -> Segmenter
SEGMENTERS: Registry[Segmenter] = Registry("segmenter")
SEGMENTERS.register("colour", ColourModelSegmenter)
SEGMENTERS.register(
    "sam2",
    "assistdlo.perception.sam2_backend:Sam2Segmenter",  # imported when made
    requires="sam2",
    install=(
        "pip install 'assistdlo[sam2]' (the sam2 package), and give a checkpoint (e.g. "
        "sam2.1_hiera_tiny.pt) as perception.sam2_checkpoint = PATH in a --params TOML or "
        "make_segmenter('sam2', checkpoint=PATH)"
    ),
)


def register_segmenter(
    name: str, factory: Callable[..., Segmenter] | str, requires: str | None = None, install: str = ""
) -> None:
    """Register ``factory(**kw) -> Segmenter`` (or ``"module:attribute"``) under ``name`` in :data:`SEGMENTERS`.

    ``requires`` is an importable module the backend needs; ``install`` says how to
    install it (default ``pip install <requires>``).
    """
    SEGMENTERS.register(name, factory, requires=requires, install=install)


def registered_segmenters() -> list[str]:
    """Every registered backend name, usable or not, sorted."""
    return SEGMENTERS.names()


def available_segmenters() -> list[str]:
    """Registered backends whose required package is importable (``"colour"`` always), sorted."""
    return SEGMENTERS.available()


def make_segmenter(name: str, **kw: object) -> Segmenter:
    """Instantiate the segmenter ``name`` with keyword arguments ``kw`` (:meth:`Registry.make
    <assistdlo.registry.Registry.make>`: an unknown name is an InputError listing the registered
    ones, a missing package a BackendUnavailable saying how to install it)."""
    return SEGMENTERS.make(name, **kw)


def segmenter_from_params(pp: PerceptionParams) -> Segmenter:
    """The segmenter ``pp.segmenter`` built from its parameters (``sam2``: ``pp.sam2_checkpoint``)."""
    if pp.segmenter == "colour":
        return make_segmenter("colour", params=pp)
    if pp.segmenter == "sam2":
        return make_segmenter("sam2", checkpoint=pp.sam2_checkpoint or None)
    return make_segmenter(pp.segmenter)
