"""The control modes (PT, VA, SA-LB, SA-CBF and ``adaptive``) behind one per-arm interface.

``mode.step(rope, inp, t) -> ArmCommand`` for one arm; :class:`~assistdlo.assist.bimanual.BimanualAssist`
runs one mode instance per arm with a shared KD-tree cache.

Safety rules applied by every mode (:class:`Mode.step`):

* the commanded position is clamped into the workspace box (never below the
  table); a moved command carries the flag ``clamped``;
* human input older than ``control.human_input_timeout_s`` at ``t``: the last
  commanded pose is held (flag ``input_stale``);
* the assisted modes with no usable rope (``None``, empty or older than
  ``control.rope_timeout_s``) pass the human pose through (flag
  ``assist_unavailable``);
* a switch between a pass-through and an assisted command (assistance lost or
  regained, SA-CBF entering or leaving its engagement zone or the post-grasp
  phase, a live mode switch with :meth:`BimanualAssist.set_mode`) never jumps:
  the position moves towards the new command by at most ``v_max * dt`` per axis
  per step and the orientation turns towards it (SLERP) by at most
  ``control.max_angular_speed_rad_s * dt`` until both have caught up (flag
  ``handover``). SA-CBF's own assisted command is ``x_r + v* dt`` from the
  previous command, so its position is rate limited by the QP box, and its
  orientation SLERP turns at most as fast (flag ``turn_limited``); with
  ``sa_cbf.x_r_source = "robot"`` it is ``v* dt`` from the measured robot
  instead (the set-point never runs more than ``v_max * dt`` per axis ahead of
  the arm, whatever the previous command was);
* VA, SA-LB and SA-CBF mark the fine cloud for display (flag
  ``display_fine_cloud``) on every command, whatever the phase.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from assistdlo.assist.barrier import Barrier
from assistdlo.assist.intent import IntentEstimator, Target
from assistdlo.assist.params import AssistConfig
from assistdlo.assist.ropeindex import IndexCache
from assistdlo.assist.rotations import quat_slerp, rotate_towards, yaw_of
from assistdlo.assist.safety import WorkspaceBox, checked_pose, rope_usable
from assistdlo.errors import InputError, format_choices
from assistdlo.registry import Registry
from assistdlo.types import ARMS, ArmCommand, ArmInput, Pose, RopeState

__all__ = ["ALL_MODES", "MODES", "MODE_CLASSES", "Mode", "ModeOutput", "make_mode", "mode_class"]

# the paper's four fixed modes (the study's conditions), and with them the fifth, adaptive one
# (:mod:`~assistdlo.assist.adaptive`: VA blended towards SA-CBF by an online authority alpha)
MODES = ("pt", "va", "sa-lb", "sa-cbf")
ALL_MODES = (*MODES, "adaptive")


class ModeOutput:
    """What a mode computes before the shared safety rules are applied.

    ``position`` (3,) and ``quaternion`` (4,) are arrays or lists of floats;
    ``kind`` is ``"pass" | "assist" | "cbf" | "grasp"``. ``from_last`` marks a
    command computed from the previous command within the rate limits (SA-CBF's
    ``x_r + v* dt`` with its capped SLERP): it needs no catch-up. A plain slotted
    class: one is built per arm and step.
    """

    __slots__ = ("diagnostics", "engaged", "flags", "from_last", "kind", "position", "quaternion", "target")

    def __init__(
        self, position, quaternion, kind: str, target: Target | None = None, engaged: bool = False,
        flags: set[str] | None = None, diagnostics: dict[str, float] | None = None,
        from_last: bool = False,
    ) -> None:
        self.from_last = from_last
        self.position = position
        self.quaternion = quaternion
        self.kind = kind
        self.target = target
        self.engaged = engaged
        self.flags = set() if flags is None else flags
        self.diagnostics = {} if diagnostics is None else diagnostics


def _floats(v) -> list[float]:
    """Python floats from an array (``tolist``); a mode's list or tuple of floats as it is (never modified)."""
    return v.tolist() if isinstance(v, np.ndarray) else v


class Mode(ABC):
    """One arm's control mode.

    Parameters
    ----------
    arm : {'left', 'right'}
    params : AssistConfig
        The assist sections (:class:`~assistdlo.params.Params` is one).
    intent : IntentEstimator, optional
        Target selection (default: Algorithm 1 with ``params.intent``).
    cache : IndexCache, optional
        KD-trees per rope state, shared between arms by :class:`BimanualAssist`.
    """

    name: str = ""
    uses_rope: bool = False
    displays_fine_cloud: bool = False  # every command carries the flag 'display_fine_cloud'

    def __init__(
        self, arm: str, params: AssistConfig, *, intent: IntentEstimator | None = None,
        cache: IndexCache | None = None,
    ) -> None:
        if arm not in ARMS:
            raise InputError(f"arm must be {format_choices(ARMS)}, got {arm!r}")
        self.arm = arm
        self.params = params
        self.box = WorkspaceBox(params.workspace)
        self.intent = intent if intent is not None else IntentEstimator(params.intent)
        self.cache = cache if cache is not None else IndexCache()
        self.dt = 1.0 / params.control.control_rate_hz
        self.step_max = params.sa_cbf.v_max_m_per_s * self.dt  # per-axis catch-up step, m
        self.turn_max = params.control.max_angular_speed_rad_s * self.dt  # catch-up rotation per step, rad
        self._last: Pose | None = None  # the last command
        self._last_kind: str | None = None
        self._catching_up = False

    def reset(self) -> None:
        """Forget all per-arm state (previous command, target, velocities)."""
        self._last = None
        self._last_kind = None
        self._catching_up = False
        self.intent.reset()

    def continue_from(self, previous: Mode) -> None:
        """Start where ``previous`` (this arm's mode before a live switch) left off.

        The last command (position and orientation) is carried over and the next
        command catches up from it, rate limited like any other switch (flag
        ``handover``); targets, velocities and solver state start afresh.
        """
        if previous._last is None:
            return
        self._last = previous._last
        self._last_kind = previous._last_kind
        self._catching_up = True

    @property
    def last_barrier(self) -> Barrier | None:
        """The barrier used in the last engaged step (None for modes without one)."""
        return None

    @abstractmethod
    def _compute(self, rope: RopeState | None, inp: ArmInput, t: float) -> ModeOutput:
        """The mode's command before clamping and transition limiting."""

    def _pass(self, inp: ArmInput, flags: set[str] | None = None) -> ModeOutput:
        return ModeOutput(inp.human.position, inp.human.quaternion, "pass", flags=flags or set())

    def step(self, rope: RopeState | None, inp: ArmInput, t: float) -> ArmCommand:
        """Command for one arm at time ``t`` (seconds).

        Parameters
        ----------
        rope : RopeState or None
            Latest fused rope estimate (may be None, empty or stale).
        inp : ArmInput
            Human pose, robot pose and gripper state of this arm.
        t : float
            Control time, seconds (same clock as the stamps).
        """
        if self._last is not None and t - inp.stamp > self.params.control.human_input_timeout_s:
            stale = {"input_stale", "display_fine_cloud"} if self.displays_fine_cloud else {"input_stale"}
            return ArmCommand(
                stamp=t, arm=self.arm, pose=self._last, gripper_closed=inp.gripper_closed,
                flags=frozenset(stale),
            )
        out = self._compute(rope, inp, t)
        # scalar arithmetic from here on: Python floats beat numpy calls on 3-4 elements
        x = _floats(out.position)
        q = _floats(out.quaternion)
        flags = out.flags
        qq = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]
        # a sum is finite only if every term is (and it overflows to inf for absurd values)
        if not (math.isfinite(x[0] + x[1] + x[2] + qq) and qq > 1e-12):
            # defensive: never emit NaN; fall back to the human command (through the catch-up)
            x, q = inp.human.position.tolist(), inp.human.quaternion.tolist()
            qq = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]  # a validated unit quaternion
            flags = {"assist_unavailable"}
            out.kind = "pass"
            out.from_last = False
        if self.displays_fine_cloud:
            flags.add("display_fine_cloud")
        last = self._last
        if last is not None:
            # any change of the command's kind (and a live mode switch) starts a catch-up. It
            # ends at the first step that needs no limiting, or at a command computed from the
            # previous one within the limits (SA-CBF's own): nothing is left to catch up then
            if out.from_last:
                self._catching_up = False
            elif out.kind != self._last_kind:
                self._catching_up = True
            if self._catching_up:
                x, q, limited = self._catch_up(last, x, q, qq)
                if limited:
                    flags.add("handover")
                else:
                    self._catching_up = False
        x, changed = self.box.clamp(x)
        if changed:
            flags.add("clamped")
        pose = checked_pose(x, q)
        self._last = pose
        self._last_kind = out.kind
        return ArmCommand(
            stamp=t, arm=self.arm, pose=pose, gripper_closed=inp.gripper_closed,
            target=None if out.target is None else out.target.pose, engaged=out.engaged, flags=frozenset(flags),
            diagnostics=out.diagnostics,
        )

    def _catch_up(
        self, last: Pose, x: list[float], q: list[float], qq: float,
    ) -> tuple[list[float], list[float], bool]:
        """Move from the last command towards ``(x, q)`` by at most one step's rate limits.

        ``qq`` is the squared norm of ``q``. Returns the limited position and
        quaternion, and whether either was cut short.
        """
        lx, lq = last.position.tolist(), last.quaternion.tolist()
        s = self.step_max
        g0, g1, g2 = x[0] - lx[0], x[1] - lx[1], x[2] - lx[2]
        limited = False
        if max(abs(g0), abs(g1), abs(g2)) > s:
            x = [lx[0] + min(max(g0, -s), s), lx[1] + min(max(g1, -s), s), lx[2] + min(max(g2, -s), s)]
            limited = True
        if qq != 1.0:
            n = math.sqrt(qq)
            q = [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
        q, turned = rotate_towards(lq, q, self.turn_max)
        return x, q, limited or turned

    def _assist_target(self, rope: RopeState | None, inp: ArmInput, t: float) -> Target | None:
        """The intent target, or None when the rope is missing, empty or stale (intent reset)."""
        if not rope_usable(rope, t, self.params.control.rope_timeout_s):
            self.intent.reset()
            return None
        return self._target(rope, inp)

    def _target(self, rope: RopeState, inp: ArmInput) -> Target | None:
        index = self.cache.get(rope)
        intent = self.intent
        # the human's yaw matters only for a first selection: skip the conversion otherwise
        needs_reference = getattr(intent, "needs_yaw_reference", True)
        return intent.select(
            index.points, inp.human.position, inp.robot.position, index=index,
            yaw_reference=yaw_of(inp.human.quaternion) if needs_reference else None,
        )


class PassThrough(Mode):
    """PT: the human pose is the command (u_f = u_h)."""

    name = "pt"

    def _compute(self, rope, inp, t):
        return self._pass(inp)


class VisualAssist(Mode):
    """VA: the human pose is the command; the fine cloud is marked for display."""

    name = "va"
    displays_fine_cloud = True

    def _compute(self, rope, inp, t):
        return self._pass(inp)


class LinearBlend(Mode):
    """SA-LB: sigmoid blend of the human and the autonomous target (paper baseline).

    ``alpha(d) = 1 / (1 + exp(-c (d / h - r)))`` with ``d = |x_h - x_a|``;
    ``x = alpha x_h + (1 - alpha) x_a``; ``q = SLERP(q_a, q_h; alpha)``.
    """

    name = "sa-lb"
    uses_rope = True
    displays_fine_cloud = True

    def _compute(self, rope, inp, t):
        target = self._assist_target(rope, inp, t)
        if target is None:
            return self._pass(inp, {"assist_unavailable"})
        p = self.params.sa_lb
        x_h = inp.human.position.tolist()
        x_a = target.position.tolist()
        d = math.dist(x_h, x_a)
        alpha = 1.0 / (1.0 + math.exp(-p.c * (d / p.h - p.r)))
        beta = 1.0 - alpha
        x = [alpha * x_h[0] + beta * x_a[0], alpha * x_h[1] + beta * x_a[1], alpha * x_h[2] + beta * x_a[2]]
        q = quat_slerp(target.quaternion.tolist(), inp.human.quaternion.tolist(), alpha)
        return ModeOutput(
            x, q, "assist", target=target, engaged=True,
            diagnostics={"alpha": alpha, "d": d},
        )


def make_mode(name: str, arm: str, params: AssistConfig, **kwargs) -> Mode:
    """Create the mode ``name`` for ``arm``.

    Parameters
    ----------
    name : {'pt', 'va', 'sa-lb', 'sa-cbf', 'adaptive'}
    arm : {'left', 'right'}
    params : AssistConfig
        The assist sections (:class:`~assistdlo.params.Params` is one).
    **kwargs
        Passed to the mode (``intent=``, ``cache=``, for SA-CBF and adaptive
        ``solver=``, ``funnels=``, for adaptive ``authority=``).

    Raises
    ------
    InputError
        Unknown mode name (the message lists the valid ones).
    """
    return mode_class(name)(arm, params, **kwargs)


# the mode registry, name -> mode class (the factory of a Mode). SA-CBF and adaptive build on this
# module, so they are registered by name ("module:class") and imported at first use
MODE_CLASSES: Registry[Mode] = Registry("mode")
MODE_CLASSES.register("pt", PassThrough)
MODE_CLASSES.register("va", VisualAssist)
MODE_CLASSES.register("sa-lb", LinearBlend)
MODE_CLASSES.register("sa-cbf", "assistdlo.assist.sacbf:ControlBarrierAssist")
MODE_CLASSES.register("adaptive", "assistdlo.assist.adaptive:AdaptiveAssist")


def mode_class(name: str) -> type[Mode]:
    """The class of mode ``name`` (case-insensitive) from :data:`MODE_CLASSES`.

    Raises
    ------
    InputError
        Unknown mode name (the message lists the valid ones).
    """
    key = name.lower() if isinstance(name, str) else name
    if key not in MODE_CLASSES:
        # the fixed modes first: the paper's conditions, then the adaptive one
        raise InputError(f"mode must be {format_choices(MODES)}, got {name!r} (or 'adaptive', "
                         f"VA blended towards SA-CBF by an online authority)")
    return MODE_CLASSES.get(key).resolve()  # type: ignore[return-value]
