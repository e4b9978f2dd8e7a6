"""Optional SAM 2 segmenter (``make_segmenter("sam2", checkpoint=PATH)``).

Imported only when the ``sam2`` package is installed; nothing here runs in CI
(no weights can be downloaded at run time). The paper's scheme: point prompts
on a reference image initialise the model, then each frame is segmented with
the previous mask's low-resolution logits as the mask prompt (tracking).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from assistdlo.errors import BackendUnavailable, InputError
from assistdlo.perception.segment import Segmenter, check_rgb

__all__ = ["Sam2Segmenter"]

_HINT = (
    "download a SAM 2 checkpoint (e.g. sam2.1_hiera_tiny.pt from "
    "https://github.com/facebookresearch/sam2#download-checkpoints) and set "
    "perception.sam2_checkpoint = PATH in a --params TOML (or pass checkpoint=PATH); the "
    "package comes with pip install 'assistdlo[sam2]'"
)


class Sam2Segmenter(Segmenter):
    """SAM 2 image predictor used frame by frame with mask-logit tracking."""

    name = "sam2"

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        config: str = "configs/sam2.1/sam2.1_hiera_t.yaml",
        device: str = "cpu",
    ) -> None:
        if checkpoint is None or str(checkpoint) == "":
            raise BackendUnavailable(f"segmenter 'sam2' has no checkpoint (perception.sam2_checkpoint is "
                                     f"empty): {_HINT}")
        if not Path(checkpoint).is_file():
            raise BackendUnavailable(f"segmenter 'sam2': checkpoint {str(checkpoint)!r} "
                                     f"(perception.sam2_checkpoint) is not a file: {_HINT}")
        try:
            from sam2.build_sam import build_sam2
            from sam2.sam2_image_predictor import SAM2ImagePredictor
        except ImportError as err:  # pragma: no cover - depends on the optional package
            raise BackendUnavailable(f"segmenter 'sam2' cannot import sam2 ({err})") from err
        self._predictor = SAM2ImagePredictor(build_sam2(config, str(checkpoint), device=device))
        self._points: np.ndarray | None = None
        self._labels: np.ndarray | None = None
        self._logits: np.ndarray | None = None

    def prompt(self, rgb: np.ndarray, points_xy: np.ndarray, labels: np.ndarray | None = None) -> None:
        rgb = check_rgb(rgb)
        pts = np.asarray(points_xy, dtype=np.float32)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) == 0:
            raise InputError(f"points_xy must have shape (P, 2), got shape {pts.shape}")
        lab = np.ones(len(pts), dtype=np.int32) if labels is None else np.asarray(labels, np.int32)
        self._predictor.set_image(rgb)
        _, _, logits = self._predictor.predict(
            point_coords=pts, point_labels=lab, multimask_output=False
        )
        self._points, self._labels, self._logits = pts, lab, logits

    def segment(self, rgb: np.ndarray) -> np.ndarray:
        rgb = check_rgb(rgb)
        if self._points is None:
            return np.ones(rgb.shape[:2], dtype=bool)
        self._predictor.set_image(rgb)
        masks, _, logits = self._predictor.predict(
            point_coords=None if self._logits is not None else self._points,
            point_labels=None if self._logits is not None else self._labels,
            mask_input=self._logits,
            multimask_output=False,
        )
        self._logits = logits
        return np.asarray(masks[0]) > 0

    def reset(self) -> None:
        self._logits = None
