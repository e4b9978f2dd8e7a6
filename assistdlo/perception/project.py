"""Pinhole back-projection of trace nodes and the camera-to-task-frame transform.

A node's depth is the median of the valid depths in a ``depth_window_px``
square around it (restricted to the rope mask when one is given), so holes,
edge dropouts and quantisation noise do not reach the 3D points. Depths that
are NaN, zero or outside ``[depth_min_m, depth_max_m]`` are invalid; a node
with no valid depth in its window is dropped (``valid`` False).

A depth camera measures the rope's near surface, one radius in front of its
axis. Each point is therefore moved ``surface_offset_m`` further along its
viewing ray (``p = z * r + offset * r / |r|`` with ``r = ((u - cx) / fx,
(v - cy) / fy, 1)``), which puts it on the centreline for a rope seen
side-on; set the offset to 0 for raw surface points.
"""

from __future__ import annotations

import numpy as np

from assistdlo.errors import InputError
from assistdlo.perception.mask import check_mask
from assistdlo.perception.params import PerceptionParams, or_defaults

__all__ = ["backproject", "check_intrinsics", "depth_at", "to_world"]


def check_intrinsics(K: object, name: str = "K") -> tuple[float, float, float, float]:
    """Validate a (3, 3) pinhole matrix and return ``(fx, fy, cx, cy)``."""
    try:
        arr = np.asarray(K, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise InputError(f"{name} must be a (3, 3) numeric matrix, got {K!r:.80}") from err
    if arr.shape != (3, 3):
        raise InputError(f"{name} must have shape (3, 3), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr.tolist()}")
    fx, fy, cx, cy = arr[0, 0], arr[1, 1], arr[0, 2], arr[1, 2]
    if fx <= 0 or fy <= 0:
        raise InputError(f"{name} focal lengths must be > 0, got fx={fx} fy={fy}")
    return float(fx), float(fy), float(cx), float(cy)


def _check_nodes(nodes_px: object) -> np.ndarray:
    arr = np.asarray(nodes_px, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 2))
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise InputError(f"nodes_px must have shape (K, 2), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError("nodes_px must be finite, got NaN or inf")
    return arr


def _check_depth(depth_m: object) -> np.ndarray:
    if not isinstance(depth_m, np.ndarray):
        raise InputError(f"depth_m must be a numpy array (H, W) float, got {type(depth_m).__name__}")
    if depth_m.ndim != 2:
        raise InputError(f"depth_m must be 2-D (H, W), got shape {depth_m.shape}")
    if depth_m.dtype not in (np.float32, np.float64):
        raise InputError(
            f"depth_m must be float32 or float64 metres, got dtype {depth_m.dtype} "
            "(convert uint16 millimetres with depth_mm * 0.001)"
        )
    return depth_m


def depth_at(
    nodes_px: np.ndarray,
    depth_m: np.ndarray,
    params: PerceptionParams | None = None,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """Median valid depth in a window around each node, metres; NaN where none, shape (K,)."""
    pp = or_defaults(params)
    nodes = _check_nodes(nodes_px)
    depth = _check_depth(depth_m)
    h, w = depth.shape
    if mask is not None:
        mask = check_mask(mask)
        if mask.shape != depth.shape:
            raise InputError(f"mask must have shape {depth.shape}, got {mask.shape}")
    r = max(0, int(pp.depth_window_px) // 2)
    dy, dx = np.mgrid[-r : r + 1, -r : r + 1]
    u = np.rint(nodes[:, 0]).astype(np.int64)[:, None] + dx.ravel()[None, :]  # (K, w*w)
    v = np.rint(nodes[:, 1]).astype(np.int64)[:, None] + dy.ravel()[None, :]
    inb = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    uc, vc = np.clip(u, 0, w - 1), np.clip(v, 0, h - 1)
    z = depth[vc, uc].astype(np.float64)
    ok = inb & np.isfinite(z) & (z >= pp.depth_min_m) & (z <= pp.depth_max_m)
    if mask is not None:
        ok &= mask[vc, uc]
    z = np.where(ok, z, np.inf)
    z.sort(axis=1)
    n = ok.sum(axis=1)
    rows = np.arange(len(z))
    lo = z[rows, np.maximum((n - 1) // 2, 0)]
    hi = z[rows, np.maximum(n // 2, 0)]
    return np.where(n > 0, 0.5 * (lo + hi), np.nan)


def backproject(
    nodes_px: np.ndarray,
    depth_m: np.ndarray,
    K: np.ndarray,
    params: PerceptionParams | None = None,
    *,
    mask: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Back-project pixel nodes to 3D points in the camera optical frame.

    Parameters
    ----------
    nodes_px : ndarray, shape (K, 2)
        Pixel coordinates ``(u, v)``.
    depth_m : ndarray, shape (H, W), float32/float64
        Depth along the optical axis, metres; NaN or 0 where invalid.
    K : ndarray, shape (3, 3)
        Intrinsics.
    params : PerceptionParams, optional
    mask : ndarray, shape (H, W), bool, optional
        Only depths of these pixels are used (the rope mask).

    Returns
    -------
    points_cam : ndarray, shape (K, 3)
        Metres, optical frame (x right, y down, z forward); rows of invalid nodes are 0.
    valid : ndarray, shape (K,), bool
    """
    pp = or_defaults(params)
    fx, fy, cx, cy = check_intrinsics(K)
    nodes = _check_nodes(nodes_px)
    z = depth_at(nodes, depth_m, pp, mask)
    valid = np.isfinite(z)
    ray = np.column_stack(
        [(nodes[:, 0] - cx) / fx, (nodes[:, 1] - cy) / fy, np.ones(len(nodes))]
    )  # (K, 3)
    zz = np.where(valid, z, 0.0)
    pts = ray * zz[:, None]
    if pp.surface_offset_m:
        pts += pp.surface_offset_m * ray / np.linalg.norm(ray, axis=1, keepdims=True)
    pts[~valid] = 0.0
    return pts, valid


def to_world(points_cam: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
    """Transform camera-frame points (K, 3) by the pose ``T_world_camera`` (4, 4) -> (K, 3)."""
    T = np.asarray(T_world_camera, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"T_world_camera must be a finite (4, 4) matrix, got shape {T.shape}")
    p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    return p @ T[:3, :3].T + T[:3, 3]
