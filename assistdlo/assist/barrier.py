"""Control barrier functions for the SA-CBF mode.

A :class:`Barrier` maps an end-effector position ``x`` (3,) to a scalar ``h``;
the safe set is ``h >= 0``. :meth:`Barrier.compute_jacobian` gives ``dh/dx`` (3,).

:class:`HeightFieldBarrier` is the paper's virtual surface over the table::

    z_b(x, y) = z0 - zeta * exp(-min_i ||(x, y) - (p_ix, p_iy)||^2 / (2 sigma^2))
    h(x)      = z - z_b(x, y) - eps

with ``z0 = table_height + z0_above_table``. Away from the rope ``z_b = z0``, so
the gripper is held at least ``eps`` above z0; over a rope point it may descend
to ``z0 - zeta + eps``.

The gradient is taken through the nearest point ``p*``:
``dh/dx = -zeta E (x - p*_x) / sigma^2``, ``dh/dy = -zeta E (y - p*_y) / sigma^2``,
``dh/dz = 1`` with ``E = exp(-d*^2 / (2 sigma^2))``. This is exact inside each
point's Voronoi cell (in the table plane); ``h`` is continuous but not
differentiable on the cell boundaries, where the nearest point switches and the
gradient jumps. Between two close points the jump is small (both funnels are
nearly equally deep there); it is one reason the discrete-time invariance holds
only up to a tolerance (see tests/test_assist_properties.py).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from assistdlo.assist.params import AssistConfig, SACBFParams
from assistdlo.assist.ropeindex import RopeIndex
from assistdlo.errors import InputError, format_choices

__all__ = ["FUNNELS", "Barrier", "HeightFieldBarrier"]

FUNNELS = ("all", "target")


class Barrier(ABC):
    """A scalar safety function of the end-effector position; safe where ``h >= 0``."""

    @abstractmethod
    def compute_barrier(self, x: np.ndarray) -> float:
        """Barrier value ``h(x)`` in metres for ``x`` of shape (3,)."""

    @abstractmethod
    def compute_jacobian(self, x: np.ndarray) -> np.ndarray:
        """Gradient ``dh/dx``, shape (3,), dimensionless."""

    def evaluate(self, x: np.ndarray) -> tuple[float, tuple[float, float, float]]:
        """``(h(x), dh/dx)`` in one call, the gradient as 3 floats (subclasses share the work)."""
        g = self.compute_jacobian(x)
        return self.compute_barrier(x), (float(g[0]), float(g[1]), float(g[2]))


class HeightFieldBarrier(Barrier):
    """The paper's height field with a Gaussian funnel under rope points.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
        Coarse rope points, metres (only x, y are used). Ignored when ``index`` is given.
    sa_cbf : SACBFParams
        The ``[sa_cbf]`` section (``zeta_m``, ``sigma_m``, ``epsilon_m``,
        ``z0_above_table_m``, ``funnels``).
    table_height_m : float
        ``workspace.table_height_m``.
    r_step_m : float
        ``intent.r_step_m``: the radius of the target's funnels.
    funnels : {'all', 'target'}, optional
        Overrides ``sa_cbf.funnels``. ``'target'`` keeps only the points
        within ``r_step_m`` (3-D) of ``target``.
    target : ndarray, shape (3,), optional
        The selected target; required for ``funnels='target'``.
    index : RopeIndex, optional
        Shared trees over the points (avoids rebuilding per step).
    """

    def __init__(
        self,
        points: np.ndarray | None,
        sa_cbf: SACBFParams,
        *,
        table_height_m: float,
        r_step_m: float,
        funnels: str | None = None,
        target: np.ndarray | None = None,
        index: RopeIndex | None = None,
    ) -> None:
        c = sa_cbf
        self.zeta = c.zeta_m
        self.sigma = c.sigma_m
        self.eps = c.epsilon_m
        self.z0 = table_height_m + c.z0_above_table_m
        self._inv_2s2 = 1.0 / (2.0 * self.sigma * self.sigma)
        self._inv_s2 = 1.0 / (self.sigma * self.sigma)
        self.funnels = c.funnels if funnels is None else funnels
        if self.funnels not in FUNNELS:
            raise InputError(
                f"funnels must be {format_choices(FUNNELS)}, got {self.funnels!r}"
            )
        if index is None and points is not None and len(points) > 0:
            index = RopeIndex(points)
        self._index: RopeIndex | None = None  # all funnels: nearest point by the index
        self._xy = np.zeros((0, 2))
        if index is not None:
            if self.funnels == "all":
                self._index = index
                self._xy = index.xy
            else:
                if target is None:
                    raise InputError("funnels='target' needs the target position, got target=None")
                keep = index.tree.query_ball_point(np.asarray(target, dtype=np.float64), r_step_m)
                # a handful of points: brute force beats building a tree each step
                self._xy = index.xy[np.sort(np.asarray(keep, dtype=np.intp))]
        self._fx = np.ascontiguousarray(self._xy[:, 0])  # (M,) funnel x, for the brute force
        self._fy = np.ascontiguousarray(self._xy[:, 1])  # (M,)

    @classmethod
    def from_params(cls, points: np.ndarray | None, params: AssistConfig, **kw) -> HeightFieldBarrier:
        """The barrier of ``params.sa_cbf`` over ``points`` (``kw``: ``funnels``, ``target``, ``index``)."""
        return cls(points, params.sa_cbf, table_height_m=params.workspace.table_height_m,
                   r_step_m=params.intent.r_step_m, **kw)

    @property
    def funnel_points_xy(self) -> np.ndarray:
        """The (M, 2) table-plane points that carry a funnel."""
        return self._xy

    def _nearest(self, x: float, y: float) -> tuple[float, float, float]:
        """(dx, dy, d^2) from the nearest funnel point to ``(x, y)`` in the table plane."""
        if self._index is not None:
            i = self._index.nearest_xy(x, y)
        elif len(self._fx):
            ddx = self._fx - x
            ddy = self._fy - y
            ddx *= ddx
            ddy *= ddy
            ddx += ddy
            i = int(ddx.argmin())
        else:
            return 0.0, 0.0, math.inf
        dx = x - float(self._fx[i])
        dy = y - float(self._fy[i])
        return dx, dy, dx * dx + dy * dy

    def surface(self, xy: np.ndarray) -> np.ndarray:
        """Barrier height ``z_b`` at table-plane points.

        Parameters
        ----------
        xy : ndarray, shape (M, 2)

        Returns
        -------
        ndarray, shape (M,)
            Metres.
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if self._index is not None:
            d, _ = self._index.tree_xy.query(xy)
        elif len(self._xy):
            d = np.sqrt(((xy[:, None, :] - self._xy[None]) ** 2).sum(axis=2).min(axis=1))
        else:
            return np.full(len(xy), self.z0)
        return self.z0 - self.zeta * np.exp(-(d**2) * self._inv_2s2)

    def evaluate(self, x) -> tuple[float, tuple[float, float, float]]:
        """``(h(x), dh/dx)`` at ``x`` (ndarray of shape (3,) or a sequence of 3 floats, metres).

        ``dh/dx = (dh/dx, dh/dy, 1)`` as a tuple of floats: the control step
        uses it as is, on Python floats (numpy calls on 3-vectors cost more than
        the maths); :meth:`compute_jacobian` gives it as an array.
        """
        px, py, pz = x
        dx, dy, d2 = self._nearest(px, py)
        if d2 == math.inf:
            return pz - self.z0 - self.eps, (0.0, 0.0, 1.0)
        e = self.zeta * math.exp(-d2 * self._inv_2s2)
        h = pz - (self.z0 - e) - self.eps
        g = -e * self._inv_s2
        return h, (g * dx, g * dy, 1.0)

    def compute_barrier(self, x: np.ndarray) -> float:
        return self.evaluate(x)[0]

    def compute_jacobian(self, x: np.ndarray) -> np.ndarray:
        return np.array(self.evaluate(x)[1])
