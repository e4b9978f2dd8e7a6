"""``adaptive``: the fifth mode, blending VA towards SA-CBF with an online authority alpha.

Per step and arm (see :mod:`~assistdlo.assist.sacbf` for SA-CBF's steps):

1. the intent target is selected as in SA-CBF (gripper open, rope usable);
2. the arbitrator (:class:`~assistdlo.assist.arbitration.Arbitrator`: operator
   proficiency, perceptual confidence, task phase, hysteresis and rate limit)
   gives alpha in [0, 1];
3. gripper open: SA-CBF with the engagement radius ``alpha * eps_e`` and the
   attraction ``alpha * v_target``. alpha = 0 never engages: the human pose
   passes through with the fine cloud displayed, as in VA; alpha = 1 is
   SA-CBF. Whenever the command engages, it is SA-CBF's QP with its hard
   barrier constraint, whatever alpha is: alpha changes what the operator is
   pulled towards, never what the barrier allows;
4. gripper closed: SA-CBF's post-grasp handover when alpha > 0 at the closure
   (the arbitrator freezes alpha while the gripper is closed), else pass-through
   as in VA.

Every command carries ``alpha`` and its reason (``alpha_reason``, an index into
:data:`~assistdlo.assist.arbitration.REASONS`) in its diagnostics, with
``alpha_target``, ``proficiency``, ``confidence`` and ``phase`` (an index into
:data:`~assistdlo.assist.arbitration.PHASES`); SA-CBF's orientation weight is
``alpha_orientation`` here. A held command (stale human input) repeats the last
alpha. Deterministic: alpha depends only on the inputs, so a replay reproduces
it; a live switch into ``adaptive`` starts its estimates afresh.
"""

from __future__ import annotations

import dataclasses

from assistdlo.assist.arbitration import Arbitrator, ScheduledAuthority
from assistdlo.assist.intent import IntentEstimator
from assistdlo.assist.params import AssistConfig
from assistdlo.assist.qp import QPSolver
from assistdlo.assist.ropeindex import IndexCache
from assistdlo.assist.sacbf import ControlBarrierAssist
from assistdlo.types import ArmCommand

__all__ = ["AdaptiveAssist"]


class AdaptiveAssist(ControlBarrierAssist):
    """The ``adaptive`` mode for one arm.

    Parameters
    ----------
    arm, params, intent, cache, solver, funnels
        See :class:`~assistdlo.assist.sacbf.ControlBarrierAssist`.
    authority : Arbitrator or ScheduledAuthority, optional
        Where alpha comes from (default: an :class:`Arbitrator` on ``params``).
    """

    name = "adaptive"

    def __init__(
        self, arm: str, params: AssistConfig, *, intent: IntentEstimator | None = None,
        cache: IndexCache | None = None, solver: str | QPSolver | None = None,
        funnels: str | None = None, authority: Arbitrator | ScheduledAuthority | None = None,
    ) -> None:
        super().__init__(arm, params, intent=intent, cache=cache, solver=solver, funnels=funnels)
        self.authority = authority if authority is not None else Arbitrator.from_params(params)
        self._last_diag: dict[str, float] | None = None

    def reset(self) -> None:
        super().reset()
        self.authority.reset()
        self._last_diag = None

    def _compute(self, rope, inp, t):
        x_h, v_h, x_r, q_prev = self._prepare(inp)
        target = None if inp.gripper_closed else self._assist_target(rope, inp, t)
        auth = self.authority.update(rope, inp, t, target)
        alpha = auth.alpha
        if inp.gripper_closed:
            if self._grasp is not None or alpha > 0.0:
                out = self._grasp_step(inp, t, x_h, x_r, q_prev)
            else:
                out = self._pass(inp)
        else:
            self._grasp = None
            if target is None:
                out = self._pass(inp, {"assist_unavailable"})
            else:  # alpha = 0 never engages (d >= 0 = alpha eps_e): VA with the target shown
                out = self._approach_step(rope, inp, target, x_h, v_h, x_r, q_prev, alpha)
        diag = out.diagnostics
        if "alpha" in diag:
            diag = dict(diag)
            diag["alpha_orientation"] = diag.pop("alpha")
        diag.update(auth.diagnostics)
        out.diagnostics = diag
        self._last_diag = auth.diagnostics
        return out

    def step(self, rope, inp, t) -> ArmCommand:
        cmd = super().step(rope, inp, t)
        if "alpha" not in cmd.diagnostics and self._last_diag is not None:
            # a held command (stale human input) skipped the arbitration: it keeps the last alpha
            cmd = dataclasses.replace(cmd, diagnostics=dict(self._last_diag))
        return cmd
