"""Assistance: intent estimation and the control modes PT, VA, SA-LB, SA-CBF and adaptive.

Modules: :mod:`~assistdlo.assist.intent` (Algorithm 1), :mod:`~assistdlo.assist.barrier`
(height-field CBF), :mod:`~assistdlo.assist.qp` (the CBF QP and its solvers),
:mod:`~assistdlo.assist.modes` (PT, VA, SA-LB, :class:`BimanualAssist`),
:mod:`~assistdlo.assist.sacbf` (SA-CBF), :mod:`~assistdlo.assist.adaptive` (the adaptive
mode) with :mod:`~assistdlo.assist.arbitration` (its authority alpha) and
:mod:`~assistdlo.assist.proficiency` (operator proficiency), :mod:`~assistdlo.assist.funnel`
(funnel-versus-magnet experiment).
"""

from assistdlo.assist.bimanual import BimanualAssist
from assistdlo.assist.modes import ALL_MODES, MODES, Mode, make_mode

__all__ = ["ALL_MODES", "MODES", "BimanualAssist", "Mode", "make_mode"]
