"""SA-CBF: shared autonomy with a height-field control barrier function (the paper's method).

Per step and arm, with x_r the previous commanded position (the robot's
measured position on the first step, or always with ``sa_cbf.x_r_source = 'robot'``):

1. target u_a = (x_a, q_a) from intent; ``d = |x_h - x_a|``;
2. outside the engagement zone (``d >= eps_e``) the human pose passes through;
3. inside, ``v_target = (x_a - x_r) / dt``; breakaway when ``v_h . v_target < 0``
   and ``|v_h| > 5 mm/s`` gives ``v_des = 2 v_h + v_target``, else
   ``v_des = v_h + v_target``;
4. ``v*`` solves the CBF QP (:mod:`assistdlo.assist.qp`) with the height-field
   barrier (:mod:`assistdlo.assist.barrier`) at x_r; ``x_cbf = x_r + v* dt``.
   The barrier has funnels under the seen points and under the rope memory's
   remembered (out-of-view) points; the target is always a seen point;
5. ``q_cbf = SLERP(q_prev, q_a; w max(0, 1 - d / eps_e))``;
6. when the gripper closes, the pose at that moment (x_grasp, q_grasp) is
   blended back to the human pose with eta ramping 0 -> 1 over
   ``sa_cbf.handover_s``; then the human pose is tracked until the gripper opens.

The human velocity v_h is the finite difference of consecutive human positions
over their stamps (kept per arm); a repeated stamp keeps the last estimate and
a gap longer than ``control.human_input_timeout_s`` resets it to zero.
"""

from __future__ import annotations

import math

import numpy as np

from assistdlo.assist.barrier import HeightFieldBarrier
from assistdlo.assist.intent import IntentEstimator
from assistdlo.assist.modes import Mode, ModeOutput
from assistdlo.assist.params import AssistConfig
from assistdlo.assist.qp import QPSolver, build_cbf_qp, make_solver
from assistdlo.assist.ropeindex import IndexCache
from assistdlo.assist.rotations import quat_slerp, rotate_towards

__all__ = ["ControlBarrierAssist"]


class ControlBarrierAssist(Mode):
    """SA-CBF for one arm.

    Parameters
    ----------
    arm, params, intent, cache
        See :class:`~assistdlo.assist.modes.Mode`.
    solver : str or QPSolver, optional
        QP backend (default ``params.sa_cbf.solver``); one instance per arm, so
        OSQP's warm start follows this arm's problem.
    funnels : {'all', 'target'}, optional
        Overrides ``params.sa_cbf.funnels``.
    """

    name = "sa-cbf"
    uses_rope = True
    displays_fine_cloud = True  # in every phase: approach, engaged, post-grasp handover, tracking

    def __init__(
        self, arm: str, params: AssistConfig, *, intent: IntentEstimator | None = None,
        cache: IndexCache | None = None, solver: str | QPSolver | None = None,
        funnels: str | None = None,
    ) -> None:
        super().__init__(arm, params, intent=intent, cache=cache)
        c = params.sa_cbf
        self.c = c
        self.solver = make_solver(solver or c.solver, c) if not isinstance(solver, QPSolver) else solver
        self.funnels = funnels or c.funnels
        self.dt_attract = c.attraction_dt_s if c.attraction_dt_s > 0.0 else self.dt
        # x_cbf = x_r + v* dt from the previous command: rate limited by the QP box itself
        self._from_last = c.x_r_source == "command"
        self._barrier_key: tuple | None = None
        self._barrier: HeightFieldBarrier | None = None
        self._target_floats: tuple | None = None  # (target, position list, quaternion list)
        self._reset_arm()

    def _reset_arm(self) -> None:
        self._prev_h: tuple[float, list[float]] | None = None  # (stamp, position)
        self._v_h = [0.0, 0.0, 0.0]  # m/s
        self._grasp: tuple[float, list[float], list[float]] | None = None  # (t, x, q)

    def reset(self) -> None:
        super().reset()
        self._reset_arm()
        self._barrier_key = None
        self._barrier = None
        self.solver.reset()

    @property
    def last_barrier(self) -> HeightFieldBarrier | None:
        """The barrier used in the last engaged step (for display and tests)."""
        return self._barrier

    def _human_velocity(self, stamp: float, x_h: list[float]) -> list[float]:
        prev = self._prev_h
        if prev is not None:
            gap = stamp - prev[0]
            if gap > self.params.control.human_input_timeout_s or gap < 0.0:
                self._v_h = [0.0, 0.0, 0.0]
            elif gap > 0.0:
                p = prev[1]
                self._v_h = [(x_h[0] - p[0]) / gap, (x_h[1] - p[1]) / gap, (x_h[2] - p[2]) / gap]
        self._prev_h = (stamp, x_h)
        return self._v_h

    def _barrier_for(self, rope, target) -> HeightFieldBarrier:
        index = self.cache.get(rope)
        row = -1 if self.funnels == "all" else target.index
        key = self._barrier_key
        # compare the index by identity (an id() could be reused after garbage collection)
        if key is None or key[0] is not index or key[1] != row or self._barrier is None:
            remembered = rope.remembered
            if len(remembered):
                # rope memory: out-of-view points keep their funnels (barrier only; intent never
                # targets them, and the seen points' timeout still decides the fallback to PT)
                self._barrier = HeightFieldBarrier.from_params(
                    np.concatenate([rope.coarse, remembered]), self.params, funnels=self.funnels,
                    target=target.position,
                )
            else:
                self._barrier = HeightFieldBarrier.from_params(
                    None, self.params, funnels=self.funnels, target=target.position, index=index,
                )
            self._barrier_key = (index, row)
        return self._barrier

    def _compute(self, rope, inp, t):
        x_h, v_h, x_r, q_prev = self._prepare(inp)
        if inp.gripper_closed:  # post-grasp handover, then free tracking
            return self._grasp_step(inp, t, x_h, x_r, q_prev)
        self._grasp = None
        target = self._assist_target(rope, inp, t)
        if target is None:
            return self._pass(inp, {"assist_unavailable"})
        return self._approach_step(rope, inp, target, x_h, v_h, x_r, q_prev, 1.0)

    def _prepare(self, inp) -> tuple[list[float], list[float], list[float], list[float]]:
        """This step's human position and velocity, x_r and the previous orientation (lists of floats)."""
        # scalar arithmetic on lists of floats: numpy calls on 3-vectors cost more than the maths
        x_h = inp.human.position.tolist()
        v_h = self._human_velocity(inp.stamp, x_h)
        last = self._last
        if last is not None and self.c.x_r_source == "command":
            x_r = last.position.tolist()
        else:
            x_r = inp.robot.position.tolist()
        q_prev = last.quaternion.tolist() if last is not None else inp.human.quaternion.tolist()
        return x_h, v_h, x_r, q_prev

    def _grasp_step(self, inp, t, x_h, x_r, q_prev) -> ModeOutput:
        """Gripper closed: the pose at closure blended back to the human's over ``handover_s``."""
        if self._grasp is None:
            self._grasp = (t, x_r, q_prev)
        t0, x_g, q_g = self._grasp
        eta = 1.0 if self.c.handover_s <= 0.0 else min(1.0, max(0.0, (t - t0) / self.c.handover_s))
        x = [(1.0 - eta) * x_g[k] + eta * x_h[k] for k in range(3)]
        q = quat_slerp(q_g, inp.human.quaternion.tolist(), eta)
        flags = {"handover"} if eta < 1.0 else set()
        return ModeOutput(x, q, "grasp", engaged=eta < 1.0, flags=flags, diagnostics={"eta": eta})

    def _approach_step(self, rope, inp, target, x_h, v_h, x_r, q_prev, authority: float) -> ModeOutput:
        """Gripper open with a target: pass-through outside the engagement zone, else the CBF QP.

        ``authority`` in [0, 1] scales the engagement radius and the attraction
        ``v_target`` (1 for SA-CBF; the ``adaptive`` mode's alpha). The QP and its
        barrier constraint are the same whatever it is.
        """
        memo = self._target_floats
        if memo is None or memo[0] is not target:
            memo = self._target_floats = (target, target.position.tolist(), target.quaternion.tolist())
        x_a = memo[1]
        d = math.dist(x_h, x_a)
        eps_e = self.c.engagement_radius_m * authority
        if d >= eps_e:
            out = self._pass(inp)
            out.target = target
            out.diagnostics = {"d": d}
            return out

        dta = self.dt_attract
        v_target = [(x_a[0] - x_r[0]) / dta * authority, (x_a[1] - x_r[1]) / dta * authority,
                    (x_a[2] - x_r[2]) / dta * authority]
        speed_h = math.sqrt(v_h[0] * v_h[0] + v_h[1] * v_h[1] + v_h[2] * v_h[2])
        breakaway = (
            v_h[0] * v_target[0] + v_h[1] * v_target[1] + v_h[2] * v_target[2] < 0.0
            and speed_h > self.c.breakaway_speed_m_per_s
        )
        if breakaway:
            g = self.c.breakaway_gain
            v_des = (g * v_h[0] + v_target[0], g * v_h[1] + v_target[1], g * v_h[2] + v_target[2])
        else:
            v_des = (v_h[0] + v_target[0], v_h[1] + v_target[1], v_h[2] + v_target[2])

        barrier = self._barrier_for(rope, target)
        h, grad_h = barrier.evaluate(x_r)
        sol = self.solver.solve(build_cbf_qp(
            grad_h, h, v_des, gamma=self.c.gamma, beta=self.c.beta, v_max=self.c.v_max_m_per_s,
        ))
        v, mu, clamped = sol.v, sol.multiplier, sol.clamped
        dt = self.dt
        x = [x_r[0] + v[0] * dt, x_r[1] + v[1] * dt, x_r[2] + v[2] * dt]

        alpha = max(0.0, 1.0 - d / eps_e) * self.c.orientation_weight
        # the paper's SLERP towards the grasp orientation, turning at most max_angular_speed * dt
        # per step (10 % of a 90 degree gap would be 16 rad/s)
        q, turned = rotate_towards(q_prev, quat_slerp(q_prev, memo[2], alpha), self.turn_max)
        flags = {"qp_clamped"} if clamped else set()
        if turned:
            flags.add("turn_limited")
        return ModeOutput(
            x, q, "cbf", target=target, engaged=True, flags=flags, from_last=self._from_last,
            diagnostics={
                "d": d, "h": h, "alpha": alpha, "mu": mu,
                "qp_active": 1.0 if mu > 0.0 else 0.0,
                "breakaway": 1.0 if breakaway else 0.0,
            },
        )
