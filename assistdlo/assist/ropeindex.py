"""KD-trees over one rope state, built once and shared by intent and barrier.

A :class:`RopeIndex` holds the coarse points of one :class:`~assistdlo.types.RopeState`
with a 3-D ``cKDTree`` (intent: L1 nearest point, r_step neighbourhood, k
nearest for the tangent) and a 2-D ``cKDTree`` over the table-plane projection
(the height-field barrier's nearest funnel, and :meth:`HeightFieldBarrier.surface`
for many query points). Perception publishes a new state at about 10 Hz while
control runs at 100 Hz, so :class:`IndexCache` rebuilds the index only when the
state object changes.

The trees are built lazily, on first use. The control hot path asks for one
nearest point per arm and step: on a few hundred points a vectorised brute force
over the coordinate columns (:meth:`RopeIndex.nearest_xy`,
:meth:`RopeIndex.nearest_l1`) costs a few microseconds, several times less than
a single ``cKDTree.query`` call (whose per-call overhead dominates at this size).
The PCA tangent's k nearest points (:meth:`RopeIndex.knn`) and the r_step balls
(:meth:`RopeIndex.ball`) are brute forces too, so a new rope state usually
builds no tree at all. They return exactly the tree's rows: where two squared
distances (or one and the radius) are within ``_TIE_RTOL`` of each other, the
order could depend on how each side rounds, and the tree answers instead.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from assistdlo.types import RopeState, as_points

__all__ = ["IndexCache", "RopeIndex"]

# Squared distances (or a squared distance and r^2) this close, relative, count as a tie: the
# k-d tree then answers, so the brute forces return exactly its rows whatever the rounding of
# each side (a distance rounds differently by an ulp or so, 1e-16 relative, at most)
_TIE_RTOL = 1e-9


class RopeIndex:
    """Spatial index of a rope point set.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        Rope points in the task frame, metres; N >= 1.
    """

    def __init__(self, points: np.ndarray) -> None:
        self._setup(as_points("points", points))

    @classmethod
    def from_state(cls, rope: RopeState) -> RopeIndex:
        """Index of ``rope.coarse``, which :class:`RopeState` has already validated."""
        index = cls.__new__(cls)
        index._setup(rope.coarse)
        return index

    def _setup(self, points: np.ndarray) -> None:
        self.points = points  # (N, 3), finite
        self.xy = np.ascontiguousarray(self.points[:, :2])  # (N, 2)
        cols = np.ascontiguousarray(self.points.T)  # (3, N): contiguous coordinate columns
        self._px, self._py, self._pz = cols[0], cols[1], cols[2]
        self._tangents: dict[tuple[int, int], np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.points)

    @cached_property
    def tree(self) -> cKDTree:
        """3-D ``cKDTree`` over :attr:`points` (built on first use)."""
        return cKDTree(self.points)

    @cached_property
    def tree_xy(self) -> cKDTree:
        """2-D ``cKDTree`` over :attr:`xy` (built on first use)."""
        return cKDTree(self.xy)

    def nearest_xy(self, x: float, y: float) -> int:
        """Row of the point nearest to ``(x, y)`` in the table plane (Euclidean).

        Parameters
        ----------
        x, y : float
            Table-plane coordinates, metres.
        """
        dx = self._px - x
        dy = self._py - y
        dx *= dx
        dy *= dy
        dx += dy
        return int(dx.argmin())

    def _d2(self, x: float, y: float, z: float) -> np.ndarray:
        """(N,) squared Euclidean distances of the points to ``(x, y, z)`` (a fresh array)."""
        dx = self._px - x
        dy = self._py - y
        dz = self._pz - z
        dx *= dx
        dy *= dy
        dz *= dz
        dx += dy
        dx += dz
        return dx

    def knn(self, index: int, k: int) -> np.ndarray:
        """Rows of the ``k`` points nearest to point ``index``, nearest first (``k <= N``).

        The rows ``cKDTree.query(points[index], k)`` returns, by a brute force
        (a stable sort of the squared distances); with a near tie among the
        ``k + 1`` smallest (a duplicate point, a symmetric neighbour) the tree
        answers, since its order of tied points is its own.
        """
        x, y, z = self.points[index].tolist()
        d2 = self._d2(x, y, z)
        order = np.argsort(d2, kind="stable")
        s = d2[order[:k + 1]]  # the k + 1 smallest, ascending (all N when k = N)
        if (s[1:] - s[:-1] <= _TIE_RTOL * s[1:]).any():
            _, nn = self.tree.query(self.points[index], k=k)
            return nn
        return order[:k]

    def ball(self, centre: np.ndarray, r: float) -> list[int]:
        """Rows within ``r`` (Euclidean, metres) of ``centre`` (3,): those of ``cKDTree.query_ball_point``.

        In ascending row order from the brute force, or in the tree's own order
        when a point lies within rounding of the sphere (squared distance within
        ``_TIE_RTOL`` of ``r**2``), where the two could disagree. The order
        matters only to ties of a later search over the rows.
        """
        x, y, z = centre.tolist()
        d2 = self._d2(x, y, z)
        r2 = r * r
        if (np.abs(d2 - r2) <= _TIE_RTOL * r2).any():
            return self.tree.query_ball_point(centre, r)
        return np.flatnonzero(d2 <= r2).tolist()

    def nearest_l1(self, x: float, y: float, z: float) -> int:
        """Row of the point nearest to ``(x, y, z)`` in the L1 (Manhattan) metric."""
        d = np.abs(self._px - x)
        d += np.abs(self._py - y)
        d += np.abs(self._pz - z)
        return int(d.argmin())

    def tangent(self, index: int, k: int) -> np.ndarray:
        """Unit tangent at point ``index``: the principal axis of its k nearest points.

        Returns
        -------
        ndarray, shape (3,)
            Sign is arbitrary (a strand has no direction). With fewer than two
            points the result is ``(1, 0, 0)``.
        """
        key = (index, k)
        cached = self._tangents.get(key)
        if cached is not None:
            return cached
        k = min(k, len(self.points))
        if k < 2:
            t = np.array([1.0, 0.0, 0.0])
        else:
            local = self.points[self.knn(index, k)]  # (k, 3), nearest first
            centred = local - local.sum(axis=0) / k  # bit-identical to local.mean(axis=0), cheaper
            _, vecs = np.linalg.eigh(centred.T @ centred)  # ascending eigenvalues
            t = vecs[:, -1]
        t.setflags(write=False)
        self._tangents[key] = t
        return t


class IndexCache:
    """Remembers the :class:`RopeIndex` of the most recent rope state (by identity)."""

    def __init__(self) -> None:
        self._rope: RopeState | None = None
        self._index: RopeIndex | None = None

    def get(self, rope: RopeState) -> RopeIndex:
        """Index of ``rope.coarse``; built on the first call for a new state object."""
        if rope is not self._rope or self._index is None:
            self._index = RopeIndex.from_state(rope)
            self._rope = rope
        return self._index
