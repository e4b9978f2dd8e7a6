"""Perception parameters: segmentation, trace, projection, fusion (section ``[perception]``).

Section dataclasses of :mod:`assistdlo.params` (base layer: this module imports only
:mod:`assistdlo.paramspec`); :func:`assistdlo.params.load_params` builds and checks them.
"""

from __future__ import annotations

from dataclasses import dataclass

from assistdlo.errors import InputError
from assistdlo.paramspec import P

__all__ = ["PerceptionParams", "or_defaults"]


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


def or_defaults(pp: PerceptionParams | None) -> PerceptionParams:
    """``pp``, or the paper's defaults (built now, not at import) when ``pp`` is None.

    Perception components take this section, never the whole aggregate: passing
    the aggregate (anything with a ``perception`` section) is an
    :class:`~assistdlo.errors.InputError` that names the fix, as is any other type.
    """
    if pp is None:
        return PerceptionParams()
    if isinstance(pp, PerceptionParams):
        return pp
    if isinstance(getattr(pp, "perception", None), PerceptionParams):
        raise InputError(
            f"perception components take the perception section: pass params.perception, not the whole "
            f"{type(pp).__name__}"
        )
    raise InputError(f"perception parameters must be a PerceptionParams, got {type(pp).__name__}")
