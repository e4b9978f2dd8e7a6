"""The authority alpha of the ``adaptive`` mode: proficiency, perceptual confidence and task phase.

:class:`Arbitrator` turns one arm's step (rope state, human input, intent
target) into alpha in [``alpha_min``, ``alpha_max``] (0: VA, 1: SA-CBF):

1. **task phase**: ``transport`` while the gripper is closed, ``grasp`` with the
   hand within ``grasp_radius_m`` of the target, else ``approach``;
2. **struggle** S from :class:`~assistdlo.assist.proficiency.ProficiencyEstimator`
   and **perceptual confidence** C from :func:`perceptual_confidence`;
3. the target ``A = ramp(S; struggle_low, struggle_high) * ramp(C; confidence_low,
   confidence_high)``: confident perception and a struggling operator give
   action assistance, low confidence or a proficient operator visual only;
4. **hysteresis**: alpha's goal follows A only when A leaves a band of
   ``hysteresis`` around it, or reaches an end of the range; in phase ``grasp``
   the goal never falls (no authority is withdrawn during the last centimetres),
   in ``transport`` it is frozen (the post-grasp handover keeps its authority);
5. **rate limit**: alpha moves towards its goal by at most ``rate_per_s`` per
   second of control time.

The reason for alpha is one of :data:`REASONS` (the factor that sets the goal),
carried as its index in the diagnostics (``alpha_reason``; :func:`reason_name`).
:class:`ScheduledAuthority` gives alpha from a fixed time schedule instead (for
ablations and the safety property test), behind the same interface.
"""

from __future__ import annotations

import bisect
import itertools
import math

from assistdlo.assist.params import AdaptiveParams, AssistConfig
from assistdlo.assist.proficiency import ProficiencyEstimator
from assistdlo.assist.safety import rope_usable
from assistdlo.errors import ConfigError, InputError
from assistdlo.types import ArmInput, RopeState

__all__ = ["PHASES", "REASONS", "Arbitrator", "Authority", "ScheduledAuthority", "perceptual_confidence",
           "reason_name"]

PHASES = ("approach", "grasp", "transport")
REASONS = ("proficient", "struggling", "low_confidence", "no_rope", "grasp_hold", "transport_hold", "scheduled")


def reason_name(code: float) -> str:
    """The reason named by a command's ``alpha_reason`` diagnostic (its index in :data:`REASONS`)."""
    i = int(code)
    if i != code or not 0 <= i < len(REASONS):
        raise InputError(f"alpha_reason must be an index 0-{len(REASONS) - 1} into REASONS, got {code!r}")
    return REASONS[i]


def _ramp(x: float, lo: float, hi: float) -> float:
    """0 at and below ``lo``, 1 at and above ``hi``, linear between."""
    return min(1.0, max(0.0, (x - lo) / (hi - lo)))


def perceptual_confidence(
    rope: RopeState | None, t: float, adaptive: AdaptiveParams, *, voxel_coarse_m: float, rope_timeout_s: float,
) -> float:
    """How far the rope state at ``t`` can carry action assistance, in [0, 1].

    The product of: coverage (seen coarse points x ``voxel_coarse_m``, the
    perception's coarse voxel, over ``adaptive.coverage_ref_m``, at most 1); the
    seen share of the rope (1 - the rope memory's share of all points);
    freshness (1 up to ``adaptive.fresh_s`` old, falling linearly to 0 at
    ``rope_timeout_s``, i.e. ``control.rope_timeout_s``); and
    ``adaptive.implausible_confidence`` while a camera's mask is flagged
    implausible. 0 when the rope is unusable (missing, empty or stale).
    """
    if not rope_usable(rope, t, rope_timeout_s):
        return 0.0
    a = adaptive
    seen = len(rope.coarse)
    coverage = min(1.0, seen * voxel_coarse_m / a.coverage_ref_m)
    seen_share = seen / (seen + len(rope.remembered))
    age = t - rope.stamp
    timeout = rope_timeout_s
    fresh = 1.0 if age <= a.fresh_s else max(0.0, (timeout - age) / max(timeout - a.fresh_s, 1e-9))
    plausible = a.implausible_confidence if "implausible" in rope.flags else 1.0
    return coverage * seen_share * fresh * plausible


class Authority:
    """One step's alpha and what it came from (``diagnostics``: floats for the command)."""

    __slots__ = ("alpha", "diagnostics")

    def __init__(self, alpha: float, diagnostics: dict[str, float]) -> None:
        self.alpha = alpha
        self.diagnostics = diagnostics


class Arbitrator:
    """Online alpha for one arm (see the module docstring).

    Parameters
    ----------
    adaptive : AdaptiveParams
        The ``[adaptive]`` section.
    proficiency : ProficiencyEstimator
        This arm's operator model.
    voxel_coarse_m, rope_timeout_s : float
        For :func:`perceptual_confidence` (``perception.voxel_coarse_m``,
        ``control.rope_timeout_s``).

    Raises
    ------
    ConfigError
        ``adaptive.alpha_min`` above ``adaptive.alpha_max``.
    """

    def __init__(
        self, adaptive: AdaptiveParams, proficiency: ProficiencyEstimator, *, voxel_coarse_m: float,
        rope_timeout_s: float,
    ) -> None:
        a = adaptive
        if a.alpha_min > a.alpha_max:
            raise ConfigError(f"[adaptive] alpha_min = {a.alpha_min!r} must be at most alpha_max = {a.alpha_max!r}")
        self.a = a
        self.voxel_coarse_m = voxel_coarse_m
        self.rope_timeout_s = rope_timeout_s
        self.proficiency = proficiency
        self.reset()

    @classmethod
    def from_params(cls, params: AssistConfig) -> Arbitrator:
        """The arbitrator of ``params.adaptive`` with its proficiency estimator and the timeouts."""
        return cls(params.adaptive, ProficiencyEstimator.from_params(params),
                   voxel_coarse_m=params.perception.voxel_coarse_m, rope_timeout_s=params.control.rope_timeout_s)

    def reset(self) -> None:
        """Back to ``alpha_initial`` with an empty proficiency window."""
        a = self.a
        self.proficiency.reset()
        self.alpha = min(a.alpha_max, max(a.alpha_min, a.alpha_initial))
        self.goal = self.alpha
        self._t: float | None = None

    def update(self, rope: RopeState | None, inp: ArmInput, t: float, target) -> Authority:
        """alpha at control time ``t`` for this arm's input and intent target (a Target or None)."""
        a = self.a
        x_h = inp.human.position.tolist()
        x_a = target.position.tolist() if target is not None else None
        near = x_a is not None and math.dist(x_h, x_a) < a.grasp_radius_m
        phase = 2 if inp.gripper_closed else (1 if near else 0)
        est = self.proficiency
        est.update(inp.stamp, x_h, inp.gripper_closed, x_a, near, inp.robot.position.tolist())
        struggle = est.struggle()
        confidence = perceptual_confidence(rope, t, self.a, voxel_coarse_m=self.voxel_coarse_m,
                                           rope_timeout_s=self.rope_timeout_s)
        by_operator = _ramp(struggle, a.struggle_low, a.struggle_high)
        by_perception = _ramp(confidence, a.confidence_low, a.confidence_high)
        wanted = min(a.alpha_max, max(a.alpha_min, by_operator * by_perception))
        if phase == 2:
            reason, goal = 5, self.goal
        elif phase == 1 and wanted < self.goal:
            reason, goal = 4, self.goal
        else:
            if by_perception < by_operator:
                reason = 3 if confidence == 0.0 else 2
            else:
                reason = 1 if by_operator >= 0.5 else 0
            at_end = wanted in (a.alpha_min, a.alpha_max)
            goal = wanted if at_end or abs(wanted - self.goal) > a.hysteresis else self.goal
        self.goal = goal
        dt = 0.0 if self._t is None else max(0.0, t - self._t)
        self._t = t
        step = a.rate_per_s * dt
        self.alpha += min(step, max(-step, goal - self.alpha))
        return Authority(self.alpha, {
            "alpha": self.alpha, "alpha_target": wanted, "alpha_reason": float(reason),
            "proficiency": 1.0 - struggle, "confidence": confidence, "phase": float(phase),
        })


class ScheduledAuthority:
    """alpha from a fixed schedule: ``alphas[i]`` from control time ``times[i]`` on.

    Before ``times[0]`` alpha is ``alphas[0]``. Reason ``scheduled``; the task
    phase is still reported. For ablations (a fixed alpha) and tests.

    Parameters
    ----------
    times : sequence of float
        Increasing switch times, seconds.
    alphas : sequence of float
        Authority from each time on, each in [0, 1].
    """

    def __init__(self, times, alphas) -> None:
        times = [float(v) for v in times]
        alphas = [float(v) for v in alphas]
        if not times or len(times) != len(alphas):
            raise InputError(f"times and alphas must be non-empty and of one length, got {len(times)} and "
                             f"{len(alphas)}")
        if any(later <= earlier for earlier, later in itertools.pairwise(times)) or not all(map(math.isfinite, times)):
            raise InputError(f"times must be finite and increasing, got {times}")
        if not all(0.0 <= v <= 1.0 for v in alphas):
            raise InputError(f"alphas must be in [0, 1], got {alphas}")
        self.times = times
        self.alphas = alphas

    def reset(self) -> None:
        """Nothing to forget: alpha depends on the time only."""

    def update(self, rope: RopeState | None, inp: ArmInput, t: float, target) -> Authority:
        alpha = self.alphas[max(0, bisect.bisect_right(self.times, t) - 1)]
        phase = 2.0 if inp.gripper_closed else 0.0
        return Authority(alpha, {"alpha": alpha, "alpha_target": alpha, "alpha_reason": 6.0, "phase": phase})
