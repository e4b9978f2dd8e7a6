"""In-silico study parameters (section ``[insilico]``).

Section dataclasses of :mod:`assistdlo.params` (base layer: this module imports only
:mod:`assistdlo.paramspec`); :func:`assistdlo.params.load_params` builds and checks them.
"""

from __future__ import annotations

from dataclasses import dataclass

from assistdlo.paramspec import P

__all__ = ["InsilicoParams"]


@dataclass(frozen=True)
class InsilicoParams:
    """The in-silico user study (:mod:`assistdlo.study`): task, simulated participants, mode assumptions.

    Group skills are means of per-participant log-normal draws (spread
    ``participant_spread``); the ``visual_*`` factors are the frozen per-mode
    assumptions (docs/insilico/README.md), applied to every mode that shows
    the fine rope cloud.
    """

    success_hold_s: float = P(
        1.0, "s", "ours", "success: the rope stays crossing-free this long; TCT ends when that state began",
        ge=0,
    )
    crossings_min: int = P(1, "-", "ours", "fewest crossings of a start layout", ge=1)
    crossings_max: int = P(3, "-", "ours", "most crossings of a start layout", ge=1)
    memory_tau_s: float = P(
        0.3, "s", "ours",
        "plastic memory of the simulated rope: joint rest angles creep to the current ones with this "
        "time constant (a laid loop stays a loop; a carried strand stays where it was put)",
        gt=0,
    )
    finger_contact: bool = P(True, "-", "ours", "open fingers push the rope (disturbance is physical)")
    oracle_noise_m: float = P(
        0.002, "m", "ours", "oracle perception: Gaussian noise (std) on each true rope point per frame",
        ge=0,
    )
    neighbourhood_m: float = P(
        0.06, "m", "ours",
        "disturbance: rope points farther than this from the grasp target count as outside it "
        "(about SA-CBF's funnel width plus a finger)",
        gt=0,
    )
    look_s: float = P(
        0.5, "s", "ours", "the operator looks at the rope this long before planning each move (plus hesitation)",
        ge=0,
    )
    hold_check_m: float = P(
        0.03, "m", "ours",
        "after lifting, the operator checks the grasp: the rope must be within this of the TCP, or it "
        "opens, backs off and plans again (a miss seen in the VR view)", gt=0,
    )
    plan_reach_m: float = P(
        0.25, "m", "ours", "planner: grasp candidates lie within this arc length of a crossing, on either side",
        gt=0,
    )
    plan_carry_min_m: float = P(0.05, "m", "ours", "planner: shortest candidate carry", gt=0)
    plan_carry_max_m: float = P(
        0.3, "m", "ours", "planner: longest candidate carry (one arm's comfortable reach on the table)", gt=0,
    )
    plan_carry_steps: int = P(7, "-", "ours", "planner: candidate carry lengths, evenly spaced min..max", ge=1)
    plan_directions: int = P(16, "-", "ours", "planner: candidate carry directions (evenly spaced)", ge=1)
    plan_effort_per_m: float = P(
        0.5, "1/m", "ours", "planner: score per metre of carry (of two equal moves the shorter wins)", ge=0,
    )
    plan_drag_per_m: float = P(
        0.3, "1/m", "ours",
        "planner: score per metre of predicted displacement of the rest of the rope (moves that drag "
        "the rope along move the tangle, they do not undo it)", ge=0,
    )
    plan_hold_m: float = P(
        0.02, "m", "ours",
        "planner: a move may not pull the rope beyond the crossing by more than this (tension through a "
        "crossing tightens a loop; a strand is laid over, not pulled through)", ge=0,
    )
    plan_edge_m: float = P(
        0.12, "m", "ours", "planner: the predicted rope stays this far inside the table's edges", ge=0,
    )
    plan_centre_per_m: float = P(
        1.0, "1/m", "ours",
        "planner: score per metre of the predicted rope centre off the table centre (a rope dragged "
        "towards an edge fell off the table: the 'implausible' trials of the first report)", ge=0,
    )
    dropped_below_m: float = P(
        0.05, "m", "ours",
        "a rope point this far below the table top fell off the table: the trial fails at once (it "
        "is not crossing-free by being on the floor)", gt=0,
    )
    judge_rate_hz: float = P(
        10.0, "Hz", "ours",
        "the success judge counts the simulator's crossings at this rate (each count costs ~0.2 ms; "
        "10 Hz: TCT resolution 0.1 s, the camera's), and at the end", gt=0,
    )
    perceive_unread: bool = P(
        False, "-", "ours",
        "run perception in trials whose mode never reads the rope (PT, VA; the operator's benefit from "
        "VA's cloud is the frozen assumption visual_*): off, their frames are only recorded, and the "
        "report's replay perceives them like every other trial's (a third of such a trial's CPU)",
    )
    participant_spread: float = P(
        0.3, "-", "ours", "between-participant spread: sigma of the log-normal factor on each group mean",
        ge=0,
    )
    naive_depth_error_m: float = P(
        -0.015, "m", "ours", "naive mean depth misestimate from the 2D feed (negative: aims too deep)",
    )
    expert_depth_error_m: float = P(-0.004, "m", "ours", "expert mean depth misestimate")
    naive_tremor_m: float = P(0.004, "m", "ours", "naive hand tremor (std)", ge=0)
    expert_tremor_m: float = P(0.001, "m", "ours", "expert hand tremor (std)", ge=0)
    naive_hesitation_s: float = P(0.6, "s", "ours", "naive pause before descending and closing", ge=0)
    expert_hesitation_s: float = P(0.1, "s", "ours", "expert pause before descending and closing", ge=0)
    naive_speed_m_per_s: float = P(0.10, "m/s", "ours", "naive hand speed", gt=0)
    expert_speed_m_per_s: float = P(0.16, "m/s", "ours", "expert hand speed", gt=0)
    naive_grasp_error_m: float = P(
        0.008, "m", "ours", "naive horizontal aiming error at the grasp point (std per grasp)", ge=0,
    )
    expert_grasp_error_m: float = P(0.003, "m", "ours", "expert aiming error (std per grasp)", ge=0)
    naive_p_under: float = P(0.2, "-", "ours", "naive chance to pick the under-strand", ge=0, le=1)
    expert_p_under: float = P(0.05, "-", "ours", "expert chance to pick the under-strand", ge=0, le=1)
    visual_depth_factor: float = P(
        0.3, "-", "ours",
        "ASSUMPTION (frozen): a mode that shows the fine rope cloud scales the operator's depth "
        "misestimate by this (VA's purpose; SA-LB and SA-CBF show it too)",
        ge=0,
    )
    visual_grasp_error_factor: float = P(
        0.7, "-", "ours",
        "ASSUMPTION (frozen): a mode that shows the fine rope cloud scales the aiming error by this",
        ge=0,
    )
