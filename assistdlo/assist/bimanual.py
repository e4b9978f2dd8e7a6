"""Both arms at once: :class:`BimanualAssist` runs one mode per arm (left, right).

The arms share only the rope's KD-tree cache; every other object a mode is
given is copied per arm, and a live :meth:`BimanualAssist.set_mode` carries
each arm's last command into its new mode so the switch never jumps.
"""

from __future__ import annotations

import copy
import inspect

from assistdlo.assist.barrier import Barrier
from assistdlo.assist.modes import ALL_MODES, MODES, Mode, mode_class
from assistdlo.assist.params import AssistConfig
from assistdlo.assist.ropeindex import IndexCache
from assistdlo.errors import InputError, format_choices
from assistdlo.types import ARMS, ArmCommand, ArmInput, RopeState

__all__ = ["BimanualAssist"]


def _keywords(cls: type[Mode]) -> set[str]:
    """Keyword-only arguments of a mode class's constructor."""
    return {
        n for n, p in inspect.signature(cls.__init__).parameters.items() if p.kind is p.KEYWORD_ONLY
    }


_IMMUTABLE = (str, bytes, int, float, bool, type(None))


def _own_copy(value, params: AssistConfig):
    """A per-arm copy of a mode keyword argument (immutable values are returned as they are).

    An object with a ``clone()`` method (a :class:`~assistdlo.assist.qp.QPSolver`)
    is cloned; anything else is deep-copied, sharing only ``params`` (frozen).
    """
    if isinstance(value, _IMMUTABLE):
        return value
    clone = getattr(value, "clone", None)
    if callable(clone):
        return clone()
    return copy.deepcopy(value, {id(params): params})


class BimanualAssist:
    """One mode per arm (left, right) sharing the rope's KD-trees.

    Parameters
    ----------
    mode : {'pt', 'va', 'sa-lb', 'sa-cbf', 'adaptive'}
    params : AssistConfig
        The assist sections (:class:`~assistdlo.params.Params` is one).
    cache : IndexCache, optional
        The KD-tree cache both arms share (it holds only data derived from the
        rope state, keyed by the state object, so sharing it is safe).
    **kwargs
        Further mode arguments (``intent=``, for SA-CBF and adaptive ``solver=``,
        ``funnels=``, for adaptive ``authority=``); each mode gets those it accepts, so a live switch to PT
        ignores ``solver=``. Objects are templates: each arm gets its own copy
        (``clone()`` where the object has one, e.g. a QP solver, else
        ``copy.deepcopy``) at every :meth:`set_mode`, so no warm start, target
        lock or yaw history leaks from one arm into the other.

    Raises
    ------
    InputError
        Unknown mode, or a keyword no mode accepts (the message lists the valid ones).
    """

    def __init__(self, mode: str, params: AssistConfig, *, cache: IndexCache | None = None, **kwargs) -> None:
        fixed = set().union(*(_keywords(mode_class(m)) for m in MODES)) - {"cache"}
        extra = sorted(set().union(*(_keywords(mode_class(m)) for m in ALL_MODES)) - {"cache"} - fixed)
        for key in kwargs:
            if key not in fixed and key not in extra:
                # the fixed modes' arguments first, then those only the adaptive mode takes
                raise InputError(f"BimanualAssist mode argument must be {format_choices(sorted(fixed))}, "
                                 f"got {key!r} (or, for the adaptive mode, {format_choices(extra)})")
        self.params = params
        self._kwargs = kwargs
        self.cache = cache if cache is not None else IndexCache()
        self.mode = ""
        self.arms: dict[str, Mode] = {}
        self.set_mode(mode)

    def set_mode(self, mode: str) -> None:
        """Switch both arms to ``mode``, live.

        Each arm's new mode starts from that arm's last command (position and
        orientation) and catches up from it at the usual rate limits (flag
        ``handover``), so a switch never makes the command jump; targets,
        velocity estimates and solver warm starts start afresh.
        """
        cls = mode_class(mode)
        accepted = _keywords(cls)
        arms = {
            arm: cls(
                arm, self.params, cache=self.cache,
                **{k: _own_copy(v, self.params) for k, v in self._kwargs.items() if k in accepted},
            )
            for arm in ARMS
        }
        for arm, m in arms.items():
            previous = self.arms.get(arm)
            if previous is not None:
                m.continue_from(previous)
        self.arms = arms
        self.mode = mode.lower()

    def reset(self) -> None:
        """Reset both arms."""
        for m in self.arms.values():
            m.reset()

    def last_barrier(self) -> Barrier | None:
        """The barrier of the last engaged SA-CBF step, for display and audits.

        The first arm in sorted order (``'left'`` before ``'right'``) whose mode
        has one (:attr:`Mode.last_barrier`: SA-CBF and adaptive after an engaged
        step), else None (every other mode, or no engaged step yet).
        """
        for arm in sorted(self.arms):
            barrier = self.arms[arm].last_barrier
            if barrier is not None:
                return barrier
        return None

    def step(self, rope: RopeState | None, inputs: dict[str, ArmInput], t: float) -> dict[str, ArmCommand]:
        """Commands for the arms present in ``inputs`` at time ``t``."""
        out = {}
        for arm, inp in inputs.items():
            if arm not in self.arms:
                raise InputError(f"inputs keys must be {format_choices(ARMS)}, got {arm!r}")
            out[arm] = self.arms[arm].step(rope, inp, t)
        return out

    def step_arm(self, rope: RopeState | None, inp: ArmInput, t: float) -> ArmCommand:
        """Command for the one arm named by ``inp.arm`` (an event-driven loop's entry point)."""
        if inp.arm not in self.arms:
            raise InputError(f"ArmInput.arm must be {format_choices(ARMS)}, got {inp.arm!r}")
        return self.arms[inp.arm].step(rope, inp, t)
