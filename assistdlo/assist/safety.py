"""Safety rules shared by every mode: workspace clamp, rope availability, command poses."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from assistdlo.assist.params import Workspace
from assistdlo.types import Pose, RopeState

__all__ = ["WorkspaceBox", "checked_pose", "rope_usable"]

# checked_pose fills a Pose directly only while Pose has exactly these fields
_POSE_FIELDS_OK = [f.name for f in dataclasses.fields(Pose)] == ["position", "quaternion"]


def checked_pose(x: list[float], q: list[float]) -> Pose:
    """The :class:`Pose` ``Pose(x, q)`` for values the caller has already checked.

    The control step checks its command once (finite, clamped into the
    workspace box, quaternion norm well above zero); this builds the same
    object as the validating constructor (read-only float64 copies, the
    quaternion divided by its norm unless that is exactly 1) without
    validating a second time.

    Parameters
    ----------
    x : list of 3 floats
        Finite position, metres.
    q : list of 4 floats
        Finite quaternion ``(x, y, z, w)`` with a norm > 1e-9.
    """
    if not _POSE_FIELDS_OK:  # Pose changed shape: use its own constructor
        return Pose(np.array(x), np.array(q))
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    p_arr = np.array(x, dtype=np.float64)
    q_arr = np.array(q, dtype=np.float64)
    if n != 1.0:
        q_arr /= n
    p_arr.setflags(write=False)
    q_arr.setflags(write=False)
    pose = object.__new__(Pose)
    object.__setattr__(pose, "position", p_arr)
    object.__setattr__(pose, "quaternion", q_arr)
    return pose


class WorkspaceBox:
    """The box every commanded position is clamped into (never below the table).

    Bounds: ``x_min..x_max``, ``y_min..y_max`` and
    ``table_height + min_height_above_table .. table_height + z_max`` (metres).

    Parameters
    ----------
    workspace : Workspace
        The ``[workspace]`` section.
    """

    def __init__(self, workspace: Workspace) -> None:
        w = workspace
        self.lo = np.array([w.x_min_m, w.y_min_m, w.table_height_m + w.min_height_above_table_m])
        self.hi = np.array([w.x_max_m, w.y_max_m, w.table_height_m + w.z_max_m])
        self._lo = tuple(float(v) for v in self.lo)
        self._hi = tuple(float(v) for v in self.hi)

    def clamp(self, x) -> tuple[list[float], bool]:
        """Clamp a position into the box; also replaces non-finite values.

        Parameters
        ----------
        x : ndarray, shape (3,), or a sequence of 3 floats
            Metres (not modified).

        Returns
        -------
        x : list of 3 floats
            Metres.
        changed : bool
            True when any coordinate was moved (or was NaN/inf: then it is set to
            the box centre on that axis).
        """
        xs = x.tolist() if isinstance(x, np.ndarray) else x
        out = [0.0, 0.0, 0.0]
        changed = False
        for k in range(3):
            v = xs[k]
            lo, hi = self._lo[k], self._hi[k]
            if not (v == v) or v in (math.inf, -math.inf):
                v = 0.5 * (lo + hi)
                changed = True
            elif v < lo:
                v, changed = lo, True
            elif v > hi:
                v, changed = hi, True
            out[k] = v
        return out, changed


def rope_usable(rope: RopeState | None, t: float, timeout_s: float) -> bool:
    """True when ``rope`` has points and is not older than ``timeout_s`` (``control.rope_timeout_s``) at ``t``."""
    return (
        rope is not None
        and not rope.is_empty
        and len(rope.coarse) > 0
        and not rope.is_stale(t, timeout_s)
    )
