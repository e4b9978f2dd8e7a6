"""Simulated participants: per-participant skills drawn from group distributions, and what a mode gives them.

Each participant of group ``naive`` or ``expert`` gets one skill vector, drawn once
(seeded) and kept for all their trials, so trials of one participant are
correlated and a GEE with participants as clusters is the right model. Each
skill is the group mean (``params.insilico.<group>_<skill>``) times a log-normal
factor ``exp(N(0, participant_spread^2))``; the chance to pick the under-strand is
capped at 0.5.

Per-mode assumptions (frozen; a later mode is judged under the same ones) are
by mode *family*, read from the mode itself, never from its name:

* a mode whose commands carry ``display_fine_cloud`` (VA, SA-LB, SA-CBF, and any
  later mode that shows the cloud) scales the operator's depth misestimate by
  ``insilico.visual_depth_factor`` and the aiming error by
  ``insilico.visual_grasp_error_factor``;
* every other mode (PT) leaves the operator with its own estimates;
* what a shared-autonomy controller does to the commands is simulated, not
  assumed: SA-LB and SA-CBF run as implemented, on the perceived rope.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from assistdlo.assist.modes import Mode
from assistdlo.errors import InputError, format_choices
from assistdlo.study.params import InsilicoParams

__all__ = ["GROUPS", "SKILLS", "Skill", "draw_skill", "mode_family", "skill_in_mode"]

GROUPS = ("naive", "expert")
SKILLS = ("depth_error_m", "tremor_m", "hesitation_s", "speed_m_per_s", "grasp_error_m", "p_under")


@dataclass(frozen=True)
class Skill:
    """One simulated participant's skill (units in the names)."""

    depth_error_m: float    # added to the aimed grasp height (negative: too deep)
    tremor_m: float         # hand tremor std
    hesitation_s: float     # pause before descending and before closing
    speed_m_per_s: float    # hand speed between waypoints
    grasp_error_m: float    # horizontal aiming error std, per grasp
    p_under: float          # chance to pick the under-strand at a crossing

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


def draw_skill(group: str, ins: InsilicoParams, rng: np.random.Generator) -> Skill:
    """One participant of ``group`` (``naive``/``expert``), drawn from ``rng`` (section ``insilico``)."""
    if group not in GROUPS:
        raise InputError(f"expertise group must be {format_choices(GROUPS)}, got {group!r}")
    f = np.exp(rng.normal(0.0, ins.participant_spread, len(SKILLS)))  # one factor per skill
    vals = {k: float(getattr(ins, f"{group}_{k}")) * float(fk) for k, fk in zip(SKILLS, f, strict=True)}
    vals["p_under"] = min(vals["p_under"], 0.5)
    return Skill(**vals)


def mode_family(mode: Mode) -> str:
    """``'visual'`` when ``mode`` (a mode object, :func:`~assistdlo.assist.modes.make_mode`) shows the
    fine rope cloud, else ``'own'``: the family is read from the mode, never from its name."""
    return "visual" if mode.displays_fine_cloud else "own"


def skill_in_mode(skill: Skill, family: str, ins: InsilicoParams) -> Skill:
    """The skill the operator has under a mode of ``family`` (the frozen assumptions of ``insilico``)."""
    if family == "own":
        return skill
    if family != "visual":
        raise InputError(f"mode family must be 'own' or 'visual', got {family!r}")
    return replace(skill, depth_error_m=skill.depth_error_m * ins.visual_depth_factor,
                   grasp_error_m=skill.grasp_error_m * ins.visual_grasp_error_factor)
