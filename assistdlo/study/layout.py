"""Seeded start layouts of the in-silico study, and the success criterion's crossing count.

A layout is the rope laid on the table with ``k`` crossings (1-3) in its top-down
projection: ``k`` curls (loops) along a prolate trochoid
``(a t - b sin t, -b cos t)``, ``b > a``, one loop per turn of ``t``, with straight
tails at both ends, scaled to the simulated rope's length, turned and placed at
random (seeded). Where the projection crosses itself, one strand (chosen at
random) is raised by a rope diameter with a Gaussian bump along it, so the
physics lays it *over* the other strand as it settles.

:func:`count_crossings` is the study's ground truth: the self-crossings of the
xy projection of the simulator's rope polyline (joints and tip), neighbouring
segments excluded (they meet at joints, they do not cross).
"""

from __future__ import annotations

import numpy as np

from assistdlo.sim.centreline import arc_length, find_crossings_2d

__all__ = ["count_crossings", "crossings", "layout_points"]


def crossings(polyline: np.ndarray, radius_m: float) -> np.ndarray:
    """Crossings of a rope polyline as ``(over, under)`` segment index pairs (C, 2).

    Parameters
    ----------
    polyline : ndarray, shape (N, 3)
        Rope joints and tip, world metres.
    radius_m : float
        Rope radius: segments within four diameters of arc length are neighbours.
    """
    pts = np.asarray(polyline, dtype=float)
    cr = find_crossings_2d(pts, min_separation=8.0 * radius_m)
    if len(cr) == 0:
        return np.zeros((0, 2), dtype=int)
    mid = 0.5 * (pts[1:] + pts[:-1])
    over_first = mid[cr[:, 0], 2] >= mid[cr[:, 1], 2]
    return np.where(over_first[:, None], cr, cr[:, ::-1]).astype(int)


def count_crossings(polyline: np.ndarray, radius_m: float) -> int:
    """Number of self-crossings of the rope's top-down projection (the success criterion)."""
    return len(crossings(polyline, radius_m))


def _trochoid(k: int, rng: np.random.Generator, n: int = 2000) -> np.ndarray:
    """A 2D curve with ``k`` loops and straight tails (arbitrary scale)."""
    a = 1.0
    b = a * rng.uniform(4.0, 5.5)  # b/a > 1 makes loops; large b/a: round loops, short humps
    t = np.linspace(-0.5 * np.pi, (2 * k - 0.5) * np.pi, n)
    loops = np.stack([a * t - b * np.sin(t), -b * np.cos(t)], axis=1)
    tail = rng.uniform(0.6, 1.2) * b
    d0 = loops[1] - loops[0]
    d1 = loops[-1] - loops[-2]
    head = loops[0] - tail * d0 / np.linalg.norm(d0) * np.linspace(1, 0, 50)[:-1, None]
    end = loops[-1] + tail * d1 / np.linalg.norm(d1) * np.linspace(0, 1, 50)[1:, None]
    return np.vstack([head, loops, end])


def _loose(k: int, rng: np.random.Generator) -> np.ndarray:
    """A loose overhand-like curve with ``k`` crossings (arbitrary scale).

    One round loop (a one-loop trochoid: crossing 1) whose end tail, for ``k`` >= 2, turns
    back in a U and runs across the loop: it ends inside it (crossing 2) or leaves it on the
    far side (crossings 2 and 3), as a half-tied overhand knot lies on a table.
    """
    a, b = 1.0, rng.uniform(3.0, 4.5)
    t = np.linspace(-np.pi, np.pi, 400)  # one prolate-trochoid loop: it crosses itself once
    loop = np.stack([a * t - b * np.sin(t), -b * np.cos(t)], axis=1)
    head = loop[0] - np.linspace(1.0, 0.0, 40)[:-1, None] * np.array([rng.uniform(0.5, 1.2) * b, 0.0])
    tail = loop[-1] + np.linspace(0.0, 1.0, 40)[1:, None] * np.array([rng.uniform(0.3, 0.8) * b, 0.0])
    xy = np.vstack([head, loop, tail])
    if k < 2:
        return xy
    d = xy[-1] - xy[-2]
    d = d / np.linalg.norm(d)
    nrm = np.array([-d[1], d[0]])
    centre = xy[len(xy) // 2]
    if np.dot(centre - xy[-1], nrm) < 0:
        nrm = -nrm  # turn towards the loop
    rho = rng.uniform(0.3, 0.5) * b
    phi = np.linspace(0.0, np.pi, 40)[1:]
    turn = xy[-1] + rho * (np.sin(phi)[:, None] * d + (1.0 - np.cos(phi))[:, None] * nrm)
    reach = rng.uniform(1.0, 2.5) * b if k == 2 else rng.uniform(3.5, 5.0) * b
    back = turn[-1] - np.linspace(0.0, 1.0, 60)[1:, None] * reach * d
    return np.vstack([xy, turn, back])


def layout_points(n_segments: int, length_m: float, radius_m: float, centre_xy: np.ndarray,
                  seed: int, k: int, half_extent_m: float = 0.3) -> np.ndarray:
    """Joint positions (n_segments + 1, 3) of a start layout with ``k`` crossings.

    Parameters
    ----------
    n_segments, length_m, radius_m
        The simulated rope (segments, total length m, radius m).
    centre_xy : ndarray, shape (2,)
        Where the layout is centred on the table (m); z is the table top + radius
        (relative: 0 + radius, the caller adds the table height).
    seed : int
    k : int
        Crossings wanted (loops of the trochoid).
    half_extent_m : float
        The layout is shrunk (by shortening its tails) to fit this half-width box.

    Returns
    -------
    ndarray, shape (n_segments + 1, 3)
    """
    rng = np.random.default_rng(seed)
    for _attempt in range(50):
        xy = _loose(k, rng)
        s = arc_length(xy)
        xy = xy * (length_m / s[-1])
        seg = length_m / n_segments
        s = arc_length(xy)
        s_new = np.linspace(0.0, s[-1], n_segments + 1)  # joints at equal arc length
        pts2 = np.column_stack([np.interp(s_new, s, xy[:, 0]), np.interp(s_new, s, xy[:, 1])])
        ang = rng.uniform(-np.pi, np.pi)
        c, sn = np.cos(ang), np.sin(ang)
        pts2 = pts2 @ np.array([[c, sn], [-sn, c]])
        pts2 = pts2 - 0.5 * (pts2.min(axis=0) + pts2.max(axis=0))
        if np.max(np.abs(pts2)) > half_extent_m:
            continue
        pts2 = pts2 + np.asarray(centre_xy, dtype=float) + rng.uniform(-0.03, 0.03, 2)
        pts = np.column_stack([pts2, np.full(len(pts2), radius_m)])
        cr = crossings(pts, radius_m)
        if len(cr) != k:
            continue
        mid_s = np.arange(n_segments + 1) * seg
        for i, j in cr:
            over = i if rng.random() < 0.5 else j
            s0 = (over + 0.5) * seg
            pts[:, 2] += 2.2 * radius_m * np.exp(-0.5 * ((mid_s - s0) / (1.5 * seg)) ** 2)
        return pts
    raise RuntimeError(f"no layout with {k} crossings found for seed {seed}")
