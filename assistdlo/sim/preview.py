"""Preview pictures of the synthetic scenes (for ``assistdlo demo`` and the docs).

One contact sheet per shape: the left wrist, right wrist and main camera RGB views with the
visible ground-truth centreline samples drawn on them in green (occluded ones are not
drawn), and below each its depth image (colour map, black = invalid) and its rope mask.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from assistdlo.files import atomic_path
from assistdlo.sim.params import SimParams
from assistdlo.sim.scene import (
    SHAPES,
    View,
    default_ee_poses,
    intrinsics,
    main_camera_pose,
    make_scene,
    render,
    wrist_camera_pose,
)

__all__ = ["contact_sheet", "demo"]


def _depth_rgb(view: View, z_min: float, z_max: float) -> np.ndarray:
    d = view.frame.depth_m
    scaled = np.clip((np.nan_to_num(d, nan=z_max) - z_min) / max(z_max - z_min, 1e-6), 0, 1)
    img = cv2.applyColorMap((255 * (1 - scaled)).astype(np.uint8), cv2.COLORMAP_TURBO)[:, :, ::-1]
    img = img.copy()
    img[np.isnan(d)] = 0
    return img


def contact_sheet(views: list[View]) -> np.ndarray:
    """RGB (with visible centreline), depth and mask of each view, as one (3H, nW, 3) image."""
    cols = []
    for v in views:
        rgb = v.frame.rgb.copy()
        pts = v.centreline_px[v.centreline_visible]
        for u, w in np.rint(pts[::3]).astype(int):
            cv2.circle(rgb, (int(u), int(w)), 1, (0, 255, 0), -1)
        finite = v.frame.depth_m[np.isfinite(v.frame.depth_m)]
        lo, hi = (float(np.percentile(finite, 1)), float(np.percentile(finite, 99))) if len(finite) \
            else (0.0, 1.0)
        mask = np.repeat(v.mask[:, :, None], 3, axis=2).astype(np.uint8) * 255
        cols.append(np.concatenate([rgb, _depth_rgb(v, lo, hi), mask], axis=0))
    return np.concatenate(cols, axis=1)


def demo(out: Path, sp: SimParams) -> list[str]:
    """Write one contact sheet per shape under ``out/figures/sim_<shape>.png``; return lines."""
    K = intrinsics(sp.width_px, sp.height_px, sp.hfov_deg)
    lines = []
    for i, shape in enumerate(SHAPES):
        sc = make_scene("Blue" if shape != "knot" else "Red", shape, seed=i, params=sp)
        ee = default_ee_poses(sc, sp)
        poses = {"left": wrist_camera_pose(ee["left"], sp), "right": wrist_camera_pose(ee["right"], sp),
                 "main": main_camera_pose(sc, sp)}
        views = [render(sc, T, K, width=sp.width_px, height=sp.height_px, camera=cam, seed=i,
                        params=sp) for cam, T in poses.items()]
        path = Path(out) / "figures" / f"sim_{shape}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path, suffix=".png") as tmp:
            if not cv2.imwrite(str(tmp), contact_sheet(views)[:, :, ::-1]):
                raise OSError(f"could not write {path}")
        share = " ".join(f"{c} {v.centreline_visible.mean():.0%}" for c, v in zip(poses, views, strict=True))
        lines.append(f"sim {shape} ({sc.rope.name}, seed {i}, {len(sc.distractors)} distractors, "
                     f"{len(sc.crossings)} crossings): visible centreline {share} -> {path}")
    return lines
