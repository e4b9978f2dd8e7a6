"""Human intent estimation: which rope point does the operator want to grasp?

Algorithm 1 of the paper, per arm:

1. the global candidate is the rope point nearest to the human target in the
   L1 (Manhattan) metric (:meth:`RopeIndex.nearest_l1`, a vectorised brute
   force that returns what ``cKDTree.query(..., p=1)`` returns, faster for one
   query on a few hundred points);
2. hysteresis: while the robot (within ``eps_robot``) or the human input (within
   ``eps_human``) is still near the previous target, the selection is restricted
   to the previous target's ``r_step`` neighbourhood (:meth:`RopeIndex.ball`, the
   rows of ``cKDTree.query_ball_point``), again by L1 distance to the human, the
   first in the tree's order winning a tie; a global reselection happens only once
   both have left;
3. the tangent is the principal axis (PCA) of the target's k nearest points; the
   yaw is its direction on the table plane and the orientation is the Euler
   triple (0, 0, yaw), so the gripper approaches top-down with its x axis along
   the strand and its fingers closing across it.

Because a tangent and its negative are the same strand, yaw is defined modulo
pi; the representative nearest to the previous yaw (or to the human's yaw on
the first selection) is taken, so the gripper never flips by 180 degrees.

Hot path: the r_step ball is cached per (rope state, previous row) and searched
in Python floats, and an unchanged selection returns the same immutable
:class:`Target` object, so downstream memos can compare by identity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from assistdlo.assist.params import IntentParams
from assistdlo.assist.ropeindex import RopeIndex
from assistdlo.assist.rotations import nearest_equivalent_yaw, yaw_quaternion
from assistdlo.assist.safety import checked_pose
from assistdlo.types import Pose

__all__ = ["FixedTarget", "IntentEstimator", "Target"]

_MIN_HORIZONTAL = 1e-9  # a tangent with less horizontal extent than this has no yaw


@dataclass(frozen=True)
class Target:
    """The autonomous target u_a of one arm.

    Attributes
    ----------
    index : int
        Row of the selected point in the coarse cloud.
    position : ndarray, shape (3,)
        x_a, the selected rope point, metres.
    tangent : ndarray, shape (3,)
        Unit local rope direction (sign arbitrary).
    yaw : float
        Top-down grasp yaw in [-pi, pi), radians.
    quaternion : ndarray, shape (4,)
        q_a = Euler (0, 0, yaw) as ``(x, y, z, w)``.
    locked : bool
        True when the hysteresis restricted the choice to the previous neighbourhood.
    pose : Pose
        ``Pose(position, quaternion)``, the ghost a command shows (built with the target).
    """

    index: int
    position: np.ndarray
    tangent: np.ndarray
    yaw: float
    quaternion: np.ndarray
    locked: bool = False
    pose: Pose = field(init=False, repr=False, compare=False)  # the ghost a command shows

    def __post_init__(self) -> None:
        # ``Pose(position, quaternion)``: a rope point and a yaw quaternion are finite and the
        # quaternion is a unit one, so checked_pose builds it without validating again
        object.__setattr__(self, "pose", checked_pose(self.position.tolist(), self.quaternion.tolist()))


class IntentEstimator:
    """Per-arm target selection with spatio-temporal hysteresis (Algorithm 1).

    Parameters
    ----------
    intent : IntentParams
        The ``[intent]`` section (``r_step_m``, ``eps_robot_m``, ``eps_human_m``, ``pca_k``).
    """

    def __init__(self, intent: IntentParams) -> None:
        self.params = intent
        self._prev_position: np.ndarray | None = None
        self._prev_yaw: float | None = None
        self._quat_memo: tuple[float, np.ndarray] | None = None
        # (index, row, [(member row, x, y, z), ...], in the tree's order?)
        self._ball: tuple[RopeIndex, int, list[tuple[int, float, float, float]], bool] | None = None
        self._prev_row: tuple[RopeIndex, int] | None = None  # where the previous target came from
        self._target_memo: tuple[RopeIndex, Target, list[float]] | None = None  # reused while unchanged
        self._prev_floats: list[float] = []  # _prev_position as floats

    def reset(self) -> None:
        """Forget the previous target (next selection is global)."""
        self._prev_position = None
        self._prev_yaw = None
        self._prev_row = None

    @property
    def previous_position(self) -> np.ndarray | None:
        """Position of the last selected target, or None."""
        return self._prev_position

    def _quaternion(self, yaw: float) -> np.ndarray:
        memo = self._quat_memo
        if memo is not None and memo[0] == yaw:
            return memo[1]
        q = yaw_quaternion(yaw)
        q.setflags(write=False)
        self._quat_memo = (yaw, q)
        return q

    @property
    def needs_yaw_reference(self) -> bool:
        """True when the next :meth:`select` would use its ``yaw_reference`` (no previous yaw)."""
        return self._prev_yaw is None

    def _neighbourhood(self, index: RopeIndex, centre: np.ndarray, tree_order: bool = False,
                       ) -> tuple[list[tuple[int, float, float, float]], bool]:
        """``(row, x, y, z)`` of the points within r_step of ``centre``, and whether in the tree's order.

        :meth:`RopeIndex.ball`'s rows (ascending, or the tree's order near the
        sphere), or with ``tree_order`` those of ``cKDTree.query_ball_point``
        in its order, which decides a tie of the L1 search. Cached while the
        index and the previous target's row are unchanged; a few dozen rows at
        most, so the L1 search over them runs in Python floats.
        """
        ball = self._ball
        row = self._prev_row
        same = row is not None and row[0] is index
        if same and ball is not None and ball[0] is index and ball[1] == row[1] and (ball[3] or not tree_order):
            return ball[2], ball[3]
        if tree_order:
            members, in_tree_order = index.tree.query_ball_point(centre, self.params.r_step_m), True
        else:
            # ascending rows (or the tree's near the sphere: a tie is then searched again, to the same row)
            members, in_tree_order = index.ball(centre, self.params.r_step_m), False
        rows = index.points[np.asarray(members, dtype=np.intp)].tolist() if len(members) else []
        ball_rows = [(int(m), r[0], r[1], r[2]) for m, r in zip(members, rows, strict=True)]
        if same:
            self._ball = (index, row[1], ball_rows, in_tree_order)
        return ball_rows, in_tree_order

    def _nearest_in_ball(self, index: RopeIndex, centre: np.ndarray, hx: float, hy: float, hz: float) -> int:
        """Row of the r_step ball's point nearest to the human in L1 (-1 for an empty ball).

        The first minimum in the tree's order wins, as ``argmin`` over
        ``query_ball_point``'s rows: a tie found in another order is searched
        again in the tree's.
        """
        rows, in_tree_order = self._neighbourhood(index, centre)
        while True:
            best, i, tied = math.inf, -1, False
            for m, px, py, pz in rows:
                l1 = abs(px - hx) + abs(py - hy) + abs(pz - hz)
                if l1 < best:  # strict: the first minimum wins, as argmin
                    best, i, tied = l1, m, False
                elif l1 == best:
                    tied = True
            if not tied or in_tree_order:
                return i
            rows, in_tree_order = self._neighbourhood(index, centre, tree_order=True)

    def select(
        self,
        points: np.ndarray,
        x_human: np.ndarray,
        x_robot: np.ndarray,
        *,
        index: RopeIndex | None = None,
        yaw_reference: float | None = None,
    ) -> Target | None:
        """Select the target for this step.

        Parameters
        ----------
        points : ndarray, shape (N, 3)
            Coarse rope points, metres. Ignored when ``index`` is given.
        x_human, x_robot : ndarray, shape (3,)
            Human target position and robot end-effector position, metres.
        index : RopeIndex, optional
            Pre-built trees over the same points (shared between arms and steps).
        yaw_reference : float, optional
            Yaw to stay close to when there is no previous target (e.g. the
            human's current yaw), radians.

        Returns
        -------
        Target or None
            None when there are no points (the previous target is forgotten).
        """
        if index is None:
            if len(points) == 0:
                self.reset()
                return None
            index = RopeIndex(points)
        pts = index.points
        p = self.params
        prev = self._prev_position
        x_h = x_human.tolist() if isinstance(x_human, np.ndarray) else [float(v) for v in x_human]
        hx, hy, hz = x_h
        locked = False
        i = -1
        if prev is not None:
            prev_f = self._prev_floats
            robot_near = math.dist(
                x_robot.tolist() if isinstance(x_robot, np.ndarray) else x_robot, prev_f,
            ) < p.eps_robot_m
            human_near = math.dist(x_h, prev_f) < p.eps_human_m
            if robot_near or human_near:
                i = self._nearest_in_ball(index, prev, hx, hy, hz)
                locked = i >= 0
        if i < 0:
            i = index.nearest_l1(hx, hy, hz)
        tangent = index.tangent(i, p.pca_k)
        reference = self._prev_yaw if self._prev_yaw is not None else yaw_reference
        tx, ty = float(tangent[0]), float(tangent[1])
        if math.hypot(tx, ty) < _MIN_HORIZONTAL:
            yaw = reference if reference is not None else 0.0
        else:
            raw = math.atan2(ty, tx)
            yaw = nearest_equivalent_yaw(raw, raw if reference is None else reference)
        self._prev_row = (index, i)
        self._prev_yaw = yaw
        memo = self._target_memo
        if (memo is not None and memo[0] is index and memo[1].index == i and memo[1].yaw == yaw
                and memo[1].locked == locked):
            self._prev_position = memo[1].position
            self._prev_floats = memo[2]
            return memo[1]  # Target is immutable: the same selection returns the same object
        position = pts[i]
        self._prev_position = position
        self._prev_floats = position.tolist()
        target = Target(i, position, tangent, yaw, self._quaternion(yaw), locked)
        self._target_memo = (index, target, self._prev_floats)
        return target


class FixedTarget(IntentEstimator):
    """An intent that always returns the rope point nearest to a given position.

    The paper's Figures 4 and 5 keep the autonomous target constant during the
    approach; the funnel-versus-magnet experiment does the same with this class.

    Parameters
    ----------
    intent : IntentParams
    position : array_like, shape (3,)
        The intended grasp point, metres.
    """

    def __init__(self, intent: IntentParams, position: np.ndarray) -> None:
        super().__init__(intent)
        self.position = np.asarray(position, dtype=np.float64)

    def select(self, points, x_human, x_robot, *, index=None, yaw_reference=None):  # type: ignore[override]
        if index is None:
            if len(points) == 0:
                return None
            index = RopeIndex(points)
        _, i = index.tree.query(self.position)
        return super().select(
            index.points, index.points[int(i)], index.points[int(i)], index=index,
            yaw_reference=yaw_reference,
        )
