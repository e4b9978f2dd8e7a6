"""Safety rules shared by every mode: workspace clamp and rope availability."""

from __future__ import annotations

import numpy as np

from assistdlo.params import Params
from assistdlo.types import RopeState

__all__ = ["WorkspaceBox", "rope_usable"]


class WorkspaceBox:
    """The box every commanded position is clamped into (never below the table).

    Bounds: ``x_min..x_max``, ``y_min..y_max`` and
    ``table_height + min_height_above_table .. table_height + z_max`` (metres).
    """

    def __init__(self, params: Params) -> None:
        w = params.workspace
        self.lo = np.array([w.x_min_m, w.y_min_m, w.table_height_m + w.min_height_above_table_m])
        self.hi = np.array([w.x_max_m, w.y_max_m, w.table_height_m + w.z_max_m])
        self._lo = tuple(float(v) for v in self.lo)
        self._hi = tuple(float(v) for v in self.hi)

    def clamp(self, x: np.ndarray) -> tuple[np.ndarray, bool]:
        """Clamp a position (3,) into the box; also replaces non-finite values.

        Returns
        -------
        x : ndarray, shape (3,)
        changed : bool
            True when any coordinate was moved (or was NaN/inf: then it is set to
            the box centre on that axis).
        """
        out = [0.0, 0.0, 0.0]
        changed = False
        for k in range(3):
            v = float(x[k])
            lo, hi = self._lo[k], self._hi[k]
            if not (v == v) or v in (float("inf"), float("-inf")):
                v = 0.5 * (lo + hi)
                changed = True
            elif v < lo:
                v, changed = lo, True
            elif v > hi:
                v, changed = hi, True
            out[k] = v
        return np.array(out), changed


def rope_usable(rope: RopeState | None, t: float, params: Params) -> bool:
    """True when ``rope`` has points and is not older than ``control.rope_timeout_s`` at ``t``."""
    return (
        rope is not None
        and not rope.is_empty
        and len(rope.coarse) > 0
        and not rope.is_stale(t, params.control.rope_timeout_s)
    )
