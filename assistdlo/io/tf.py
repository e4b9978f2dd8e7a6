"""A TF buffer for replay: store transform samples, interpolate, compose chains.

Samples are stored per edge ``(parent, child)``. A lookup at time ``t`` walks
both frames up to their common ancestor and composes the edges, each
interpolated at ``t`` (linear for translation, :class:`scipy.spatial.transform.Slerp`
for rotation). Static edges (``/tf_static``) hold at every time. A lookup
outside an edge's sample range, or across a gap longer than ``max_gap_s``,
raises :class:`~assistdlo.errors.MissingTransformError` naming the frames, the
time and the available range, as tf2 would.

>>> import numpy as np
>>> from assistdlo.io.decode import TransformSample
>>> buf = TFBuffer(max_gap_s=2.0)
>>> buf.add(TransformSample(0.0, "world", "cam", np.zeros(3), np.array([0, 0, 0, 1.0])))
>>> buf.add(TransformSample(1.0, "world", "cam", np.array([1.0, 0, 0]), np.array([0, 0, 0, 1.0])))
>>> buf.lookup("world", "cam", 0.25)[:3, 3].tolist()
[0.25, 0.0, 0.0]
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from assistdlo.errors import MissingTransformError, format_choices
from assistdlo.io.decode import TransformSample

__all__ = ["TFBuffer"]

_EPS_S = 1e-9


def _frame(name: str) -> str:
    return name.lstrip("/")


class _Edge:
    def __init__(self, static: bool) -> None:
        self.static = static
        self.samples: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._built: tuple[np.ndarray, np.ndarray, Slerp | None, Rotation] | None = None

    def add(self, s: TransformSample) -> None:
        self.samples[float(s.stamp)] = (np.asarray(s.translation, float), np.asarray(s.quaternion, float))
        self._built = None

    def build(self) -> tuple[np.ndarray, np.ndarray, Slerp | None, Rotation]:
        if self._built is None:
            stamps = np.array(sorted(self.samples))  # (S,)
            trans = np.array([self.samples[t][0] for t in stamps])  # (S, 3)
            rots = Rotation.from_quat(np.array([self.samples[t][1] for t in stamps]))
            slerp = Slerp(stamps, rots) if len(stamps) > 1 else None
            self._built = (stamps, trans, slerp, rots)
            self._last_R = rots[len(stamps) - 1].as_matrix()  # (3, 3) the held rotation
        return self._built

    def rotation_at(self, t: float) -> np.ndarray:
        """``Slerp(stamps, rots)(t).as_matrix()`` (3, 3) for ``t`` inside the samples.

        The same operations as :meth:`Slerp.__call__` (segment search, ``alpha``,
        ``R_i * Rotation.from_rotvec(alpha * rotvec_i)``) on the one segment, without
        its per-call array-API checks: bit-identical and about 3x faster (a test
        compares the two on random samples).
        """
        stamps, _, slerp, _ = self.build()
        i = 0 if t == stamps[0] else int(np.searchsorted(stamps, t)) - 1
        alpha = (t - stamps[i]) / slerp.timedelta[i]
        rot = slerp.rotations[i : i + 1] * Rotation.from_rotvec(slerp.rotvecs[i : i + 1] * alpha)
        return rot.as_matrix()[0]


class TFBuffer:
    """Transform samples per edge with interpolated, composed lookups.

    Parameters
    ----------
    max_gap_s : float
        Samples further apart than this are not interpolated across
        (``params.replay.tf_max_gap_s``).
    """

    def __init__(self, max_gap_s: float = 0.5) -> None:
        self.max_gap_s = float(max_gap_s)
        self._edges: dict[tuple[str, str], _Edge] = {}
        self._parent: dict[str, str] = {}

    def add(self, sample: TransformSample, static: bool = False) -> None:
        """Store one sample of ``T_parent_child`` (``static`` for ``/tf_static``)."""
        parent, child = _frame(sample.parent), _frame(sample.child)
        key = (parent, child)
        if key not in self._edges:
            self._edges[key] = _Edge(static)
        edge = self._edges[key]
        if static:
            edge.static = True
            edge.samples.clear()
        edge.add(sample)
        self._parent[child] = parent

    @property
    def frames(self) -> list[str]:
        """Every frame seen, sorted."""
        return sorted(set(self._parent) | set(self._parent.values()))

    def _chain(self, frame: str) -> list[str]:
        chain = [frame]
        while chain[-1] in self._parent and len(chain) <= len(self._parent) + 1:
            chain.append(self._parent[chain[-1]])
        return chain

    def _edge_at(self, parent: str, child: str, t: float, target: str, source: str) -> np.ndarray:
        edge = self._edges[(parent, child)]
        stamps, trans, _, _ = edge.build()
        T = np.eye(4)
        if edge.static or len(stamps) == 1:
            if not edge.static and abs(t - stamps[0]) > _EPS_S:
                raise MissingTransformError(
                    f"no transform from {source!r} to {target!r} at t={t:.6f} s: edge "
                    f"{parent!r} -> {child!r} has one sample at {stamps[0]:.6f} s")
            T[:3, :3] = edge._last_R
            T[:3, 3] = trans[-1]
            return T
        if t < stamps[0] - _EPS_S or t > stamps[-1] + _EPS_S:
            raise MissingTransformError(
                f"no transform from {source!r} to {target!r} at t={t:.6f} s: edge "
                f"{parent!r} -> {child!r} is available from {stamps[0]:.6f} to {stamps[-1]:.6f} s")
        tc = float(np.clip(t, stamps[0], stamps[-1]))
        i = int(np.searchsorted(stamps, tc))
        if 0 < i < len(stamps) and stamps[i] - stamps[i - 1] > self.max_gap_s and stamps[i] != tc:
            raise MissingTransformError(
                f"no transform from {source!r} to {target!r} at t={t:.6f} s: edge "
                f"{parent!r} -> {child!r} has a {stamps[i] - stamps[i - 1]:.3f} s gap "
                f"({stamps[i - 1]:.6f} to {stamps[i]:.6f} s) longer than max_gap_s={self.max_gap_s}")
        T[:3, :3] = edge.rotation_at(tc)
        T[:3, 3] = [np.interp(tc, stamps, trans[:, k]) for k in range(3)]
        return T

    def _to_root(self, chain: list[str], t: float, target: str, source: str) -> np.ndarray:
        T = np.eye(4)
        for child, parent in itertools.pairwise(chain):
            T = self._edge_at(parent, child, t, target, source) @ T
        return T

    def lookup(self, target: str, source: str, t: float) -> np.ndarray:
        """``T_target_source`` (4, 4) at time ``t`` seconds.

        Raises
        ------
        MissingTransformError
            Unknown frame, frames not connected, or ``t`` outside the samples.
        """
        target, source = _frame(target), _frame(source)
        known = self.frames
        for name in (target, source):
            if name not in known:
                raise MissingTransformError(
                    f"no transform from {source!r} to {target!r} at t={t:.6f} s: frame {name!r} "
                    f"is unknown; known frames are {format_choices(known)}")
        up_s, up_t = self._chain(source), self._chain(target)
        common = next((f for f in up_s if f in up_t), None)
        if common is None:
            raise MissingTransformError(
                f"no transform from {source!r} to {target!r} at t={t:.6f} s: the frames are not "
                f"connected (roots {up_s[-1]!r} and {up_t[-1]!r})")
        T_common_source = self._to_root(up_s[: up_s.index(common) + 1], t, target, source)
        T_common_target = self._to_root(up_t[: up_t.index(common) + 1], t, target, source)
        return np.linalg.inv(T_common_target) @ T_common_source
