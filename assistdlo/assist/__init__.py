"""Assistance: intent estimation and the control modes PT, VA, SA-LB, SA-CBF and adaptive.

Modules: :mod:`~assistdlo.assist.intent` (Algorithm 1), :mod:`~assistdlo.assist.barrier`
(height-field CBF), :mod:`~assistdlo.assist.qp` (the CBF QP and its solvers),
:mod:`~assistdlo.assist.modes` (PT, VA, SA-LB, :class:`BimanualAssist`),
:mod:`~assistdlo.assist.sacbf` (SA-CBF), :mod:`~assistdlo.assist.adaptive` (the adaptive
mode) with :mod:`~assistdlo.assist.arbitration` (its authority alpha) and
:mod:`~assistdlo.assist.proficiency` (operator proficiency), :mod:`~assistdlo.assist.funnel`
(funnel-versus-magnet experiment).

The package imports nothing eagerly (the names in ``__all__`` load on first use), so that its section module :mod:`~assistdlo.assist.params`
(base layer) loads without the controllers.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

#: name -> the module that defines it (loaded on first access)
_LAZY = {"BimanualAssist": "assistdlo.assist.bimanual", "ALL_MODES": "assistdlo.assist.modes",
         "MODES": "assistdlo.assist.modes", "Mode": "assistdlo.assist.modes", "make_mode": "assistdlo.assist.modes"}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    """``from assistdlo.assist import BimanualAssist`` loads the controllers on first use."""
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
