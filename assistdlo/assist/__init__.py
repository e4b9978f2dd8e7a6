"""Assistance: intent estimation and the control modes PT, VA, SA-LB and SA-CBF.

Modules: :mod:`~assistdlo.assist.intent` (Algorithm 1), :mod:`~assistdlo.assist.barrier`
(height-field CBF), :mod:`~assistdlo.assist.qp` (the CBF QP and its solvers),
:mod:`~assistdlo.assist.modes` (PT, VA, SA-LB, :class:`BimanualAssist`),
:mod:`~assistdlo.assist.sacbf` (SA-CBF), :mod:`~assistdlo.assist.funnel`
(funnel-versus-magnet experiment).
"""

from assistdlo.assist.bimanual import BimanualAssist
from assistdlo.assist.modes import MODES, Mode, make_mode

__all__ = ["MODES", "BimanualAssist", "Mode", "make_mode"]
