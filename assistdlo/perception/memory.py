"""Rope memory across field-of-view loss (the paper's future work).

The long Blue rope leaves the wrist cameras' views; without memory its
unseen part is simply gone after the 1 s timeout, and the barrier has no
funnel under it. :class:`RopeMemory` keeps every rope point seen, on the
coarse voxel grid of the task frame, with the time it was last seen:

* a camera's cloud refreshes the voxels it covers (stamp = the frame's);
* for each remembered voxel that camera did *not* see as rope, the camera's
  view decides: if it projects inside the image, in front of the camera, and
  the depth image there lies beyond it by more than ``memory_clear_m`` (the
  camera looks *through* the place: it is empty), the voxel is forgotten; if
  it is outside the image, or something nearer hides it, it is kept;
* a voxel not seen for ``memory_max_age_s`` is forgotten.

:meth:`RopeMemory.remembered` gives the voxels not seen within the fusion
timeout and not within one coarse voxel of a seen point: the *remembered*
points of :class:`~assistdlo.types.RopeState`. Voxels are keyed by their
integer grid index and kept in key order, so the result does not depend on
the order in which dict entries were made.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from assistdlo.perception.params import PerceptionParams, or_defaults

__all__ = ["CameraView", "RopeMemory"]


@dataclass(frozen=True)
class CameraView:
    """What one camera saw at one instant: enough to tell whether a place is visibly empty.

    Attributes
    ----------
    K : ndarray, shape (3, 3)
        Pinhole intrinsics, pixels.
    T_world_camera : ndarray, shape (4, 4)
        Optical frame in the task frame.
    depth_m : ndarray, shape (H, W)
        Depth along the optical axis, metres (NaN or <= 0 invalid).
    mask : ndarray, shape (H, W), bool, optional
        The rope mask of that frame (a rope pixel there is never "empty").
    """

    K: np.ndarray
    T_world_camera: np.ndarray
    depth_m: np.ndarray
    mask: np.ndarray | None = None


class RopeMemory:
    """Coarse voxels of the rope with their last-seen stamps (see the module doc)."""

    def __init__(self, voxel_m: float, max_age_s: float, clear_m: float, timeout_s: float) -> None:
        """
        Parameters
        ----------
        voxel_m : float
            Edge of the voxel grid, metres (``perception.voxel_coarse_m``).
        max_age_s : float
            A voxel not seen for longer is forgotten; 0 turns memory off (``perception.memory_max_age_s``).
        clear_m : float
            A camera whose depth lies this far beyond a voxel sees that place empty, metres
            (``perception.memory_clear_m``).
        timeout_s : float
            Voxels seen within this time are the fusion's, not memory's (``perception.point_cloud_timeout_s``).
        """
        self.voxel = float(voxel_m)
        self.max_age_s = float(max_age_s)
        self.clear_m = float(clear_m)
        self.timeout_s = float(timeout_s)
        self.reset()

    @classmethod
    def from_params(cls, params: PerceptionParams | None = None) -> RopeMemory:
        """The memory configured by the perception section (default: the paper's values)."""
        pp = or_defaults(params)
        return cls(pp.voxel_coarse_m, pp.memory_max_age_s, pp.memory_clear_m, pp.point_cloud_timeout_s)

    def reset(self) -> None:
        """Forget every voxel."""
        self._keys = np.zeros((0, 3), dtype=np.int64)   # (V, 3) voxel indices, sorted
        self._pts = np.zeros((0, 3))                     # (V, 3) centroid of the last sighting
        self._stamp = np.zeros(0)                        # (V,) seconds, last seen

    @property
    def enabled(self) -> bool:
        return self.max_age_s > 0.0

    def __len__(self) -> int:
        return len(self._keys)

    def update(self, stamp: float, points_world: np.ndarray, view: CameraView | None = None) -> None:
        """Refresh with one camera's cloud (K, 3) at ``stamp``; clear what ``view`` shows empty."""
        if not self.enabled:
            return
        pts = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        keep = np.ones(len(self._keys), dtype=bool)
        new_keys = np.floor(pts / self.voxel).astype(np.int64) if len(pts) else np.zeros((0, 3), np.int64)
        if view is not None and len(self._keys):
            keep &= ~self._seen_empty(view)
        if len(new_keys):  # refreshed voxels: drop the old entries, add the new centroids
            uk, inv = np.unique(new_keys, axis=0, return_inverse=True)
            inv = inv.reshape(-1)
            cnt = np.bincount(inv, minlength=len(uk)).astype(np.float64)
            cen = np.column_stack([np.bincount(inv, weights=pts[:, d], minlength=len(uk)) for d in range(3)])
            cen /= cnt[:, None]
            if len(self._keys):
                old = _rows_in(self._keys, uk)
                keep &= ~old
            keys = np.concatenate([self._keys[keep], uk])
            p = np.concatenate([self._pts[keep], cen])
            s = np.concatenate([self._stamp[keep], np.full(len(uk), float(stamp))])
        else:
            keys, p, s = self._keys[keep], self._pts[keep], self._stamp[keep]
        order = np.lexsort(keys.T[::-1])
        self._keys, self._pts, self._stamp = keys[order], p[order], s[order]

    def _seen_empty(self, view: CameraView) -> np.ndarray:
        """(V,) True for voxels the camera looks through (valid depth beyond them, no rope pixel)."""
        T = np.asarray(view.T_world_camera, dtype=np.float64)
        R, t = T[:3, :3], T[:3, 3]
        pc = (self._pts - t) @ R  # world -> camera: R^T (p - t), rows
        z = pc[:, 2]
        front = z > 1e-6
        K = np.asarray(view.K, dtype=np.float64)
        u = np.full(len(z), -1.0)
        v = np.full(len(z), -1.0)
        u[front] = K[0, 0] * pc[front, 0] / z[front] + K[0, 2]
        v[front] = K[1, 1] * pc[front, 1] / z[front] + K[1, 2]
        h, w = view.depth_m.shape
        ui, vi = np.rint(u).astype(np.int64), np.rint(v).astype(np.int64)
        inside = front & (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
        out = np.zeros(len(z), dtype=bool)
        if not inside.any():
            return out
        d = view.depth_m[vi[inside], ui[inside]].astype(np.float64)
        empty = np.isfinite(d) & (d > 0) & (d > z[inside] + self.clear_m)
        if view.mask is not None:
            empty &= ~view.mask[vi[inside], ui[inside]]
        out[inside] = empty
        return out

    def remembered(self, now: float, seen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points (R, 3) and ages (R,) not seen within the timeout nor near a ``seen`` point (N, 3).

        Voxels older than ``memory_max_age_s`` are dropped for good.
        """
        if not self.enabled or not len(self._keys):
            return np.zeros((0, 3)), np.zeros(0)
        age = float(now) - self._stamp
        alive = age <= self.max_age_s
        self._keys, self._pts, self._stamp = self._keys[alive], self._pts[alive], self._stamp[alive]
        age = age[alive]
        cand = age > self.timeout_s
        if len(seen) and cand.any():
            d, _ = cKDTree(seen).query(self._pts[cand])
            idx = np.flatnonzero(cand)
            cand[idx[d <= self.voxel]] = False
        return self._pts[cand].copy(), age[cand]


def _rows_in(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a),) True for rows of ``a`` (N, 3) int that occur in ``b`` (M, 3) int."""
    if not len(b):
        return np.zeros(len(a), dtype=bool)
    both = np.concatenate([a, b])
    _, inv = np.unique(both, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    in_b = np.zeros(inv.max() + 1, dtype=bool)
    in_b[inv[len(a):]] = True
    return in_b[inv[: len(a)]]
