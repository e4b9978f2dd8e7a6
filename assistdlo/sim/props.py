"""Scene props: the seeded table texture and the distractor objects on the table."""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import cv2
import numpy as np

from assistdlo.params import SimParams

__all__ = [
    "DISTRACTOR_KINDS",
    "Distractor",
    "bake_contact_shadows",
    "make_distractors",
    "make_table_texture",
]

DISTRACTOR_KINDS = ("box", "cylinder")


@dataclass(frozen=True)
class Distractor:
    """A box or an upright cylinder standing on the table.

    Attributes
    ----------
    kind : {'box', 'cylinder'}
    centre_xy : tuple[float, float]
        Footprint centre (m, world).
    yaw_rad : float
        Rotation about the vertical (rad); boxes only.
    size_m : tuple[float, float, float]
        Box: full length (along its local x), width, height. Cylinder: diameter, diameter, height.
    colour_rgb : tuple[int, int, int]
    """

    kind: str
    centre_xy: tuple[float, float]
    yaw_rad: float
    size_m: tuple[float, float, float]
    colour_rgb: tuple[int, int, int]

    @property
    def footprint_radius_m(self) -> float:
        """Radius of a disc around ``centre_xy`` that contains the footprint (m)."""
        return 0.5 * float(np.hypot(self.size_m[0], self.size_m[1]))


def make_table_texture(rng: np.random.Generator, params: SimParams) -> np.ndarray:
    """A wood-like, low-saturation table texture (T, T, 3) uint8, texel ``table_texel_m``.

    Grain stripes run along texture x, warped by smooth noise, on a light beige-grey
    base, so any saturated rope colour stays separable in HSV.
    """
    n = int(np.ceil(params.table_size_m / params.table_texel_m))
    warp = cv2.resize(rng.standard_normal((8, 8)).astype(np.float32), (n, n),
                      interpolation=cv2.INTER_CUBIC)
    blotch = cv2.resize(rng.standard_normal((5, 5)).astype(np.float32), (n, n),
                        interpolation=cv2.INTER_CUBIC)
    yy = np.arange(n, dtype=np.float32)[:, None] * np.float32(params.table_texel_m)  # (n, 1) m
    period_m = np.float32(rng.uniform(0.012, 0.02))
    grain = np.sin(np.float32(2 * np.pi) * (yy / period_m + np.float32(0.8) * warp))  # (n, n)
    fine = cv2.GaussianBlur(rng.standard_normal((n, n), dtype=np.float32), (0, 0), 1.0)
    base = np.array([176.0, 164.0, 148.0], dtype=np.float32) * np.float32(rng.uniform(0.9, 1.05))
    shade = np.float32(0.92) + np.float32(0.04) * grain + np.float32(0.03) * blotch \
        + np.float32(0.02) * fine  # (n, n), 0.88-0.96 grain
    tex = cv2.merge([shade * b for b in base])
    return np.clip(tex, 0, 255).astype(np.uint8)


def _distractor_colour(rng: np.random.Generator, rope_rgb: tuple[int, int, int]) -> tuple[int, int, int]:
    """A colour whose hue is at least 90 degrees from the rope's."""
    rope_h = colorsys.rgb_to_hsv(*(c / 255.0 for c in rope_rgb))[0]
    offset = rng.uniform(0.25, 0.75)  # hue turns
    h = (rope_h + offset) % 1.0
    r, g, b = colorsys.hsv_to_rgb(h, rng.uniform(0.45, 0.8), rng.uniform(0.45, 0.85))
    return (round(255 * r), round(255 * g), round(255 * b))


def make_distractors(
    rng: np.random.Generator,
    centreline: np.ndarray,
    rope_rgb: tuple[int, int, int],
    n: int,
    params: SimParams,
) -> tuple[Distractor, ...]:
    """``n`` boxes/cylinders near the rope that neither touch it nor each other.

    Positions are drawn in the rope's xy bounding box grown by ``distractor_region_m``
    and rejected while the footprint's bounding disc comes within ``distractor_clearance_m``
    of the centreline or of another distractor. At most ``200 * n`` draws: fewer than
    ``n`` objects come back when the region is too crowded.
    """
    from scipy.spatial import cKDTree

    xy = centreline[:, :2]
    tree = cKDTree(xy)
    lo = xy.min(axis=0) - params.distractor_region_m
    hi = xy.max(axis=0) + params.distractor_region_m
    out: list[Distractor] = []
    for _ in range(200 * n):
        if len(out) >= n:
            break
        kind = DISTRACTOR_KINDS[int(rng.integers(len(DISTRACTOR_KINDS)))]
        height = rng.uniform(0.02, 0.05)
        if kind == "box":
            size = (rng.uniform(0.03, 0.08), rng.uniform(0.03, 0.06), height)
        else:
            d = rng.uniform(0.03, 0.07)
            size = (d, d, height)
        yaw = rng.uniform(-np.pi, np.pi) if kind == "box" else 0.0
        centre = rng.uniform(lo, hi)
        colour = _distractor_colour(rng, rope_rgb)
        cand = Distractor(kind, (float(centre[0]), float(centre[1])), float(yaw),
                          tuple(float(s) for s in size), colour)
        rad = cand.footprint_radius_m
        if tree.query(centre)[0] < rad + params.distractor_clearance_m:
            continue
        if any(np.hypot(*(centre - np.asarray(o.centre_xy))) < rad + o.footprint_radius_m + 0.01
               for o in out):
            continue
        out.append(cand)
    return tuple(out)


def bake_contact_shadows(
    texture: np.ndarray,
    table_centre_xy: tuple[float, float],
    table_size_m: float,
    centreline: np.ndarray,
    radius_m: float,
    distractors: tuple[Distractor, ...],
    params: SimParams,
) -> np.ndarray:
    """The table texture darkened by soft contact shadows under the rope and the distractors.

    Footprints (the rope's strip of width 2r where it rests on the table, each distractor's
    base) are drawn in texel space, blurred by ``shadow_blur_m`` and darken the texture by up
    to ``shadow_strength`` (ambient occlusion: no cast direction). Lifted strands at knot
    crossings (more than r above their resting height) cast none.
    """
    n = texture.shape[0]
    texel = table_size_m / n
    origin = np.asarray(table_centre_xy, dtype=np.float64) - 0.5 * table_size_m
    shift = 4  # cv2 sub-pixel bits
    scale = (1 << shift) / texel

    def to_px(xy: np.ndarray) -> np.ndarray:
        return np.rint((xy - origin) * scale - 0.5 * (1 << shift)).astype(np.int32)

    occ = np.zeros((n, n), dtype=np.float32)
    low = centreline[:, 2] - centreline[:, 2].min() <= radius_m  # strands resting on the table
    runs = np.split(np.arange(len(centreline)), np.flatnonzero(np.diff(low.astype(int))) + 1)
    thick = max(1, round(2 * radius_m / texel))
    for run in runs:
        if low[run[0]] and len(run) > 1:
            cv2.polylines(occ, [to_px(centreline[run, :2])], False, 1.0, thick, cv2.LINE_AA, shift)
    for obj in distractors:
        c, s_ = np.cos(obj.yaw_rad), np.sin(obj.yaw_rad)
        if obj.kind == "box":
            hx, hy = 0.5 * obj.size_m[0], 0.5 * obj.size_m[1]
            loc = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
            corners = loc @ np.array([[c, s_], [-s_, c]]) + np.asarray(obj.centre_xy)
            cv2.fillPoly(occ, [to_px(corners)], 1.0, cv2.LINE_AA, shift)
        else:
            centre = to_px(np.asarray(obj.centre_xy))
            cv2.circle(occ, (int(centre[0]), int(centre[1])),
                       round(0.5 * obj.size_m[0] * scale), 1.0, -1, cv2.LINE_AA, shift)
    occ = cv2.GaussianBlur(occ, (0, 0), params.shadow_blur_m / texel)
    dark = 1.0 - params.shadow_strength * np.clip(occ, 0.0, 1.0)
    out = texture.astype(np.float32) * dark[:, :, None]
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)
