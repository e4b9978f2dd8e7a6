"""Every tunable of AssistDLO, with its default, unit and source.

Parameters live in frozen dataclasses, one per subsystem, gathered in
:class:`Params`. Defaults are the paper's published values
(``shared/published/assistdlo_published.json``, key ``parameters``) where the
paper gives one (``source="paper"``); everything else is our reasoned choice
(``source="ours"``), explained in the field's ``doc``.

Override any subset from TOML::

    [sa_cbf]
    gamma = 50.0
    funnels = "target"

    [perception]
    voxel_coarse_m = 0.008

>>> from assistdlo.params import load_params
>>> p = load_params(overrides={"sa_cbf": {"gamma": 50.0}})
>>> p.sa_cbf.gamma, p.sa_cbf.beta
(50.0, 20.0)

Unknown sections or fields and values of the wrong type raise
:class:`~assistdlo.errors.ConfigError`, naming the file, the field, the value
and what is valid.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, get_origin, get_type_hints

from assistdlo.errors import ConfigError, format_choices

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "AdaptiveParams",
    "AnalysisParams",
    "ControlParams",
    "ElasticaParams",
    "InsilicoParams",
    "IntentParams",
    "OnlineParams",
    "Params",
    "PerceptionParams",
    "ReplayParams",
    "SACBFParams",
    "SALBParams",
    "SimParams",
    "StudyParams",
    "Workspace",
    "describe",
    "load_params",
]


def P(default: Any, unit: str, source: str, doc: str, choices: tuple | None = None, *,
      gt: float | None = None, ge: float | None = None, lt: float | None = None,
      le: float | None = None, odd: bool = False) -> Any:
    """Declare a parameter field with its unit, source and a one-line rationale.

    ``choices`` lists the valid values (any type); ``gt``/``ge`` (strict/inclusive
    lower bound), ``lt``/``le`` (upper bound) and ``odd`` (an odd integer, e.g. a
    kernel size) declare the valid range of a number. :func:`load_params` checks
    the default and every TOML or override value against them.
    """
    meta: dict[str, Any] = {"unit": unit, "source": source, "doc": doc}
    if choices is not None:
        meta["choices"] = choices
    if (gt is not None and ge is not None) or (lt is not None and le is not None):
        raise TypeError("give at most one lower bound (gt or ge) and one upper bound (lt or le)")
    bounds = {k: v for k, v in (("gt", gt), ("ge", ge), ("lt", lt), ("le", le)) if v is not None}
    if bounds:
        meta["range"] = bounds
    if odd:
        meta["odd"] = True
    if isinstance(default, (list, dict)):
        raise TypeError("parameters must be immutable: use a tuple")
    return field(default=default, metadata=meta)


_OPS = {"gt": (">", lambda v, b: v > b), "ge": (">=", lambda v, b: v >= b),
        "lt": ("<", lambda v, b: v < b), "le": ("<=", lambda v, b: v <= b)}


def _bounds_text(fld: dataclasses.Field) -> str:
    """``"> 0"``, ``">= 1"``, ``"in [0, 1]"``, ``"in (0, 1]"`` or ``""``."""
    bounds = fld.metadata.get("range", {})
    lo = next(((k, v) for k, v in bounds.items() if k in ("gt", "ge")), None)
    hi = next(((k, v) for k, v in bounds.items() if k in ("lt", "le")), None)
    if lo and hi:
        return f"in {'(' if lo[0] == 'gt' else '['}{lo[1]:g}, {hi[1]:g}{')' if hi[0] == 'lt' else ']'}"
    return " ".join(f"{_OPS[k][0]} {v:g}" for k, v in bounds.items())


def valid_range(fld: dataclasses.Field) -> str:
    """A parameter's declared valid values in words (``"> 0"``, ``"odd, >= 1"``, ``"'a' or 'b'"``), or ``""``."""
    parts = []
    if choices := fld.metadata.get("choices"):
        parts.append(format_choices(choices))
    if fld.metadata.get("odd"):
        parts.append("odd")
    if bounds := _bounds_text(fld):
        parts.append(bounds)
    return ", ".join(parts)


def _check_range(where: str, fld: dataclasses.Field, value: Any) -> None:
    """Raise a ConfigError when ``value`` is not among the field's choices or outside its range."""
    choices = fld.metadata.get("choices")
    if choices and value not in choices:
        raise ConfigError(f"{where} must be {format_choices(choices)}, got {value!r}")
    bounds = fld.metadata.get("range", {})
    odd = fld.metadata.get("odd", False)
    if all(_OPS[k][1](value, b) for k, b in bounds.items()) and (not odd or value % 2 == 1):
        return
    text = _bounds_text(fld)
    if odd:
        text = f"an odd integer {text}".rstrip()
    unit = fld.metadata.get("unit", "-")
    if unit not in ("-", "") and bounds:
        text += f" {unit}"
    raise ConfigError(f"{where} must be {text}, got {value!r}")


# --------------------------------------------------------------------------- perception
@dataclass(frozen=True)
class PerceptionParams:
    """DLO state estimation (paper: 'DLO State Estimation')."""

    rate_hz: float = P(10.0, "Hz", "paper", "perception rate per wrist camera", gt=0)
    point_cloud_timeout_s: float = P(
        1.0, "s", "paper", "a camera's cloud older than this is dropped before fusion",
        gt=0,
    )
    voxel_coarse_m: float = P(
        0.01, "m", "ours",
        "coarse voxel for control: about one rope diameter (11-13 mm), so the "
        "barrier and intent see one point per centimetre of rope (>= 1 mm: below the depth "
        "noise it only multiplies points, and 1e-12 overflows Open3D's voxel grid)",
        ge=0.001,
    )
    voxel_fine_m: float = P(
        0.004, "m", "ours",
        "fine voxel for display: a third of a rope diameter keeps the strand "
        "visually continuous in VR at a few hundred points (>= 1 mm, as the coarse voxel)",
        ge=0.001,
    )
    segmenter: str = P(
        "colour", "-", "ours",
        "S(I): the registered Segmenter used with the HSV+Otsu mask B(I)",
    )
    hsv_blur_px: int = P(5, "px", "ours", "median blur applied to the HSV channels before Otsu (odd)", ge=1, odd=True)
    contour_step_px: int = P(
        3, "px", "ours", "spacing of the sparse contour samples C_t fed to Voronoi",
        ge=1,
    )
    edge_samples: int = P(
        4, "-", "ours", "interior samples per Voronoi edge that must all lie inside M",
        ge=1,
    )
    mask_erode_px: int = P(
        0, "px", "ours", "erosion of M before tracing (0 = the mask as segmented)",
        ge=0,
    )
    min_component_px: int = P(
        40, "px", "ours", "connected mask components smaller than this are noise",
        ge=0,
    )
    min_branch_px: float = P(
        0.0, "px", "ours",
        "terminal branches off the longest geodesic path shorter than max(this, "
        "min_branch_widths x rope width) are pruned, longer ones are kept as rope; both 0 = "
        "prune every terminal branch (the paper's single trace: main path and loops only)",
        ge=0,
    )
    min_branch_widths: float = P(
        3.0, "-", "ours",
        "a terminal branch at least this many rope widths long (width = twice the median "
        "inscribed radius along the path) is a strand leaving the image or emerging from under "
        "a crossing, not a Voronoi spur (spurs are under one width)",
        ge=0,
    )
    min_trace_px: float = P(
        15.0, "px", "ours",
        "a mask component whose longest geodesic trace is shorter than this (about 1.5 rope "
        "widths at 0.4 m) is not traced",
        ge=0,
    )
    node_spacing_px: float = P(
        2.0, "px", "ours",
        "trace edges longer than this are resampled so consecutive nodes are at most this far "
        "apart (keeps 3 px recall on straight runs where Voronoi vertices are sparse)",
        gt=0,
    )
    otsu_min_saturation: int = P(
        60, "0-255", "ours",
        "floor on the Otsu saturation threshold of B(I): a scene without a saturated rope "
        "must not split table noise (the four ropes have S > 180, a grey table < 40)",
        ge=0, le=255,
    )
    otsu_min_value: int = P(
        35, "0-255", "ours",
        "pixels darker than this are never rope in B(I): their hue and saturation are noise",
        ge=0, le=255,
    )
    min_hole_px: int = P(
        12, "px", "ours",
        "holes of M smaller than this are filled (specular or noise gaps); larger holes are "
        "the inside of loops and stay, so loops at crossings survive",
        ge=0,
    )
    min_elongation: float = P(
        10.0, "-", "ours",
        "components with area / (max inscribed radius)^2 below this are blobs, not rope "
        "(a rope of length L and width w gives 4 L / w; a square box gives 4)",
        ge=0,
    )
    colour_bins: int = P(
        32, "-", "ours",
        "bins per RGB axis of the colour model's lookup table (8 levels each; a power of two "
        "<= 32 so a pixel's bin index fits 16 bits); each bin is classified by its Lab centre",
        choices=(4, 8, 16, 32),
    )
    colour_threshold_sq: float = P(
        16.27, "-", "ours",
        "squared Mahalanobis distance accepted by the colour model: chi-square 3 dof at 99.9%",
        gt=0,
    )
    colour_min_std_L: float = P(
        18.0, "0-255", "ours",
        "floor on the colour model's lightness std: shaded rope flanks are much darker than the "
        "prompted top surface",
        ge=0,
    )
    colour_min_std_ab: float = P(
        5.0, "0-255", "ours", "floor on the colour model's a/b (chroma) std: sensor noise and dye variation",
        ge=0,
    )
    surface_offset_m: float = P(
        0.006, "m", "ours",
        "a depth camera sees the rope's near surface: each node is moved this far along its "
        "viewing ray to the axis (mean radius of the four ropes, 5.7-6.4 mm; 0 = surface points)",
        ge=0,
    )
    depth_window_px: int = P(
        5, "px", "ours", "odd window whose valid-depth median gives a node's depth",
        ge=1, odd=True,
    )
    depth_min_m: float = P(0.07, "m", "ours", "nearest valid depth (RealSense D405-class minimum)", gt=0)
    depth_max_m: float = P(2.0, "m", "ours", "farthest depth trusted on a thin rope", gt=0)
    tracking_dilate_px: int = P(
        25, "px", "ours",
        "temporal tracking ROI: the previous mask dilated by this many pixels",
        ge=0,
    )
    prompt_radius_px: int = P(
        4, "px", "ours", "radius around each positive point prompt sampled for the colour model",
        ge=0,
    )
    crossing_merge_widths: float = P(
        2.0, "-", "ours",
        "traversal: Voronoi junctions joined by a segment shorter than this many rope widths are "
        "one crossing (an X gives two junctions about a width apart; shallow crossings more)",
        ge=0,
    )
    crossing_merge_odd_widths: float = P(
        5.0, "-", "ours",
        "traversal: two junction clusters with an odd number of strand ends each, joined by a "
        "segment shorter than this many widths, are one shallow crossing (an X at 30 deg puts "
        "its two junctions about 4 widths apart)",
        ge=0,
    )
    crossing_gap_widths: float = P(
        1.5, "-", "ours",
        "traversal: a strand end within this many widths of a crossing's junctions joins that "
        "crossing (a dark seam between the two cords cuts the mask just short of it)",
        ge=0,
    )
    crossing_dir_widths: float = P(
        2.5, "-", "ours",
        "traversal: a strand's direction at a crossing is measured from 0.5 to this many rope "
        "widths along it, past the junction's distortion",
        gt=0.5,
    )
    crossing_max_bend_deg: float = P(
        75.0, "deg", "ours",
        "traversal: two strand ends are paired through a crossing only when the path bends by "
        "less than this (mBEST pairs by minimal bending; a sharper turn is two ends)",
        gt=0, le=180,
    )
    instance_tracking: bool = P(
        False, "-", "ours",
        "CameraPipeline: the mask is the foreground's strands (through crossings) that lie on the "
        "previous frame's mask and on the colour model, instead of S AND B (for real cameras "
        "with similar cables; off keeps the paper's mask and costs nothing)",
    )
    prompt_hit_widths: float = P(
        1.0, "-", "ours",
        "instance selection: a prompt selects the strands passing within this many rope widths",
        gt=0,
    )
    instance_colour_min: float = P(
        0.5, "-", "ours",
        "instance selection: a prompted strand is kept only when at least this share of its "
        "nodes lies on the prompted colour model S (a prompt near another cable's crossing)",
        ge=0, le=1,
    )
    implausible_area_frac: float = P(
        0.2, "-", "ours",
        "a rope mask covering more than this share of the image is implausible (flagged, warned; "
        "a wrist camera sees at most a few cm of rope width: a few % of the image)",
        gt=0, le=1,
    )
    implausible_tube_ratio: float = P(
        2.5, "-", "ours",
        "a mask whose area exceeds this many times the tube area (trace length x rope width) is "
        "not a rope (a blob, background) and is flagged implausible",
        gt=1,
    )
    instance_tube_margin_px: int = P(
        3, "px", "ours",
        "instance mask: foreground pixels within (rope width + this) / 2 of a kept strand (the "
        "Voronoi width is the inscribed diameter; the margin keeps the boundary pixels)",
        ge=0,
    )
    prompt_hit_margin_px: float = P(
        2.0, "px", "ours",
        "instance selection: a prompt selects a strand within prompt_hit_widths rope widths plus "
        "this (a click on the cable's edge on a thin cable)",
        ge=0,
    )
    instance_prior_min: float = P(
        0.5, "-", "ours",
        "instance tracking: a strand is a candidate when at least this share of its nodes lies on "
        "the previous frame's mask, dilated (a crossing cable passes it only briefly)",
        gt=0, le=1,
    )
    crossing_dir_start_widths: float = P(
        0.5, "-", "ours",
        "traversal: a strand's direction at a crossing is measured from this many rope widths "
        "along it (past the junction's distortion) ...",
        ge=0,
    )
    crossing_dir_start_frac: float = P(
        0.3, "-", "ours",
        "traversal: ... or from this share of the strand's length when that is shorter (a short "
        "strand keeps a usable baseline)",
        ge=0, lt=1,
    )
    crossing_width_ratio_max: float = P(
        1.6, "-", "ours",
        "traversal: two strand ends are paired through a crossing only when their inscribed "
        "widths (twice the median inscribed radius near each end) differ by less than this factor "
        "(width continuity: a thin cable does not continue as a thick one it touches)",
        gt=1,
    )
    crossing_over_from_widths: float = P(
        0.75, "-", "ours",
        "over/under: each pass's depth is sampled from this many rope widths of arc length from "
        "the crossing (outside the other strand, which hides the centre of both) ...",
        ge=0,
    )
    crossing_over_to_widths: float = P(
        2.5, "-", "ours", "over/under: ... to this many widths", gt=0,
    )
    crossing_over_min_m: float = P(
        0.001, "m", "ours",
        "over/under: undecided when the two passes' median depths agree within this (a few "
        "times a D405's depth noise at 20 cm)",
        ge=0,
    )
    blob_core_frac: float = P(
        0.5, "-", "ours",
        "clean-up: a blob-shaped component's core is where the inscribed radius exceeds this share "
        "of its largest one; a thinner rope touching the blob survives outside the core's opening",
        gt=0, lt=1,
    )
    blob_margin_frac: float = P(
        0.5, "-", "ours",
        "clean-up: the blob is removed up to (1 + this) x the core radius from its core (covers "
        "the corners a disc opening rounds off: a right angle leaves 0.41 x the radius)",
        ge=0,
    )
    focal_px_min: float = P(
        10.0, "px", "ours", "perceive: smallest plausible focal length (fx, fy) in pixels", gt=0,
    )
    focal_px_max: float = P(
        1e5, "px", "ours",
        "perceive: largest plausible focal length in pixels (a 1 deg field of view on a 1920 px "
        "sensor is 1.1e5 px)",
        gt=0,
    )
    depth_scale_max_m: float = P(
        1.0, "m", "ours",
        "perceive: largest plausible metres per depth unit (uint16 depth: 0.001 is millimetres)",
        gt=0,
    )
    memory_max_age_s: float = P(
        0.0, "s", "paper",
        "rope memory (the paper's future work): a rope point seen earlier and now out of both "
        "views is kept this long, for the barrier only; 0 = no memory, the paper's behaviour "
        "(try 10 s for the long Blue rope)",
        ge=0,
    )
    memory_clear_m: float = P(
        0.003, "m", "ours",
        "rope memory: a remembered point (on the rope's axis) is forgotten when a camera sees "
        "its place empty: inside the image, no rope pixel, valid depth beyond it by more than "
        "this. A rope there shows its surface about one radius (6 mm) nearer; the table under "
        "a rope that has gone is about one radius farther",
        ge=0,
    )
    sam2_checkpoint: str = P(
        "", "-", "ours",
        "path of a SAM 2 checkpoint (.pt) for segmenter = 'sam2' (empty: none given)",
    )


# --------------------------------------------------------------------------- intent
@dataclass(frozen=True)
class IntentParams:
    """Intent estimation, Algorithm 1 of the paper."""

    r_step_m: float = P(
        0.05, "m", "ours",
        "hysteresis neighbourhood radius: a few centimetres keeps the target on "
        "one strand while allowing it to slide along it between frames",
        gt=0,
    )
    eps_robot_m: float = P(
        0.03, "m", "ours",
        "robot within this L2 distance of the previous target locks the selection",
        ge=0,
    )
    eps_human_m: float = P(
        0.05, "m", "ours",
        "human input within this L2 distance of the previous target also locks it: a "
        "global reselection needs both human and robot to have left (paper text); "
        "r_step-sized so the lock holds while the operator hovers over the strand",
        ge=0,
    )
    pca_k: int = P(
        8, "-", "ours",
        "neighbours for the tangent PCA: 8 coarse points span ~8 cm of rope",
        ge=2,
    )


# --------------------------------------------------------------------------- SA-LB
@dataclass(frozen=True)
class SALBParams:
    """Shared autonomy by linear blending, alpha(d) = 1 / (1 + exp(-c (d/h - r)))."""

    h: float = P(0.6, "m", "paper", "distance scale of the sigmoid", gt=0)
    c: float = P(10.0, "-", "paper", "steepness of the sigmoid", gt=0)
    r: float = P(0.4, "-", "paper", "sigmoid centre as a fraction of h", ge=0)


# --------------------------------------------------------------------------- SA-CBF
@dataclass(frozen=True)
class SACBFParams:
    """Control-barrier-function shared autonomy."""

    zeta_m: float = P(0.02, "m", "paper", "maximum funnel depth below z0", ge=0)
    sigma_m: float = P(0.02, "m", "paper", "radial width of the funnels", gt=0)
    epsilon_m: float = P(0.02, "m", "paper", "safety margin in h = z - z_b - eps", ge=0)
    z0_above_table_m: float = P(
        0.0, "m", "ours",
        "nominal clearance height z0 above the table plane. With zeta = eps the "
        "funnel bottom lets the gripper reach z0 exactly at a rope point",
        ge=0,
    )
    engagement_radius_m: float = P(0.3, "m", "paper", "assistance engages for d < eps_e", gt=0)
    breakaway_speed_m_per_s: float = P(
        0.005, "m/s", "paper", "human speed above which pulling away counts as breakaway",
        ge=0,
    )
    breakaway_gain: float = P(2.0, "-", "paper", "v_des = gain * v_h + v_target on breakaway", ge=0)
    gamma: float = P(100.0, "1/s", "paper", "linear gain of kappa(h) = gamma h + beta h^3", gt=0)
    beta: float = P(20.0, "1/(s m^2)", "paper", "cubic gain of kappa(h)", ge=0)
    v_max_m_per_s: float = P(0.2, "m/s", "paper", "per-axis speed cap |v|_inf <= v_max", gt=0)
    orientation_weight: float = P(0.1, "-", "paper", "scales alpha(d) in the orientation SLERP", ge=0, le=1)
    attraction_dt_s: float = P(
        0.0, "s", "ours",
        "dt in v_target = (x_a - x_r) / dt; 0 means one control period (the paper's "
        "Delta t), which closes the whole gap in one step and dominates 2 v_h on breakaway",
        ge=0,
    )
    handover_s: float = P(
        0.5, "s", "ours",
        "post-grasp ramp of eta from 0 to 1: half a second removes the snap-back "
        "without making the operator wait",
        ge=0,
    )
    x_r_source: str = P(
        "command", "-", "ours",
        "x_r in x_cbf = x_r + v* dt: 'command' integrates from the previous command "
        "(rate limited by the QP box, invariance holds on the commands, no jumps on "
        "re-engagement); 'robot' uses the measured end effector as in the paper's text",
        choices=("command", "robot"),
    )
    funnels: str = P(
        "all", "-", "ours",
        "'all' puts a funnel under every rope point (the paper); 'target' keeps "
        "funnels only within r_step of the selected target",
        choices=("all", "target"),
    )
    solver: str = P(
        "exact", "-", "ours", "QP backend from the solver registry", choices=("exact", "osqp")
    )
    osqp_eps: float = P(
        1e-8, "-", "ours",
        "OSQP eps_abs = eps_rel; its 1e-3 default violates the CBF constraint",
        gt=0,
    )
    infeasible_rel_tol: float = P(
        1e-6, "-", "ours",
        "infeasible QP (h < 0, the needed correction exceeds v_max): the fallback is the command "
        "closest to v_des among those reaching (1 - tol) of the largest correction v_max ||grad h||_1, "
        "so axes with a negligible gradient follow v_des instead of chattering at +-v_max; 1e-6 "
        "gives up at most tol v_max ||grad h||_1 dt of h per step (4e-9 m at v_max = 0.2 m/s, "
        "dt = 10 ms, ||grad h||_1 <= 2.2 for the paper's funnels)",
        gt=0, lt=1,
    )


# --------------------------------------------------------------------------- adaptive arbitration
@dataclass(frozen=True)
class AdaptiveParams:
    """The ``adaptive`` mode: authority alpha from VA (0) to SA-CBF (1), estimated online."""

    window_s: float = P(
        5.0, "s", "ours",
        "sliding window of the proficiency estimates: one approach across the 0.3 m engagement "
        "radius at 0.1 m/s takes 3 s, so the window holds a whole approach and forgets the last but one",
        gt=0,
    )
    prior_struggle: float = P(
        0.3, "-", "ours",
        "struggle score assumed before the window has filled, blended out as it fills: a third of "
        "the way up the struggle ramp, so an unknown operator starts with a little authority and "
        "evidence, not a presumed expertise group, decides the rest",
        ge=0, le=1,
    )
    grasp_radius_m: float = P(
        0.05, "m", "ours",
        "phase 'grasp' (open gripper) within this distance of the target, else 'approach': the "
        "intent's r_step, the neighbourhood the grasp point is chosen in",
        gt=0,
    )
    hesitation_speed_m_per_s: float = P(
        0.01, "m/s", "ours",
        "an approach sample slower than this outside the grasp radius is hesitation: a resting VR "
        "hand drifts 1-3 mm/s, deliberate reaches run at 5-30 cm/s",
        gt=0,
    )
    hesitation_lowpass_s: float = P(
        0.5, "s", "ours",
        "time constant of the low-passed hand velocity that hesitation is judged on: a 0.3 Hz "
        "cut-off averages out tremor (4-12 Hz) and corrective sub-movements (2-5 Hz)",
        gt=0,
    )
    min_path_m: float = P(
        0.02, "m", "ours",
        "approach-path efficiency (distance gained towards the target / path length) is scored only "
        "over at least this much approach path; a shorter window is neutral for it",
        gt=0,
    )
    overshoot_depth_m: float = P(
        0.01, "m", "ours",
        "a depth-overshoot event: the human's hand enters deeper than this below the target point "
        "(about a rope diameter: the gripper would press the rope into the table)",
        gt=0,
    )
    failed_grasp_s: float = P(
        1.5, "s", "ours",
        "a grasp released within this time is a failed grasp (a miss or a slip); lifting and "
        "transporting a rope takes longer",
        ge=0,
    )
    grasp_miss_m: float = P(
        0.03, "m", "ours",
        "closing the gripper farther than this from the target (a seen rope point) is a failed grasp: "
        "half a finger opening plus a rope radius",
        gt=0,
    )
    tremor_lowpass_s: float = P(
        0.05, "s", "ours",
        "time constant of the low-pass whose residual velocity is tremor: a 3 Hz cut-off, above "
        "deliberate reaching (< 2 Hz), below physiological tremor (4-12 Hz)",
        gt=0,
    )
    tremor_jitter_s: float = P(
        0.013, "s", "ours",
        "time constant of the low-pass applied first, 1 / (2 pi 12 Hz): tremor is the 3-12 Hz band of "
        "the hand velocity; above it lie tracker jitter and the finite difference's noise, which grow "
        "with the input rate (the path length of the efficiency uses this velocity too)",
        gt=0,
    )
    tremor_ref_m_per_s: float = P(
        0.03, "m/s", "ours",
        "band-passed tremor RMS scored as full struggle: about 0.6 mm at 8 Hz, a visibly shaking hand",
        gt=0,
    )
    events_ref: int = P(
        3, "-", "ours",
        "depth-overshoot or failed-grasp events in one window scored as full struggle (three safety "
        "stops fail a trial in the paper's protocol)",
        ge=1,
    )
    weight_efficiency: float = P(1.0, "-", "ours", "weight of (1 - approach-path efficiency) in the struggle score; "
                                 "equal weights: no study data to fit them", ge=0)
    weight_hesitation: float = P(1.0, "-", "ours", "weight of the hesitation share in the struggle score", ge=0)
    weight_overshoot: float = P(1.0, "-", "ours", "weight of depth-overshoot events in the struggle score", ge=0)
    weight_failed_grasp: float = P(1.0, "-", "ours", "weight of failed grasps in the struggle score", ge=0)
    weight_tremor: float = P(1.0, "-", "ours", "weight of tremor in the struggle score", ge=0)
    struggle_low: float = P(
        0.2, "-", "ours",
        "struggle score at and below which the operator counts as proficient (alpha target 0); "
        "alpha rises linearly to 1 at struggle_high",
        ge=0, lt=1,
    )
    struggle_high: float = P(0.5, "-", "ours", "struggle score at and above which the operator needs full "
                             "action assistance", gt=0, le=1)
    coverage_ref_m: float = P(
        0.3, "m", "ours",
        "seen rope length (coarse points x voxel) of full coverage: the engagement radius, the "
        "local context SA-CBF acts in",
        gt=0,
    )
    fresh_s: float = P(
        0.3, "s", "ours",
        "rope state this old is fully trusted (three perception periods); trust then falls "
        "linearly to 0 at control.rope_timeout_s",
        ge=0,
    )
    implausible_confidence: float = P(
        0.5, "-", "ours",
        "confidence factor while a camera's mask is flagged implausible (its cloud was not fused; "
        "the other view still stands)",
        ge=0, le=1,
    )
    confidence_low: float = P(
        0.3, "-", "ours",
        "perceptual confidence at and below which action assistance is withheld (visual only); "
        "full authority is allowed from confidence_high",
        ge=0, lt=1,
    )
    confidence_high: float = P(0.7, "-", "ours", "perceptual confidence from which full authority is "
                               "allowed", gt=0, le=1)
    hysteresis: float = P(
        0.1, "-", "ours",
        "alpha's goal moves only when the target leaves a band of this half-width around it (or "
        "reaches alpha_min or alpha_max): estimate noise under a tenth of full authority never "
        "moves the command",
        ge=0, lt=1,
    )
    rate_per_s: float = P(
        0.5, "1/s", "ours",
        "largest |d alpha / dt|: a full swing takes 2 s, slower than a human reaction (0.2-0.5 s), "
        "so a change of authority never feels like a push, yet within one approach (3 s)",
        gt=0,
    )
    alpha_initial: float = P(0.0, "-", "ours", "authority at a session's first step (VA): action assistance "
                             "is earned by the estimates", ge=0, le=1)
    alpha_min: float = P(0.0, "-", "ours", "lowest authority (0 = VA)", ge=0, le=1)
    alpha_max: float = P(1.0, "-", "ours", "highest authority (1 = SA-CBF); alpha_min = alpha_max = 1 "
                         "reproduces SA-CBF", ge=0, le=1)


# --------------------------------------------------------------------------- control
@dataclass(frozen=True)
class ControlParams:
    """Rates and watchdogs of the control loop."""

    control_rate_hz: float = P(100.0, "Hz", "paper", "assistance step rate per arm", gt=0)
    vr_rate_hz: float = P(90.0, "Hz", "paper", "VR controller input rate", gt=0)
    human_input_timeout_s: float = P(
        0.1, "s", "ours", "human input older than this: hold the last safe pose",
        gt=0,
    )
    rope_timeout_s: float = P(
        1.0, "s", "paper", "rope state older than this: assistance off (PT) with a flag",
        gt=0,
    )
    max_angular_speed_rad_s: float = P(
        1.0, "rad/s", "ours",
        "orientation rate limit while a command catches up after a mode or assistance switch, "
        "and on SA-CBF's own orientation SLERP (flag turn_limited; like v_max for the position; "
        "the paper's 10 % per step of a 90 deg gap would be 16 rad/s): a 90 deg gap closes in 1.6 s, about the time the "
        "position needs across the 0.3 m engagement radius at 0.2 m/s, and well under a Franka "
        "Panda's 2.5 rad/s Cartesian rotation limit",
        gt=0,
    )


# --------------------------------------------------------------------------- workspace
@dataclass(frozen=True)
class Workspace:
    """The box every command is clamped into (task frame ``world``, z up)."""

    table_height_m: float = P(0.0, "m", "ours", "height of the table plane z = table_height")
    x_min_m: float = P(-0.2, "m", "ours", "workspace box, a 1.2 x 1.2 m table reach")
    x_max_m: float = P(1.0, "m", "ours", "workspace box")
    y_min_m: float = P(-0.6, "m", "ours", "workspace box")
    y_max_m: float = P(0.6, "m", "ours", "workspace box")
    z_max_m: float = P(0.8, "m", "ours", "workspace box top above the table plane", gt=0)
    min_height_above_table_m: float = P(
        0.0, "m", "ours", "commands never go below table_height + this",
        ge=0,
    )


# --------------------------------------------------------------------------- study
@dataclass(frozen=True)
class StudyParams:
    """The user-study protocol (paper: 'Task and Procedure')."""

    time_limit_s: float = P(180.0, "s", "paper", "a trial fails past this time", gt=0)
    safety_stops_for_failure: int = P(3, "-", "paper", "this many safety stops fail a trial", ge=1)
    modes: tuple[str, ...] = P(
        ("PT", "VA", "SA-LB", "SA-CBF"), "-", "paper", "the four control conditions, PT the reference"
    )
    ropes: tuple[str, ...] = P(
        ("Green", "Blue", "Red", "Orange"), "-", "paper", "the ropes of the study, in the paper's order"
    )
    alpha: float = P(0.05, "-", "paper", "family-wise significance level (Holm)", gt=0, lt=1)


# --------------------------------------------------------------------------- in-silico study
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
    tail_grasp_fraction: float = P(
        0.8, "-", "ours", "the operator grasps the over-strand's free tail this far along it from the crossing",
        gt=0, lt=1,
    )
    tail_grasp_max_m: float = P(
        0.12, "m", "ours", "... but at most this far from the crossing (a long tail is taken near it)", gt=0,
    )
    carry_margin_m: float = P(0.05, "m", "ours", "the strand is carried this far past the under-strand", ge=0)
    carry_max_m: float = P(0.3, "m", "ours", "longest carry of one move", gt=0)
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


# --------------------------------------------------------------------------- synthetic scenes
@dataclass(frozen=True)
class SimParams:
    """Synthetic RGB-D scenes and simulated sensors."""

    width_px: int = P(640, "px", "ours", "rendered image width", ge=1)
    height_px: int = P(360, "px", "ours", "rendered image height", ge=1)
    hfov_deg: float = P(87.0, "deg", "ours", "horizontal field of view (RealSense D435-class)", gt=0, lt=180)
    depth_noise_m: float = P(
        0.001, "m", "ours",
        "depth noise std at 1 m, growing with z^2 as for active stereo",
        ge=0,
    )
    depth_dropout_edge: float = P(
        0.3, "-", "ours", "probability a depth pixel on an object edge is invalid (0)",
        ge=0, le=1,
    )
    depth_scale_m: float = P(0.001, "m", "ours", "uint16 depth unit (16UC1 millimetres)", gt=0)
    seed: int = P(0, "-", "ours", "default seed of scene generators", ge=0)
    visible_length_m: float = P(
        0.8, "m", "ours",
        "modelled rope piece lying in the cameras' table area; the rest of the 2-4 m rope is "
        "assumed out of view or coiled away",
        gt=0,
    )
    centreline_spacing_m: float = P(
        0.0015, "m", "ours", "largest centreline sample spacing (< r/3, so the swept spheres form a smooth tube)",
        gt=0,
    )
    max_yaw_deg: float = P(
        25.0, "deg", "ours", "rope chord yaw drawn uniformly within +-this of the y (left-right) axis",
        ge=0,
    )
    knot_lift_diameters: float = P(
        1.1, "-", "ours", "upper strand at a knot crossing raised by this many diameters (tubes clear)",
        ge=0,
    )
    knot_min_length_diameters: float = P(
        60.0, "-", "ours",
        "shortest knotted piece, in rope diameters: a tighter trefoil makes the lift bumps of "
        "neighbouring crossings merge (fails from ~51 d in a seed sweep; 0.8 m is 63-70 d)",
        gt=0,
    )
    knot_bump_sigma_diameters: float = P(
        2.0, "-", "ours", "std of the Gaussian lift bump along the upper strand, in diameters",
        gt=0,
    )
    table_size_m: float = P(1.6, "m", "ours", "side of the square textured table around the rope", gt=0)
    table_texel_m: float = P(0.003, "m", "ours", "table texture resolution (bilinear sampled)", gt=0)
    floor_drop_m: float = P(0.75, "m", "ours", "floor plane this far below the table top", ge=0)
    distractor_clearance_m: float = P(
        0.06, "m", "ours",
        "distractor footprint keeps this xy distance to the rope centreline (no overlap, and "
        "no occlusion of the rope in the top-down wrist views)",
        ge=0,
    )
    distractor_region_m: float = P(
        0.15, "m", "ours", "distractors are placed within the rope's xy bounding box grown by this",
        ge=0,
    )
    wrist_camera_height_m: float = P(
        0.40, "m", "ours", "default wrist-camera optical centre height above the table",
        gt=0,
    )
    hand_eye_x_m: float = P(0.05, "m", "ours", "wrist camera offset from the EE (TCP) along EE x")
    hand_eye_y_m: float = P(0.0, "m", "ours", "wrist camera offset from the EE along EE y")
    hand_eye_z_m: float = P(
        -0.06, "m", "ours", "wrist camera offset along EE z (approach axis); negative = behind the fingertips"
    )
    ee_view_overlap_m: float = P(
        0.06, "m", "ours",
        "default wrist views: each camera's short image side reaches this far past the rope's "
        "middle, so each sees only its half of the rope (plus this overlap)",
    )
    main_camera_back_m: float = P(
        0.6, "m", "ours", "fixed main camera this far beyond the rope centre along +x, facing the robots"
    )
    main_camera_height_m: float = P(0.75, "m", "ours", "fixed main camera height above the table", gt=0)
    ambient: float = P(0.35, "-", "ours", "ambient share of the Lambertian shading (rest is diffuse)", ge=0, le=1)
    colour_noise_std: float = P(3.0, "DN", "ours", "per-pixel RGB noise std in 0-255 levels", ge=0)
    rgb_blur_sigma_px: float = P(0.6, "px", "ours", "Gaussian optical blur of the RGB image (0 = none)", ge=0)
    depth_edge_jump_m: float = P(
        0.004, "m", "ours", "a pixel whose 3x3 depth range exceeds this is a depth edge (dropouts)",
        gt=0,
    )
    depth_min_m: float = P(0.07, "m", "ours", "closer depth is invalid (D405-class minimum range)", gt=0)
    depth_max_m: float = P(3.0, "m", "ours", "farther depth is invalid", gt=0)
    visibility_tol_radii: float = P(
        1.0, "-", "ours",
        "a centreline sample is visible when the z-buffer at its pixel is no nearer than its tube "
        "surface minus this many radii",
        ge=0,
    )
    light_azimuth_deg: float = P(150.0, "deg", "ours", "azimuth of the directional light (from +x)")
    light_elevation_deg: float = P(65.0, "deg", "ours", "elevation of the directional light above the table", gt=0, le=90)
    braid_amplitude: float = P(
        0.06, "-", "ours", "relative brightness modulation of the rope's helical braid pattern",
        ge=0, le=1,
    )
    braid_pitch_diameters: float = P(3.0, "-", "ours", "braid lay length in rope diameters", gt=0)
    shadow_strength: float = P(
        0.35, "-", "ours", "darkening of the table right under the rope and distractors (contact shadow)",
        ge=0, le=1,
    )
    shadow_blur_m: float = P(0.004, "m", "ours", "softness (Gaussian std) of the contact shadows", ge=0)
    rope_sphere_spacing_radii: float = P(
        0.5, "-", "ours",
        "rendered tube = spheres every <= this many radii along the centreline (surface ripple "
        "r - sqrt(r^2 - (0.25 r)^2) = 0.03 r, below the depth noise)",
        gt=0,
    )


# --------------------------------------------------------------------------- elastica
@dataclass(frozen=True)
class ElasticaParams:
    """Heavy-elastica cantilever calibration (paper: 'DLO Specifications')."""

    g_m_per_s2: float = P(9.80665, "m/s^2", "ours", "standard gravity", gt=0)
    k_min: float = P(1e-3, "-", "ours", "smallest K of the lookup table (nearly straight)", gt=0)
    k_max: float = P(1e4, "-", "ours", "largest K of the lookup table (nearly vertical)", gt=0)
    k_count: int = P(200, "-", "ours", "log-spaced K samples in the table", ge=2)
    bvp_tol: float = P(
        1e-6, "-", "ours",
        "solve_bvp residual tolerance on the scaled state (all components O(1)): "
        "b/L to ~1e-7 relative vs shooting and a 200-K table in ~1.3 s; 1e-9 gives 1e-11 at 10x the cost",
        gt=0,
    )
    bvp_max_nodes: int = P(20000, "-", "ours", "solve_bvp mesh limit (the K=1e4 clamp layer needs a few hundred)", ge=1)
    bvp_presplit: float = P(
        0.7, "-", "ours",
        "continuation splits intervals whose rms residual exceeded this fraction of bvp_tol "
        "before the next K: one Newton solve per K instead of two at large K (~25% faster build)",
        gt=0, le=1,
    )
    guess_nodes: int = P(
        161, "-", "ours", "s mesh (clustered at the clamp, s = t^2) of the stored initial guesses",
        ge=2,
    )
    continuation_per_decade: int = P(
        8, "-", "ours", "continuation steps per decade of K when solving one K from scratch",
        ge=1,
    )
    shoot_rtol: float = P(1e-12, "-", "ours", "solve_ivp rtol (atol 1e-2 x) of the shooting method", gt=0)
    inverse_rtol: float = P(
        1e-10, "-", "ours", "Newton refinement of the inverse stops when the log K step is below this",
        gt=0,
    )
    inverse_max_iter: int = P(
        8, "-", "ours", "Newton steps of the inverse (each one BVP solve; 2-3 usually suffice)",
        ge=1,
    )
    warn_k_small: float = P(
        0.5, "-", "ours",
        "warn below this K: 1 - b/L < 2.2e-3 (b/L = 1 - K^2/112 to 1%), so a 1 mm error in "
        "b_proj at L_free = 0.5 m moves EI by ~50%",
        gt=0,
    )
    warn_k_large: float = P(
        1000.0, "-", "ours",
        "warn above this K: b/L < 0.046 (b/L ~ sqrt(2/K) to 3%), the rope hangs nearly vertically",
        gt=0,
    )
    length_min_m: float = P(
        0.01, "m", "ours", "calibrate refuses ropes shorter than this (a cantilever test needs a few cm)",
        gt=0,
    )
    length_max_m: float = P(
        100.0, "m", "ours", "calibrate refuses ropes longer than this (a bench test; 1e300 m is a typo)", gt=0,
    )
    mass_min_kg: float = P(1e-5, "kg", "ours", "calibrate refuses rope masses below this (10 mg)", gt=0)
    mass_max_kg: float = P(1000.0, "kg", "ours", "calibrate refuses rope masses above this", gt=0)
    lambda_min_kg_per_m: float = P(
        1e-5, "kg/m", "ours",
        "linear density bounds of a DLO: sewing thread ~1e-4 kg/m, heavy cable ~10 kg/m", gt=0,
    )
    lambda_max_kg_per_m: float = P(
        100.0, "kg/m", "ours", "upper linear density bound of calibrate and predict", gt=0,
    )


# --------------------------------------------------------------------------- replay (logged trials)
@dataclass(frozen=True)
class ReplayParams:
    """Replay of logged trials (ROS 1 / ROS 2 bags, MCAP)."""

    tf_max_gap_s: float = P(
        0.5, "s", "ours", "TF samples further apart than this are not interpolated across",
        gt=0,
    )
    workers: int = P(1, "-", "ours", "default number of worker processes for batch replay", ge=1)
    perception_workers: int = P(
        1, "-", "ours",
        "default processes that decode and perceive one trial's frames (one camera each; 1 = in "
        "the replay process); outputs are byte-identical for any number",
        ge=1,
    )
    perception_readahead_frames: int = P(
        4, "frames", "ours",
        "frames per perception worker sent ahead of the event loop (keeps both cameras' workers "
        "busy while assistance runs; each is one encoded colour + depth image in memory)",
        ge=1,
    )
    cache_max_mb: float = P(
        2048.0, "MB", "ours",
        "size limit of the perception cache folder: after a write, the least recently used "
        "entries beyond it are removed (0 = no limit)",
        ge=0,
    )
    scene_rate_hz: float = P(
        10.0, "Hz", "ours",
        "rate of ghost-target SceneUpdates in the output MCAP: the perception rate, enough "
        "for viewing without one update per 90 Hz input",
        gt=0,
    )
    barrier_mesh_rate_hz: float = P(
        2.0, "Hz", "ours",
        "the barrier surface mesh (~1.5k vertices) is refreshed at most this often: it "
        "changes little between rope updates and dominates the output size",
        gt=0,
    )
    barrier_mesh_step_m: float = P(
        0.01, "m", "ours", "grid spacing of the barrier mesh: half the funnel width sigma",
        gt=0,
    )
    barrier_mesh_margin_m: float = P(
        0.06, "m", "ours", "the mesh covers the rope's xy bounding box plus this (3 sigma)",
        ge=0,
    )
    engaged_gap_max_s: float = P(
        0.1, "s", "ours",
        "an input interval counts towards time engaged for at most this long "
        "(the human-input timeout), so a logging gap adds nothing",
        gt=0,
    )
    record_width_px: int = P(
        320, "px", "ours",
        "image width of `sim record` trials: a quarter of the pixels of 640x360 keeps the "
        "bundled sample under 5 MB and replay fast",
        ge=1,
    )
    record_height_px: int = P(180, "px", "ours", "image height of `sim record` trials (16:9)", ge=1)
    record_jpeg_quality: int = P(
        90, "-", "ours",
        "JPEG quality of recorded colour (CompressedImage): ~10 kB per 320x180 frame; "
        "PNG of the textured table is 10x larger",
        ge=0, le=100,
    )
    record_duration_s: float = P(
        4.0, "s", "ours", "default length of a `sim record` trial: approach, grasp and lift",
        gt=0,
    )
    record_hand_noise_m: float = P(
        0.0005, "m", "ours",
        "std of the scripted operator's hand tremor added to each VR sample (seeded)",
        ge=0,
    )
    stamp_max_offset_s: float = P(
        5.0, "s", "ours",
        "a header stamp further than this outside the log's time range is unusable and the "
        "receive time is used (a warning); sensor latency is milliseconds, clock offsets hours",
        gt=0,
    )
    stale_temp_age_s: float = P(
        3600.0, "s", "ours",
        "a batch removes its temporaries older than this at start (any age while it holds the "
        "output folder's lock); a live trial's temporary is seconds old",
        ge=0,
    )
    images_jpeg_quality: int = P(
        80, "-", "ours",
        "JPEG quality of the colour frames `replay --images` adds to the output MCAP (enough to "
        "judge the segmentation in Foxglove at a fraction of the raw size)",
        ge=0, le=100,
    )


# --------------------------------------------------------------------------- online runner
@dataclass(frozen=True)
class OnlineParams:
    """The live runner and its Foxglove server."""

    foxglove_host: str = P("127.0.0.1", "-", "ours", "bind address of the live Foxglove server")
    foxglove_port: int = P(8765, "-", "ours", "port of the live Foxglove server (Foxglove's default)", ge=0, le=65535)
    session_dir: str = P(
        "sessions", "-", "ours",
        "`assistdlo online` records every session here (relative to the working directory) "
        "unless --record names a file or --no-record is given, so no session is lost",
    )
    session_format: str = P(
        "mcap", "-", "ours", "log format of those automatic recordings (the replay topic map)",
        choices=("mcap", "bag"),
    )
    record_flush_s: float = P(
        0.5, "s", "ours",
        "an MCAP recording ends a chunk and hands it to the OS at least this often, so a killed "
        "session loses at most this much (plus the queue); 5 Hz of small chunks costs little",
        gt=0, le=60,
    )
    camera_rate_hz: float = P(
        10.0, "Hz", "ours",
        "frame rate of each simulated camera: perception's rate (10 Hz), so no frame is rendered "
        "only to be dropped",
        gt=0,
    )
    ros_frame_wait_s: float = P(
        0.5, "s", "ours",
        "ROS node: a colour image waits this long for its depth partner and camera transform",
        ge=0,
    )
    ros_wait_for_input_s: float = P(
        10.0, "s", "ours", "ROS node: wait this long for the first human input before starting",
        ge=0,
    )
    ros_master_timeout_s: float = P(
        3.0, "s", "ours",
        "ROS node: the master at ROS_MASTER_URI must answer within this long, or the node stops "
        "with an error instead of rospy waiting for it forever (a loopback master answers in ms)",
        gt=0,
    )
    perception_workers: str = P(
        "process", "-", "ours",
        "real-time perception runs in one child process per camera ('process': no GIL shared with "
        "control, frames through shared memory; measured here: 962/1000 ticks and p99 period error "
        "17 ms) or worker thread ('thread': the control thread waits for the GIL, 266/400 ticks)",
        choices=("process", "thread"),
    )
    live_pose_rate_hz: float = P(
        30.0, "Hz", "ours", "live Foxglove view: commanded/human poses and status per second",
        gt=0,
    )
    gil_switch_interval_s: float = P(
        0.0001, "s", "ours",
        "Python thread switch interval while the real-time loop runs: each time the control thread "
        "gets the GIL back it waits up to this long for a perception thread (Python's default "
        "5 ms; 0.1 ms cut the tick-work p99 from 78 to 25 ms here against 0.5 ms)",
        gt=0,
    )
    sim_perception_latency_s: float = P(
        0.05, "s", "ours",
        "simulated-time mode: a frame's perception result is applied this long after its stamp "
        "(about half the measured CPU pipeline time)",
        ge=0,
    )
    sim_width_px: int = P(640, "px", "ours", "simulator render width (tests use 320)", ge=1)
    sim_height_px: int = P(360, "px", "ours", "simulator render height (tests use 180)", ge=1)
    main_camera_rate_hz: float = P(
        2.0, "Hz", "ours",
        "frame rate of the simulated main camera in real time: it only feeds the live view (not "
        "perceived), so its renders are kept off the wrist cameras' CPU budget",
        gt=0,
    )
    sim_render_samples: int = P(
        0, "-", "ours",
        "multisample anti-aliasing samples of the offscreen renderer: MuJoCo's default 4 cost "
        "52 ms of CPU per 640x360 RGB-D frame with osmesa here, 0 costs 20 ms",
        ge=0,
    )
    spin_s: float = P(
        0.001, "s", "ours",
        "real-time loop: sleep until this long before each tick's deadline, then busy-wait on "
        "perf_counter (an OS sleep wakes up to ~1 ms late on a loaded machine)",
        ge=0,
    )
    worker_nice: int = P(
        5, "-", "ours",
        "niceness added to the real-time camera drivers and perception workers so the control "
        "loop wins the CPU when both are runnable (starved, its physics catch-up ran 5x slower "
        "than its CPU time and it never caught up)",
        ge=0, le=19,
    )
    worker_policy: str = P(
        "idle", "-", "ours",
        "Linux scheduling policy of the camera drivers and perception workers: 'normal' "
        "(SCHED_OTHER plus worker_nice), 'batch' (SCHED_BATCH) or 'idle' (SCHED_IDLE: they run only "
        "on CPU time the control loop leaves, and a waking control thread preempts them at once; "
        "measured here: period error p99 0.7-1.4 ms over 30 s, against 7.5 ms over 20 s with 'normal'). On a "
        "machine loaded by other jobs, idle workers starve first: perception slows, the rope goes "
        "stale and the modes fall back to the human's command (flagged), never the control loop. "
        "Perception threads (perception_workers = 'thread') use 'batch' instead of 'idle': a "
        "starved idle thread holding the GIL would stall the loop",
        choices=("normal", "batch", "idle"),
    )
    control_rt_priority: int = P(
        0, "-", "ours",
        "SCHED_FIFO priority (1-99) of the real-time control thread, as robot controllers run; "
        "0 keeps normal scheduling. Needs CAP_SYS_NICE or `ulimit -r`; refused -> normal",
        ge=0, le=99,
    )
    sim_fovy_deg: float = P(
        56.0, "deg", "ours", "vertical field of view of the simulated cameras: 87 deg horizontal at 16:9",
        gt=0, lt=180,
    )
    sim_timestep_s: float = P(
        0.005, "s", "ours",
        "MuJoCo physics step: 2 steps per 100 Hz control period; stable with the armature below "
        "and ~0.1 s of CPU per simulated second",
        gt=0,
    )
    sim_rope_length_m: float = P(
        0.9, "m", "ours",
        "simulated rope length: a manipulable piece of the 2.2-3.9 m study ropes that fits the "
        "wrist cameras' view",
        gt=0,
    )
    sim_rope_segments: int = P(
        24, "-", "ours", "capsules of the simulated rope (3.75 cm each: three rope diameters)",
        ge=1,
    )
    sim_rope_centre_x_m: float = P(0.45, "m", "ours", "rope centre on the table, x (the scene centre)")
    sim_rope_centre_y_m: float = P(0.0, "m", "ours", "rope centre on the table, y")
    sim_rope_damping: float = P(
        0.002, "N m s/rad", "ours", "ball-joint damping: settles bending oscillations in ~0.1 s",
        ge=0,
    )
    sim_rope_armature: float = P(
        1e-4, "kg m^2", "ours",
        "ball-joint armature: keeps k = EI/l stable at the 2 ms step (tiny capsule inertia otherwise)",
        ge=0,
    )
    sim_rope_friction: float = P(0.8, "-", "ours", "sliding friction of rope and table (cotton on wood)", ge=0)
    sim_gripper_start_height_m: float = P(
        0.35, "m", "ours", "initial TCP height above the table: both wrist cameras see the rope",
        gt=0,
    )
    sim_gripper_open_m: float = P(0.08, "m", "ours", "finger opening of the simulated gripper", gt=0)
    sim_finger_gap_m: float = P(
        0.004, "m", "ours", "gap left between the simulated fingers when closing on nothing",
        ge=0,
    )
    sim_curl_deg: float = P(
        15.0, "deg", "ours",
        "amplitude of the rope's set S-curl (turning per full curvature period): a rope "
        "that was coiled never lies straight",
    )
    sim_settle_s: float = P(
        0.5, "s", "ours", "physics run before the session starts so the rope rests on the table",
        ge=0,
    )
    sim_wrist_camera_height_m: float = P(
        0.16, "m", "ours", "wrist camera above the TCP along the approach axis (hand-eye offset)"
    )
    sim_wrist_camera_offset_m: float = P(
        0.08, "m", "ours",
        "wrist camera offset from the approach axis along the gripper's x axis (out of the "
        "fingers' plane); it is tilted to look at the TCP over the palm",
    )
    sim_grasp_radius_m: float = P(
        0.025, "m", "ours",
        "closing the gripper grasps the nearest rope segment when its centre is within this "
        "distance of the TCP (about half the finger opening)",
        gt=0,
    )
    operator_speed_m_per_s: float = P(
        0.12, "m/s", "ours", "scripted operator's hand speed between waypoints (calm VR motion)",
        gt=0,
    )
    operator_hover_m: float = P(
        0.08, "m", "ours", "scripted operator: hover height above the rope before descending",
        ge=0,
    )
    operator_lift_m: float = P(0.15, "m", "ours", "scripted operator: lift after the grasp", ge=0)
    operator_reach_tol_m: float = P(
        0.012, "m", "ours", "scripted operator closes once the TCP is this close to the rope (1 diameter)",
        gt=0,
    )
    operator_settle_timeout_s: float = P(
        1.5, "s", "ours", "scripted operator closes anyway after waiting this long at the bottom",
        ge=0,
    )
    operator_expert_noise_m: float = P(
        0.001, "m", "ours", "expert hand tremor (std of a smoothed random walk)",
        ge=0,
    )
    operator_naive_noise_m: float = P(0.004, "m", "ours", "naive hand tremor (std)", ge=0)
    operator_naive_hesitation_s: float = P(
        0.6, "s", "ours", "naive operator pauses this long before descending and before closing",
        ge=0,
    )
    operator_naive_depth_error_m: float = P(
        -0.015, "m", "ours",
        "naive depth misestimate from the 2D feed: aims this far below the rope (into the table)",
    )
    judge_lift_m: float = P(
        0.03, "m", "ours",
        "scripted operator's judgement of success: every arm holds a rope segment at least this far "
        "above where it rested (the lift of the task, clear of the table)",
        gt=0,
    )
    judge_hold_s: float = P(
        1.0, "s", "ours",
        "... for this long; the success is stamped when the lift began (a judgement after the fact)",
        ge=0,
    )
    teleop_cmd_vel_topic: str = P(
        "/cmd_vel", "-", "ours", "Foxglove teleop: geometry_msgs/Twist topic (the Teleop panel's default)",
    )
    teleop_speed_scale: float = P(
        1.0, "-", "ours",
        "Foxglove teleop: hand velocity = scale x Twist linear (m/s); every axis is then clamped to "
        "sa_cbf.v_max_m_per_s",
        gt=0,
    )
    teleop_twist_timeout_s: float = P(
        0.25, "s", "ours",
        "Foxglove teleop: a Twist moves the hand until the next one or this long after it arrived "
        "(a silent input holds the hand; set the Teleop panel's publish rate above 1 / this)",
        gt=0,
    )
    teleop_joy_speed_m_per_s: float = P(
        0.1, "m/s", "ours", "Foxglove teleop: hand speed per axis at full gamepad stick deflection", gt=0,
    )
    teleop_yaw_rate_rad_s: float = P(
        0.5, "rad/s", "ours", "Foxglove teleop: hand yaw rate at full stick / Twist angular.z = 1", gt=0,
    )
    teleop_hover_m: float = P(
        0.05, "m", "ours",
        "Foxglove teleop: a PoseStamped/PointStamped from the 3D panel moves the hand this far above "
        "the point (at v_max)",
        ge=0,
    )
    teleop_joy_axis_x: int = P(1, "-", "ours", "sensor_msgs/Joy axis of hand +x (left stick up, ROS joy sign)", ge=0)
    teleop_joy_axis_y: int = P(0, "-", "ours", "Joy axis of hand +y (left stick left)", ge=0)
    teleop_joy_axis_z: int = P(3, "-", "ours", "Joy axis of hand +z (right stick up)", ge=0)
    teleop_joy_axis_yaw: int = P(2, "-", "ours", "Joy axis of hand yaw (right stick left = +yaw)", ge=0)
    teleop_joy_button_gripper: int = P(0, "-", "ours", "Joy button toggling the gripper (A)", ge=0)
    teleop_joy_button_arm: int = P(1, "-", "ours", "Joy button switching the driven arm (B)", ge=0)
    teleop_joy_button_mode: int = P(3, "-", "ours", "Joy button cycling the assistance mode (Y)", ge=0)
    teleop_joy_button_deadman: int = P(
        4, "-", "ours", "Joy button held as the dead-man switch with --ros (LB)", ge=0,
    )
    teleop_deadman_rate_hz: float = P(
        10.0, "Hz", "ours",
        "with --ros, Foxglove input counts only while a held dead-man button or a keep-alive "
        "(/teleop/keepalive) arrives at least this often; otherwise the arms hold",
        gt=0,
    )
    teleop_keyboard_speed_m_per_s: float = P(
        0.05, "m/s", "ours", "--input keyboard: hand speed while a movement key repeats", gt=0,
    )


# --------------------------------------------------------------------------- study analysis
@dataclass(frozen=True)
class AnalysisParams:
    """Statistical models of the study analysis."""

    ci_level: float = P(0.95, "-", "ours", "confidence level of plotted intervals", gt=0, lt=1)
    separation_abs_coef: float = P(
        10.0, "-", "ours", "a GEE logit coefficient beyond this flags (quasi-)separation",
        gt=0,
    )
    gee_ddof_scale: int = P(
        0, "-", "ours",
        "degrees of freedom removed when GEE estimates the scale and the exchangeable "
        "correlation; 0 is geepack's moment estimator (statsmodels' default is the "
        "number of coefficients), so our GEE matches the R reference",
        ge=0,
    )
    star_1: float = P(0.05, "-", "paper", "p below this earns one star (*)", gt=0, lt=1)
    star_2: float = P(0.01, "-", "paper", "p below this earns two stars (**)", gt=0, lt=1)
    star_3: float = P(0.001, "-", "paper", "p below this earns three stars (***)", gt=0, lt=1)
    gee_stars_cov: str = P(
        "bias_reduced", "-", "ours",
        "GEE covariance behind the stars: with 22 clusters the robust sandwich is "
        "anti-conservative, the Mancl-DeRouen bias-reduced one less so",
        choices=("bias_reduced", "robust"),
    )
    lmm_optimizers: tuple[str, ...] = P(
        ("bfgs", "cg"), "-", "ours",
        "MixedLM is fitted with each optimizer and the highest REML llf kept: one "
        "optimizer can stop short without failing (NOTES.md); lbfgs often hits a "
        "singular matrix here, bfgs and cg are the fastest that reach the optimum",
    )
    lmm_fallback_optimizers: tuple[str, ...] = P(
        ("powell", "nm"), "-", "ours",
        "also tried when no optimizer above converged or their REML llfs disagree",
    )
    lmm_llf_tol: float = P(
        1e-4, "-", "ours", "REML llfs closer than this count as the same optimum",
        gt=0,
    )
    firth_max_iter: int = P(100, "-", "ours", "Newton iterations of the Firth logistic fit", ge=1)
    firth_tol: float = P(1e-10, "-", "ours", "Firth fit stops when the max |step| is below this", gt=0)
    reconstruction_seed: int = P(
        20240, "-", "ours", "seed of the latent model behind the bundled study reconstruction",
        ge=0,
    )
    small_sample: bool = P(
        True, "-", "ours",
        "stars and CIs use t / F reference distributions on (clusters - 1) df with the "
        "bias-reduced GEE covariance (LMM: REML covariance); the asymptotic z / chi-square "
        "p-values are reported beside them",
    )
    min_clusters_for_stars: int = P(
        6, "-", "ours",
        "a contrast family fitted on fewer participants than this gets no stars, only a note",
        ge=2,
    )
    bootstrap_reps: int = P(
        2000, "-", "ours", "cluster (participant) bootstrap resamples behind the figures' intervals",
        ge=100,
    )
    bootstrap_seed: int = P(0, "-", "ours", "seed of the cluster bootstrap", ge=0)


# --------------------------------------------------------------------------- all of it
@dataclass(frozen=True)
class Params:
    """All parameters. Build with :func:`load_params`; every field has a default."""

    perception: PerceptionParams = field(default_factory=PerceptionParams)
    intent: IntentParams = field(default_factory=IntentParams)
    sa_lb: SALBParams = field(default_factory=SALBParams)
    sa_cbf: SACBFParams = field(default_factory=SACBFParams)
    adaptive: AdaptiveParams = field(default_factory=AdaptiveParams)
    control: ControlParams = field(default_factory=ControlParams)
    workspace: Workspace = field(default_factory=Workspace)
    study: StudyParams = field(default_factory=StudyParams)
    insilico: InsilicoParams = field(default_factory=InsilicoParams)
    sim: SimParams = field(default_factory=SimParams)
    elastica: ElasticaParams = field(default_factory=ElasticaParams)
    replay: ReplayParams = field(default_factory=ReplayParams)
    online: OnlineParams = field(default_factory=OnlineParams)
    analysis: AnalysisParams = field(default_factory=AnalysisParams)

    def replace(self, **sections: Any) -> Params:
        """Return a copy with whole sections or ``{"section": {"field": value}}`` replaced."""
        return _apply(self, sections, origin="replace()")

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Nested plain dict (tuples as lists), e.g. for TOML or JSON output."""
        out: dict[str, dict[str, Any]] = {}
        for sec in fields(self):
            obj = getattr(self, sec.name)
            out[sec.name] = {
                f.name: list(v) if isinstance(v := getattr(obj, f.name), tuple) else v
                for f in fields(obj)
            }
        return out


_SECTIONS = {f.name: f for f in fields(Params)}


def _coerce(section: str, obj_type: type, fld: dataclasses.Field, value: Any, origin: str) -> Any:
    where = f"{origin}: [{section}] {fld.name}"
    hint = get_type_hints(obj_type)[fld.name]
    if get_origin(hint) is tuple:
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{where} must be a list of strings, got {value!r}")
        return tuple(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        _check_range(where, fld, value)
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        try:
            number = float(value)
        except OverflowError:  # an integer beyond the float range
            number = math.inf
        if not math.isfinite(number):
            raise ConfigError(f"{where} must be finite, got {value!r:.40}")
        _check_range(where, fld, number)
        return number
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string, got {value!r}")
        _check_range(where, fld, value)
        return value
    raise ConfigError(f"{where}: unsupported parameter type {hint!r}")  # pragma: no cover


def _check_section(section: str, obj: Any, origin: str) -> None:
    """Check every field of a section object (type, choices and range) as if it came from ``origin``."""
    for f in fields(obj):
        _coerce(section, type(obj), f, getattr(obj, f.name), origin)


@functools.lru_cache(maxsize=1)
def _check_defaults() -> None:
    """The defaults must satisfy their own declared ranges (a wrong default is our bug)."""
    defaults = Params()
    for sec in fields(defaults):
        _check_section(sec.name, getattr(defaults, sec.name), "defaults (assistdlo/params.py)")
    _check_order(defaults, {sec.name for sec in fields(defaults)}, "defaults (assistdlo/params.py)")


# Pairs of fields of one section whose values must be strictly ordered (lower < upper).
_ORDERED = (
    ("perception", "depth_min_m", "depth_max_m"),
    ("perception", "focal_px_min", "focal_px_max"),
    ("workspace", "x_min_m", "x_max_m"),
    ("workspace", "y_min_m", "y_max_m"),
    ("workspace", "min_height_above_table_m", "z_max_m"),
    ("sim", "depth_min_m", "depth_max_m"),
    ("elastica", "k_min", "k_max"),
    ("elastica", "length_min_m", "length_max_m"),
    ("elastica", "mass_min_kg", "mass_max_kg"),
    ("elastica", "lambda_min_kg_per_m", "lambda_max_kg_per_m"),
    ("adaptive", "struggle_low", "struggle_high"),
    ("adaptive", "confidence_low", "confidence_high"),
    ("elastica", "warn_k_small", "warn_k_large"),
    ("analysis", "star_3", "star_2"),
    ("analysis", "star_2", "star_1"),
)


def _check_order(params: Params, sections: set[str], origin: str) -> None:
    """Fields that bound an interval must stay ordered (e.g. the workspace box)."""
    for sec, lower, upper in _ORDERED:
        if sec not in sections:
            continue
        obj = getattr(params, sec)
        lo, hi = getattr(obj, lower), getattr(obj, upper)
        if not lo < hi:
            raise ConfigError(f"{origin}: [{sec}] {lower} = {lo!r} must be less than {upper} = {hi!r}")


def _apply(base: Params, overrides: dict[str, Any], origin: str) -> Params:
    new_sections: dict[str, Any] = {}
    for sec_name, sec_value in overrides.items():
        if sec_name not in _SECTIONS:
            raise ConfigError(
                f"{origin}: unknown section [{sec_name}]; valid sections are "
                f"{format_choices(_SECTIONS)}"
            )
        current = getattr(base, sec_name)
        sec_type = type(current)
        if isinstance(sec_value, sec_type):
            _check_section(sec_name, sec_value, origin)
            new_sections[sec_name] = sec_value
            continue
        if not isinstance(sec_value, dict):
            raise ConfigError(
                f"{origin}: section [{sec_name}] must be a table of fields, got {sec_value!r}"
            )
        valid = {f.name: f for f in fields(sec_type)}
        changes = {}
        for key, value in sec_value.items():
            if key not in valid:
                raise ConfigError(
                    f"{origin}: unknown field {key!r} in [{sec_name}]; valid fields are "
                    f"{format_choices(valid)}"
                )
            changes[key] = _coerce(sec_name, sec_type, valid[key], value, origin)
        new_sections[sec_name] = dataclasses.replace(current, **changes)
    out = dataclasses.replace(base, **new_sections)
    _check_order(out, set(new_sections), origin)
    return out


def load_params(
    path: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> Params:
    """Load parameters: defaults, then a TOML file, then ``overrides``.

    Parameters
    ----------
    path : str or Path, optional
        TOML file with ``[section]`` tables of fields to override.
    overrides : dict, optional
        ``{"section": {"field": value}}`` applied after the file.

    Raises
    ------
    ConfigError
        The file is missing or not valid TOML, or names an unknown section or
        field, or gives a value of the wrong type, outside its choices or outside its
        declared range (``P(..., gt=, ge=, lt=, le=, odd=)``).
    """
    _check_defaults()
    params = Params()
    if path is not None:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError as err:
            raise ConfigError(f"parameter file {str(p)!r} does not exist") from err
        except OSError as err:
            raise ConfigError(f"parameter file {str(p)!r} cannot be read: {err.strerror or err}") from err
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"parameter file {str(p)!r} is not valid TOML: {err}") from err
        params = _apply(params, data, origin=str(p))
    if overrides:
        params = _apply(params, overrides, origin="overrides")
    return params


def describe(params: Params | None = None) -> list[dict[str, Any]]:
    """One row per parameter: section, name, value, unit, source, doc, valid (range or choices)."""
    params = params or Params()
    rows = []
    for sec in fields(params):
        obj = getattr(params, sec.name)
        for f in fields(obj):
            rows.append(
                {
                    "section": sec.name,
                    "name": f.name,
                    "value": getattr(obj, f.name),
                    "unit": f.metadata.get("unit", ""),
                    "source": f.metadata.get("source", ""),
                    "doc": f.metadata.get("doc", ""),
                    "valid": valid_range(f),
                }
            )
    return rows

