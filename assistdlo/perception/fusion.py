"""Multi-view fusion: per-camera clouds in the task frame -> one :class:`RopeState`.

Each camera's latest cloud is kept with its stamp. At ``state(now)`` a cloud
older than ``point_cloud_timeout_s`` (paper: 1.0 s) is dropped, the rest are
united, and the union is voxel-downsampled with open3d at two resolutions:
``voxel_coarse_m`` for control and ``voxel_fine_m`` for display. Output points
are sorted lexicographically so the state is byte-identical for the same
input, whatever open3d's internal hash order.

Flags: ``empty`` when no point survives; ``stale`` when clouds were received
but every one is older than the timeout (the state then carries the newest
stamp seen, so consumers can also test its age).
"""

from __future__ import annotations

import numpy as np

from assistdlo.errors import InputError
from assistdlo.params import Params, PerceptionParams
from assistdlo.perception.segment import perception_params
from assistdlo.sysdeps import open3d
from assistdlo.types import RopeState, as_points

__all__ = ["RopeFusion", "voxel_downsample"]


def voxel_downsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """Open3d voxel-grid downsampling (one centroid per occupied voxel), sorted rows (M, 3)."""
    pts = as_points("points", points)
    if len(pts) == 0 or voxel_m <= 0:
        return pts.copy()
    o3d = open3d()
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    out = np.asarray(cloud.voxel_down_sample(float(voxel_m)).points, dtype=np.float64)
    order = np.lexsort((out[:, 2], out[:, 1], out[:, 0]))
    return out[order]


class RopeFusion:
    """Union of the cameras' latest clouds, with timeout and dual-resolution voxels."""

    def __init__(self, params: Params | PerceptionParams | None = None) -> None:
        self.pp = perception_params(params)
        self._clouds: dict[str, tuple[float, np.ndarray]] = {}
        self._cache: tuple[tuple, RopeState] | None = None

    def add(self, camera: str, stamp: float, points_world: np.ndarray) -> None:
        """Store ``camera``'s cloud (K, 3) in the task frame taken at ``stamp`` (seconds).

        A cloud older than the one already held for that camera is ignored.
        """
        if not isinstance(camera, str) or not camera:
            raise InputError(f"camera must be a non-empty string, got {camera!r}")
        stamp = float(stamp)
        if not np.isfinite(stamp):
            raise InputError(f"stamp must be finite, got {stamp}")
        pts = as_points("points_world", points_world).copy()
        pts.setflags(write=False)
        held = self._clouds.get(camera)
        if held is not None and held[0] > stamp:
            return
        self._clouds[camera] = (stamp, pts)

    def reset(self) -> None:
        """Forget every cloud."""
        self._clouds.clear()
        self._cache = None

    @property
    def cameras(self) -> list[str]:
        """Cameras that have delivered a cloud."""
        return sorted(self._clouds)

    def state(self, now: float) -> RopeState:
        """The fused state at time ``now`` (seconds)."""
        now = float(now)
        if not np.isfinite(now):
            raise InputError(f"now must be finite, got {now}")
        timeout = self.pp.point_cloud_timeout_s
        fresh = {c: v for c, v in sorted(self._clouds.items()) if now - v[0] <= timeout}
        if not fresh:
            if not self._clouds:
                return RopeState.empty(now)
            newest = max(s for s, _ in self._clouds.values())
            return RopeState(newest, np.zeros((0, 3)), np.zeros((0, 3)), {}, frozenset({"stale"}))
        key = tuple((c, s, id(p)) for c, (s, p) in fresh.items())
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        union = np.concatenate([p for _, p in fresh.values()])
        stamp = max(s for s, _ in fresh.values())
        sources = {c: s for c, (s, _) in fresh.items()}
        state = RopeState(
            stamp,
            voxel_downsample(union, self.pp.voxel_coarse_m),
            voxel_downsample(union, self.pp.voxel_fine_m),
            sources,
        )
        self._cache = (key, state)
        return state
