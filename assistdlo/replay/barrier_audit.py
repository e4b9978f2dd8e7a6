"""Barrier accounting: every command checked against the SA-CBF barrier, every violation counted.

``min_barrier_h_m`` of a replay summary was ``h`` at the *previous* command of
engaged SA-CBF steps only, so a command that the QP clamped, a fallback to the
operator after the rope estimate collapsed, or a handover could go below the
barrier uncounted (issue 16). Here, for **every** command of every mode:

* ``h_step``: ``h`` at the *new* commanded position against that step's
  barrier -- the QP's own barrier on engaged SA-CBF steps
  (``ControlBarrierAssist.last_barrier``), else the paper's 'all-funnel'
  barrier of the step's rope estimate; undefined when the step had no usable
  rope (missing, empty, stale);
* ``h_last``: ``h`` at the new position against the *last valid* barrier (this
  step's, or the latest step's that had one), so fallback steps are measured too.

Each command gets one cause (:func:`cause_of`, first match):
``qp_clamped`` (the QP was infeasible), ``rope_lost`` (``assist_unavailable``
or no usable rope, also while that fallback catches up), ``handover`` (a
catch-up limited the command: post-grasp, zone entry, a mode switch),
``input_stale`` (a held command), ``workspace_clamped``, ``not_engaged``
(pass-through outside the engagement zone, PT and VA) and ``engaged`` (the QP's
own unflagged commands: these must never be below ``-tolerance``, the
invariance that tests/test_reliability_barrier.py checks on random rope
collapses). :func:`summarise` reports the minimum, the number of commands below
``-tolerance`` and the time spent there, overall and per cause.

The tolerance (:func:`invariance_tolerance`) is the discrete-time invariance
bound of tests/test_assist_properties.py: with ``gamma dt <= 1`` a feasible QP
step ends at ``h >= -(beta H^3 dt + zeta/(2 sigma^2) 2 (v_max dt)^2)``, 2.0e-4 m
with the paper's values.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from assistdlo.assist.barrier import Barrier, HeightFieldBarrier
from assistdlo.assist.modes import Mode
from assistdlo.assist.params import AssistConfig, SACBFParams
from assistdlo.assist.safety import rope_usable
from assistdlo.replay.params import ReplayParams
from assistdlo.types import ArmCommand, RopeState

__all__ = ["CAUSES", "AuditConfig", "BarrierAudit", "CommandCheck", "cause_of", "invariance_tolerance",
           "summarise"]

#: causes in the order they are tested
CAUSES = ("qp_clamped", "rope_lost", "handover", "input_stale", "workspace_clamped", "not_engaged",
          "engaged")


class AuditConfig(AssistConfig, Protocol):
    """The sections :meth:`BarrierAudit.from_params` reads (the aggregate ``Params`` is one)."""

    @property
    def replay(self) -> ReplayParams: ...


def invariance_tolerance(sa_cbf: SACBFParams, control_rate_hz: float) -> float:
    """The one-step invariance bound of SA-CBF's QP (metres), from the parameters.

    ``beta H^3 dt + (zeta / (2 sigma^2)) 2 (v_max dt)^2`` with ``H = v_max dt (1 + 2 g_max)``,
    ``g_max = (zeta / sigma) exp(-1/2)`` and ``dt = 1 / control_rate_hz``
    (tests/test_assist_properties.py derives it).
    """
    c = sa_cbf
    dt = 1.0 / control_rate_hz
    step = c.v_max_m_per_s * dt
    g_max = c.zeta_m / c.sigma_m * math.exp(-0.5)
    h_drop = step * (1.0 + 2.0 * g_max)
    return c.beta * h_drop**3 * dt + c.zeta_m / (2.0 * c.sigma_m**2) * 2.0 * step**2


def cause_of(flags: Iterable[str], engaged: bool, has_barrier: bool) -> str:
    """The one cause (see :data:`CAUSES`) a command is booked under."""
    flags = set(flags)
    if "qp_clamped" in flags:
        return "qp_clamped"
    if "assist_unavailable" in flags or not has_barrier:
        return "rope_lost"  # also while the fallback catches up (flag handover as well)
    if "handover" in flags:
        return "handover"
    if "input_stale" in flags:
        return "input_stale"
    if "clamped" in flags:
        return "workspace_clamped"
    return "engaged" if engaged else "not_engaged"


@dataclass(frozen=True)
class CommandCheck:
    """One command's barrier values (metres; None where that barrier is undefined)."""

    t: float
    arm: str
    mode: str
    cause: str
    h_step_m: float | None
    h_last_m: float | None


class BarrierAudit:
    """Collect :class:`CommandCheck` rows while a replay (or a session) runs.

    Parameters
    ----------
    sa_cbf : SACBFParams
        The barrier's parameters.
    table_height_m, r_step_m : float
        The barrier's table height and funnel step (``workspace``, ``intent``).
    rope_timeout_s : float
        A rope estimate older than this has no barrier (``control.rope_timeout_s``).
    control_rate_hz : float
        For the invariance tolerance (``control.control_rate_hz``).
    engaged_gap_max_s : float
        The longest interval one command counts for (``replay.engaged_gap_max_s``).
    """

    def __init__(self, sa_cbf: SACBFParams, *, table_height_m: float, r_step_m: float,
                 rope_timeout_s: float, control_rate_hz: float, engaged_gap_max_s: float) -> None:
        self.sa_cbf = sa_cbf
        self.table_height_m, self.r_step_m = float(table_height_m), float(r_step_m)
        self.rope_timeout_s, self.control_rate_hz = float(rope_timeout_s), float(control_rate_hz)
        self.engaged_gap_max_s = float(engaged_gap_max_s)
        self.checks: list[CommandCheck] = []
        self._last_valid: dict[str, Barrier] = {}
        self._rope_key: tuple[Any, Any] | None = None
        self._rope_barrier: Barrier | None = None

    def _barrier_of_rope(self, rope: RopeState) -> Barrier:
        """The all-funnel barrier of ``rope`` (seen plus remembered points), cached per estimate."""
        key = (rope.coarse, rope.remembered)
        if self._rope_key is None or self._rope_key[0] is not key[0] or self._rope_key[1] is not key[1]:
            pts = rope.coarse if not len(rope.remembered) else np.concatenate([rope.coarse, rope.remembered])
            self._rope_barrier = HeightFieldBarrier(pts, self.sa_cbf, table_height_m=self.table_height_m,
                                                    r_step_m=self.r_step_m, funnels="all")
            self._rope_key = key
        return self._rope_barrier

    @classmethod
    def from_params(cls, params: AuditConfig) -> BarrierAudit:
        """The audit of ``sa_cbf``, ``workspace``, ``intent``, ``control`` and ``replay``."""
        return cls(params.sa_cbf, table_height_m=params.workspace.table_height_m,
                   r_step_m=params.intent.r_step_m, rope_timeout_s=params.control.rope_timeout_s,
                   control_rate_hz=params.control.control_rate_hz,
                   engaged_gap_max_s=params.replay.engaged_gap_max_s)

    def add(self, cmd: ArmCommand, rope: RopeState | None, mode: Mode | None = None) -> CommandCheck:
        """Check one command sent at ``cmd.stamp`` with the rope estimate of that step.

        Parameters
        ----------
        cmd : ArmCommand
        rope : RopeState or None
            What control saw at this step (``AssistLoop.rope_state(t)``).
        mode : Mode, optional
            The arm's mode object; an engaged SA-CBF step is checked against its
            own ``last_barrier`` (the QP's barrier), other steps against the rope's.
        """
        t = float(cmd.stamp)
        own = None if mode is None else mode.last_barrier
        # the QP ran at this step (its diagnostics carry the multiplier): its own barrier
        if own is not None and "mu" in cmd.diagnostics:
            barrier: Barrier | None = own
        elif rope_usable(rope, t, self.rope_timeout_s):
            barrier = self._barrier_of_rope(rope)
        else:
            barrier = None
        if barrier is not None:
            self._last_valid[cmd.arm] = barrier
        last = self._last_valid.get(cmd.arm)
        x = cmd.pose.position
        h_step = None if barrier is None else _h(barrier, x)
        h_last = h_step if last is barrier else None if last is None else _h(last, x)
        check = CommandCheck(
            t, cmd.arm, "" if mode is None else str(mode.name), cause_of(cmd.flags, cmd.engaged, barrier is not None),
            h_step, h_last)
        self.checks.append(check)
        return check

    def report(self, tolerance_m: float | None = None) -> dict[str, Any]:
        """:func:`summarise` of the checks so far (tolerance: :func:`invariance_tolerance`)."""
        tol = invariance_tolerance(self.sa_cbf, self.control_rate_hz) if tolerance_m is None else tolerance_m
        return summarise(self.checks, tol, self.engaged_gap_max_s)


def _h(barrier: Barrier, x: np.ndarray) -> float:
    """``h(x)`` as a float; a height-field barrier evaluates Python floats (the same value, no numpy scalars)."""
    if isinstance(barrier, HeightFieldBarrier):
        return float(barrier.evaluate(x.tolist())[0])
    return float(barrier.compute_barrier(x))


def _durations(checks: list[CommandCheck], max_gap_s: float) -> list[float]:
    """Seconds each command was in force: until that arm's next command, at most ``max_gap_s``."""
    out = [0.0] * len(checks)
    last: dict[str, int] = {}
    for i, c in enumerate(checks):
        j = last.get(c.arm)
        if j is not None:
            out[j] = min(max(c.t - checks[j].t, 0.0), max_gap_s)
        last[c.arm] = i
    for arm, j in last.items():  # each arm's last command: as long as its previous interval
        prev = [out[i] for i, c in enumerate(checks[:j]) if c.arm == arm]
        out[j] = prev[-1] if prev else 0.0
    return out


def _block(rows: list[tuple[float, float]], tol: float) -> dict[str, Any]:
    """min h, count and time below -tol of (h, duration) rows."""
    if not rows:
        return {"commands": 0, "min_h_m": None, "n_below": 0, "time_below_s": 0.0}
    below = [(h, d) for h, d in rows if h < -tol]
    return {"commands": len(rows), "min_h_m": round(min(h for h, _ in rows), 9),
            "n_below": len(below), "time_below_s": round(float(sum(d for _, d in below)), 9)}


def summarise(checks: Iterable[CommandCheck], tolerance_m: float, max_gap_s: float) -> dict[str, Any]:
    """The barrier accounting of a run: overall and per cause, against both barriers.

    Returns
    -------
    dict
        ``{"tolerance_m", "commands", "step": BLOCK, "last_valid": BLOCK}`` where
        BLOCK is ``{"commands", "min_h_m", "n_below", "time_below_s", "by_cause":
        {cause: same without by_cause}}`` (every cause of :data:`CAUSES` is
        present; ``commands`` counts those where that barrier was defined).
    """
    checks = list(checks)
    dur = _durations(checks, max_gap_s)
    out: dict[str, Any] = {"tolerance_m": tolerance_m, "commands": len(checks)}
    for name, attr in (("step", "h_step_m"), ("last_valid", "h_last_m")):
        rows = [(getattr(c, attr), d, c.cause) for c, d in zip(checks, dur, strict=True)
                if getattr(c, attr) is not None]
        block = _block([(h, d) for h, d, _ in rows], tolerance_m)
        block["by_cause"] = {cause: _block([(h, d) for h, d, k in rows if k == cause], tolerance_m)
                             for cause in CAUSES}
        out[name] = block
    return out
