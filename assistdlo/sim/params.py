"""Synthetic-scene parameters (section ``[sim]``).

Section dataclasses of :mod:`assistdlo.params` (base layer: this module imports only
:mod:`assistdlo.paramspec`); :func:`assistdlo.params.load_params` builds and checks them.
"""

from __future__ import annotations

from dataclasses import dataclass

from assistdlo.paramspec import P

__all__ = ["SimParams"]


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
