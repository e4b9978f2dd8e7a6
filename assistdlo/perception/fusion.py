"""Multi-view fusion: per-camera clouds in the task frame -> one :class:`RopeState`.

Each camera's latest cloud is kept with its stamp. At ``state(now)`` a cloud
older than ``point_cloud_timeout_s`` (paper: 1.0 s) is dropped, the rest are
united, and the union is voxel-downsampled with open3d at two resolutions:
``voxel_coarse_m`` for control and ``voxel_fine_m`` for display. Output points
are sorted lexicographically so the state is byte-identical for the same
input, whatever open3d's internal hash order.

Flags: ``empty`` when no point survives; ``stale`` when clouds were received
but every one is older than the timeout (the state then carries the newest
stamp seen, so consumers can also test its age); ``implausible`` when a
camera's latest mask was implausible: its cloud is *not* fused (an empty
contribution), so control never acts on it, and its crossings are not reported
(``RopeState.n_crossings`` is None when no plausible camera counted any).

With ``memory_max_age_s > 0`` a :class:`~assistdlo.perception.memory.RopeMemory`
keeps rope seen earlier and now out of view: the state's ``remembered`` points
(for the barrier only; the 1 s timeout still applies to the seen points and
still decides the fallback to PT).
"""

from __future__ import annotations

import numpy as np

from assistdlo.errors import InputError
from assistdlo.perception.memory import CameraView, RopeMemory
from assistdlo.perception.params import PerceptionParams, or_defaults
from assistdlo.sysdeps import open3d
from assistdlo.types import RopeState, as_points

__all__ = ["RopeFusion", "voxel_downsample"]


def voxel_downsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """Open3d voxel-grid downsampling (one centroid per occupied voxel), sorted rows (M, 3)."""
    pts = as_points("points", points)
    if len(pts) == 0 or voxel_m <= 0:
        return pts.copy()
    return _voxel_downsample(pts, voxel_m)


def _voxel_downsample(pts: np.ndarray, voxel_m: float) -> np.ndarray:
    """:func:`voxel_downsample` of points (N >= 1, 3) already checked finite, ``voxel_m > 0``."""
    o3d = open3d()
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    out = np.asarray(cloud.voxel_down_sample(float(voxel_m)).points, dtype=np.float64)
    order = out[:, 0].argsort(kind="stable")
    x = out[order, 0]
    if (x[1:] == x[:-1]).any():  # a repeated x: sort by y and z too
        order = np.lexsort((out[:, 2], out[:, 1], out[:, 0]))
    return out[order]


class RopeFusion:
    """Union of the cameras' latest clouds, with timeout and dual-resolution voxels."""

    def __init__(self, params: PerceptionParams | None = None) -> None:
        self.pp = or_defaults(params)
        self._clouds: dict[str, tuple[float, np.ndarray]] = {}
        self._extra: dict[str, tuple[tuple, bool]] = {}  # camera -> (crossings, implausible)
        self._cache: tuple[tuple, RopeState] | None = None
        self.memory = RopeMemory.from_params(self.pp)
        self._version = 0

    def add(
        self, camera: str, stamp: float, points_world: np.ndarray, view: CameraView | None = None,
        crossings: tuple = (), implausible: bool = False,
    ) -> None:
        """Store ``camera``'s cloud (K, 3) in the task frame taken at ``stamp`` (seconds).

        A cloud older than the one already held for that camera is ignored.
        ``view`` (the frame's intrinsics, pose, depth and mask) lets rope memory
        forget places the camera sees empty; ``crossings`` is the frame's
        crossing list; an ``implausible`` cloud is replaced by an empty one.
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
        if implausible:
            pts = np.zeros((0, 3))
            pts.setflags(write=False)
        self._clouds[camera] = (stamp, pts)
        self._extra[camera] = (tuple(crossings), bool(implausible))
        if self.memory.enabled:
            self.memory.update(stamp, pts, None if implausible else view)
            self._version += 1

    @staticmethod
    def _downsample(union: np.ndarray, voxel_m: float) -> np.ndarray:
        """:func:`voxel_downsample` of the union of stored clouds (each checked by :meth:`add`)."""
        if len(union) == 0 or voxel_m <= 0:
            return union.copy()
        return _voxel_downsample(union, voxel_m)

    def reset(self) -> None:
        """Forget every cloud."""
        self._clouds.clear()
        self._extra.clear()
        self._cache = None
        self.memory.reset()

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
            rem, age = self.memory.remembered(now, np.zeros((0, 3)))
            return RopeState(newest, np.zeros((0, 3)), np.zeros((0, 3)), {}, frozenset({"stale"}), rem, age)
        key = (*tuple((c, s, id(p)) for c, (s, p) in fresh.items()), self._version)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        union = np.concatenate([p for _, p in fresh.values()])
        stamp = max(s for s, _ in fresh.values())
        sources = {c: s for c, (s, _) in fresh.items()}
        coarse = self._downsample(union, self.pp.voxel_coarse_m)
        rem, age = self.memory.remembered(now, coarse)
        extra = {c: self._extra.get(c, ((), False)) for c in fresh}
        state = RopeState(
            stamp,
            coarse,
            self._downsample(union, self.pp.voxel_fine_m),
            sources,
            remembered=rem,
            remembered_age_s=age,
            crossings={c: x[0] for c, x in extra.items() if x[0] and not x[1]},  # none from implausible
            implausible_cameras=tuple(c for c, x in extra.items() if x[1]),
        )
        self._cache = (key, state)
        return state
