"""Rope centrelines for the synthetic scenes: straight-ish, S-curve and a loose overhand knot.

Every curve is built in the table plane first (a 2D polyline), then lifted to 3D:
the tube rests on the table (centre at ``z = table + r``) and, for the knot, the
upper strand of every self-crossing is raised smoothly by about one diameter so the
two tubes pass over each other without touching. Curves are resampled uniformly in
3D arc length and scaled so their length is the requested one.

Only a sub-length of the real rope (2-4 m) is modelled: the piece that lies in the
table area the cameras see (``SimParams.visible_length_m``, 0.8 m by default). The
rest of the rope is assumed to be out of view or coiled away, so the modelled piece
simply ends with round caps.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from assistdlo.errors import InputError, format_choices
from assistdlo.params import SimParams

__all__ = [
    "SHAPES",
    "arc_length",
    "crossings_over_under",
    "find_crossings_2d",
    "make_centreline",
    "min_tube_clearance",
    "resample_polyline",
]

SHAPES = ("straight", "s_curve", "knot")


def arc_length(points: np.ndarray) -> np.ndarray:
    """Cumulative arc length of a polyline ``(N, D)``, shape (N,), starting at 0."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)  # (N-1,)
    return np.concatenate([[0.0], np.cumsum(seg)])


def resample_polyline(points: np.ndarray, spacing: float) -> np.ndarray:
    """Resample a polyline ``(N, D)`` uniformly in arc length, spacing <= ``spacing``."""
    s = arc_length(points)
    n = max(int(np.ceil(s[-1] / spacing)) + 1, 2)
    s_new = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(s_new, s, points[:, k]) for k in range(points.shape[1])], axis=1)


def _hermite(p0: np.ndarray, m0: np.ndarray, p1: np.ndarray, m1: np.ndarray, n: int) -> np.ndarray:
    """Cubic Hermite curve from p0 (tangent m0) to p1 (tangent m1), (n, 2)."""
    u = np.linspace(0.0, 1.0, n)[:, None]
    h00 = 2 * u**3 - 3 * u**2 + 1
    h10 = u**3 - 2 * u**2 + u
    h01 = -2 * u**3 + 3 * u**2
    h11 = u**3 - u**2
    return h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1


def _straight_2d(rng: np.random.Generator, n: int = 400) -> np.ndarray:
    """A unit-length line along x with two or three gentle low-frequency bends, (n, 2)."""
    x = np.linspace(-0.5, 0.5, n)
    y = np.zeros(n)
    for k in (1, 2, 3):
        amp = rng.uniform(-0.03, 0.03) / k
        y += amp * np.sin(np.pi * k * (x + 0.5) + rng.uniform(0, 2 * np.pi))
    return np.stack([x, y], axis=1)


def _s_curve_2d(rng: np.random.Generator, n: int = 600) -> np.ndarray:
    """About one and a quarter sine periods with seeded amplitude, (n, 2) (unscaled)."""
    periods = rng.uniform(1.1, 1.4)
    amp = rng.uniform(0.16, 0.22)  # relative to the chord length 1
    phase = rng.uniform(-0.3, 0.3)
    x = np.linspace(-0.5, 0.5, n)
    y = amp * np.sin(2 * np.pi * periods * (x + 0.5) + phase)
    y += rng.uniform(-0.02, 0.02) * np.sin(np.pi * (x + 0.5))
    return np.stack([x, y], axis=1)


def _knot_2d(rng: np.random.Generator, n: int = 1200) -> np.ndarray:
    """Diagram of an open overhand knot: a trefoil projection cut at one outer lobe.

    The trefoil ``(sin t + 2 sin 2t, cos t - 2 cos 2t)`` has three crossings; it is cut
    around its lobe tip at ``t = pi`` and both ends are continued by smooth tails that
    leave the knot downwards (-y) and diverge, so the tails cross nothing.
    """
    gap = rng.uniform(0.55, 0.7)  # half-width (rad) of the cut lobe piece
    t = np.linspace(np.pi + gap, 3 * np.pi - gap, n)
    knot = np.stack([np.sin(t) + 2 * np.sin(2 * t), np.cos(t) - 2 * np.cos(2 * t)], axis=1)

    def tangent(tt: float) -> np.ndarray:
        return np.array([np.cos(tt) + 4 * np.cos(2 * tt), -np.sin(tt) + 4 * np.sin(2 * tt)])

    tail_len = rng.uniform(2.2, 2.8)
    spread = rng.uniform(0.35, 0.6)
    a, b = knot[0], knot[-1]  # a at x > 0, b at x < 0
    ta, tb = tangent(t[0]), tangent(t[-1])
    end_a = a + tail_len * np.array([spread, -1.0])
    end_b = b + tail_len * np.array([-spread, -1.0])
    scale = 0.9 * tail_len
    tail_a = _hermite(end_a, scale * np.array([-spread, 1.0]), a,
                      scale * ta / np.linalg.norm(ta), n // 3)
    tail_b = _hermite(b, scale * tb / np.linalg.norm(tb), end_b,
                      scale * np.array([-spread, -1.0]), n // 3)
    return np.concatenate([tail_a[:-1], knot, tail_b[1:]], axis=0)


def find_crossings_2d(points: np.ndarray, min_separation: float) -> np.ndarray:
    """Self-crossings of a polyline's xy projection.

    Parameters
    ----------
    points : ndarray, shape (N, 2) or (N, 3)
        Polyline (only x, y are used), metres.
    min_separation : float
        Segments closer than this in arc length are neighbours, not crossings (m).

    Returns
    -------
    ndarray, shape (C, 2), int
        For each crossing the indices ``(i, j)``, ``i < j``, of the first point of the
        two crossing segments, sorted by ``i``.
    """
    xy = np.asarray(points, dtype=np.float64)[:, :2]
    s = arc_length(xy)
    seg_len = np.diff(s)
    if len(xy) < 4:
        return np.zeros((0, 2), dtype=int)
    mid = 0.5 * (xy[1:] + xy[:-1])  # (N-1, 2)
    pairs = cKDTree(mid).query_pairs(float(seg_len.max()) * 1.01, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=int)
    i, j = np.sort(pairs, axis=1).T
    keep = (s[j] - s[i]) > min_separation
    i, j = i[keep], j[keep]
    p, r = xy[i], xy[i + 1] - xy[i]
    q, w = xy[j], xy[j + 1] - xy[j]
    den = r[:, 0] * w[:, 1] - r[:, 1] * w[:, 0]
    qp = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = (qp[:, 0] * w[:, 1] - qp[:, 1] * w[:, 0]) / den
        tb = (qp[:, 0] * r[:, 1] - qp[:, 1] * r[:, 0]) / den
    hit = (np.abs(den) > 1e-15) & (ta >= 0) & (ta < 1) & (tb >= 0) & (tb < 1)
    out = np.stack([i[hit], j[hit]], axis=1)
    if len(out) == 0:
        return np.zeros((0, 2), dtype=int)
    out = out[np.lexsort((out[:, 1], out[:, 0]))]
    # a crossing exactly at a vertex can show up in two neighbouring segment pairs
    dup = np.zeros(len(out), dtype=bool)
    dup[1:] = (np.abs(np.diff(out[:, 0])) <= 1) & (np.abs(np.diff(out[:, 1])) <= 1)
    return out[~dup]


def min_tube_clearance(points: np.ndarray, radius: float, exclude_arc: float) -> float:
    """Smallest distance between tube centreline points further apart than ``exclude_arc``.

    The tube of ``radius`` does not self-intersect when the result is >= ``2 * radius``.
    Pairs are searched within ``2 * radius`` only; ``inf`` when none is that close.
    """
    pts = np.asarray(points, dtype=np.float64)
    s = arc_length(pts)
    pairs = cKDTree(pts).query_pairs(2.0 * radius, output_type="ndarray")
    if len(pairs) == 0:
        return float("inf")
    far = np.abs(s[pairs[:, 0]] - s[pairs[:, 1]]) > exclude_arc
    if not far.any():
        return float("inf")
    d = np.linalg.norm(pts[pairs[far, 0]] - pts[pairs[far, 1]], axis=1)
    return float(d.min())


def _lift(xy: np.ndarray, crossings: np.ndarray, lift: float, sigma: float) -> np.ndarray:
    """Heights (N,) above the resting height: a Gaussian bump on each crossing's upper strand.

    Crossing encounters along the curve alternate over/under (an alternating diagram, as
    the trefoil's): the encounter with even rank goes over.
    """
    s = arc_length(xy)
    z = np.zeros(len(xy))
    if len(crossings) == 0:
        return z
    enc = np.concatenate([crossings[:, 0], crossings[:, 1]])  # encounter sample indices
    rank = np.empty(len(enc), dtype=int)
    rank[np.argsort(enc, kind="stable")] = np.arange(len(enc))
    c = len(crossings)
    for k in range(c):
        first_over = rank[k] % 2 == 0 or rank[k + c] % 2 == rank[k] % 2
        over = crossings[k, 0] if first_over else crossings[k, 1]
        z = np.maximum(z, lift * np.exp(-0.5 * ((s - s[over]) / sigma) ** 2))
    return z


def make_centreline(
    shape: str,
    length_m: float,
    radius_m: float,
    rng: np.random.Generator,
    *,
    spacing_m: float | None = None,
    lift_diameters: float | None = None,
    bump_sigma_diameters: float | None = None,
    table_height_m: float = 0.0,
    centre_xy: tuple[float, float] = (0.0, 0.0),
    yaw_rad: float = 0.0,
) -> np.ndarray:
    """A rope centreline resting on the table, uniformly sampled.

    Parameters
    ----------
    shape : {'straight', 's_curve', 'knot'}
    length_m : float
        3D arc length of the modelled piece (m).
    radius_m : float
        Tube radius (m); the tube rests on the table at ``z = table_height_m + radius_m``.
    rng : numpy.random.Generator
        Source of the shape's random variation.
    spacing_m : float, optional
        Largest spacing between consecutive samples (m); default
        ``SimParams.centreline_spacing_m``.
    lift_diameters, bump_sigma_diameters : float, optional
        Knot only: the upper strand at a crossing is raised by ``lift_diameters * 2r``
        with a Gaussian bump of standard deviation ``bump_sigma_diameters * 2r`` (arc length);
        defaults ``SimParams.knot_lift_diameters`` and ``knot_bump_sigma_diameters``.
    table_height_m : float
    centre_xy : (float, float)
        Where the centre of the curve's xy bounding box lands (m).
    yaw_rad : float
        Rotation of the curve about the vertical (rad); 0 lays the rope's chord along +y.

    Returns
    -------
    ndarray, shape (N, 3)
        World metres, consecutive samples ``length_m / (N - 1) <= spacing_m`` apart (up to
        float rounding). :func:`crossings_over_under` lists its self-crossings.
    """
    if shape not in SHAPES:
        raise InputError(f"unknown shape {shape!r}; valid shapes are {format_choices(SHAPES)}")
    defaults = SimParams()
    spacing_m = defaults.centreline_spacing_m if spacing_m is None else spacing_m
    lift_diameters = defaults.knot_lift_diameters if lift_diameters is None else lift_diameters
    if bump_sigma_diameters is None:
        bump_sigma_diameters = defaults.knot_bump_sigma_diameters
    for name, v in (("length_m", length_m), ("radius_m", radius_m), ("spacing_m", spacing_m)):
        if not (np.isfinite(v) and v > 0):
            raise InputError(f"{name} must be a positive finite number, got {v!r}")
    diameter = 2.0 * radius_m
    if shape == "straight":
        xy = _straight_2d(rng)
    elif shape == "s_curve":
        xy = _s_curve_2d(rng)
    else:
        xy = _knot_2d(rng)
    # chord along +y after rotation by yaw (x-aligned prototypes turned by +90 deg)
    ang = yaw_rad + np.pi / 2
    rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    xy = xy @ rot.T
    xy = resample_polyline(xy, arc_length(xy)[-1] / 4000.0)
    z = np.zeros(len(xy))
    for _ in range(4):  # scale xy so the 3D length (with the bumps) is length_m
        xy_len = arc_length(np.column_stack([xy, z]))[-1]
        xy = xy * (length_m / xy_len)
        if shape == "knot":
            crossings = find_crossings_2d(xy, min_separation=4.0 * diameter)
            z = _lift(xy, crossings, lift_diameters * diameter, bump_sigma_diameters * diameter)
    pts = np.column_stack([xy, z + radius_m + table_height_m])
    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    pts[:, :2] += np.asarray(centre_xy, dtype=np.float64) - 0.5 * (lo + hi)
    return resample_polyline(pts, spacing_m)


def crossings_over_under(centreline: np.ndarray, radius_m: float) -> np.ndarray:
    """Self-crossings of a centreline's xy projection as ``(over, under)`` index pairs (C, 2).

    ``over`` is the higher of the two crossing samples; segments closer than four
    diameters along the rope are neighbours, not crossings.
    """
    pts = np.asarray(centreline, dtype=np.float64)
    cr = find_crossings_2d(pts, min_separation=8.0 * radius_m)
    if len(cr) == 0:
        return np.zeros((0, 2), dtype=int)
    over_first = pts[cr[:, 0], 2] >= pts[cr[:, 1], 2]
    return np.where(over_first[:, None], cr, cr[:, ::-1]).astype(int)
