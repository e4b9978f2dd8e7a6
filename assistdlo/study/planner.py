"""The simulated participant's move planner: which rope point to carry where, to remove crossings.

A participant looking at a tangle imagines what a move would do. We model that
imagination with the kinematic rope-dragging model of follow-the-leader chains
(the grasped joint moves by the carry; every other joint keeps its place unless
the segment towards the grasp point would stretch, then it is pulled along the
line to its new neighbour: a rope dragged over a table, slack parts stay). Each
candidate move is a grasp joint on a strand of a crossing (within ``reach_m`` of
arc length of the crossing, on either side) and a horizontal carry (a direction
of ``n_directions`` and a length of ``carry_lengths_m``). Its score is the
crossings of the predicted rope's top-down projection, plus ``effort_per_m`` per
metre of carry (a short move is preferred among equals), plus a large penalty
when a predicted point leaves the table. The best candidate is the plan; the
operator then checks the real result and plans again.

All candidates of a strand (every grasp joint, every carry) are predicted at once
(arrays of shape (J, C, N, 2)) and their crossings counted in one batch: a
broad phase on segment midpoints that provably keeps every pair the exact test
could count (:func:`count_crossings_batch`), then the exact test on those pairs
only; 30-70 ms per plan for a 37-joint rope and three crossings (all pairs: 80-290 ms).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["Move", "count_crossings_all_pairs", "count_crossings_batch", "drag", "drag_many", "midpoint_reach",
           "plan_move", "segment_hits"]

#: |r x w| (m^2) at or below which two segments count as parallel (they do not cross)
_PARALLEL_M2 = 1e-15
_ROUNDOFF = float(np.finfo(np.float64).eps) / 2.0  # unit roundoff u of float64
#: polylines per broad-phase batch: its (pairs, polylines) arrays stay in the CPU caches (a batch of
#: 1680 candidates took up to twice as long as the same candidates in batches of 224)
_BATCH = 224
#: relative slack on the broad phase's reach: covers the rounding of the midpoints, their
#: distances and the longest segment (each a few u, u ~ 1e-16); costs nothing measurable
_REACH_SLACK = 1e-6


@dataclass(frozen=True)
class Move:
    """A planned move: grasp joint ``joint`` and carry it by ``carry_m`` (2,)."""

    joint: int
    carry_m: np.ndarray
    predicted_crossings: int
    crossing: int  # which crossing (index into the crossings given) it was planned on


def drag(xy: np.ndarray, joint: int, carry: np.ndarray) -> np.ndarray:
    """Follow-the-leader prediction of the rope after carrying ``joint`` by each carry.

    Parameters
    ----------
    xy : ndarray, shape (N, 2)
        Joint positions (m) now.
    joint : int
        The grasped joint.
    carry : ndarray, shape (C, 2)
        Candidate horizontal displacements (m).

    Returns
    -------
    ndarray, shape (C, N, 2)
    """
    return drag_many(xy, np.array([joint]), carry)[0]


def drag_many(xy: np.ndarray, joints: np.ndarray, carry: np.ndarray) -> np.ndarray:
    """:func:`drag` for several grasp joints at once (the same numbers, one chain step at a time).

    Parameters
    ----------
    xy : ndarray, shape (N, 2)
        Joint positions (m) now.
    joints : ndarray of int, shape (J,)
        The grasp joints.
    carry : ndarray, shape (C, 2)
        Candidate horizontal displacements (m).

    Returns
    -------
    ndarray, shape (J, C, N, 2)
        ``out[a]`` is the prediction of carrying ``joints[a]``.
    """
    xy = np.asarray(xy, dtype=float)
    joints = np.asarray(joints, dtype=int)
    carry = np.asarray(carry, dtype=float)
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)  # (N-1,) rest spacing
    n = len(xy)
    rows = np.arange(len(joints))
    out = np.broadcast_to(xy, (len(joints), len(carry), *xy.shape)).copy()  # (J, C, N, 2)
    out[rows, :, joints] = xy[joints][:, None, :] + carry[None]
    for step in (1, -1):  # towards the far end, then towards the near end
        for k in range(1, n):
            i = joints + step * k
            live = (i >= 0) & (i < n)
            if not live.any():
                break
            a, i = rows[live], i[live]
            prev = out[a, :, i - step]  # (A, C, 2): the neighbour towards the grasp, already placed
            v = xy[i][:, None, :] - prev
            d = np.linalg.norm(v, axis=2)  # (A, C)
            rest = (seg[i - 1] if step == 1 else seg[i])[:, None]  # (A, 1)
            taut = d > rest  # pulled along the line to its neighbour, else it stays where it lies
            with np.errstate(divide="ignore", invalid="ignore"):
                pulled = prev + v * (rest / d)[..., None]
            out[a, :, i] = np.where(taut[..., None], pulled, out[a, :, i])
    return out


@lru_cache(maxsize=8)
def _pairs(n_segments: int) -> tuple[np.ndarray, np.ndarray]:
    """Segment index pairs ``(i, j)``, ``j >= i + 2`` (neighbours meet at a joint), (P,) each."""
    i, j = np.triu_indices(n_segments, k=2)
    i.setflags(write=False)
    j.setflags(write=False)
    return i, j


def segment_hits(p: np.ndarray, r: np.ndarray, q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Whether segments ``p + ta r`` and ``q + tb w`` (``ta, tb`` in [0, 1)) cross, (...,) bool."""
    den = r[..., 0] * w[..., 1] - r[..., 1] * w[..., 0]
    qp = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = (qp[..., 0] * w[..., 1] - qp[..., 1] * w[..., 0]) / den
        tb = (qp[..., 0] * r[..., 1] - qp[..., 1] * r[..., 0]) / den
    return (np.abs(den) > _PARALLEL_M2) & (ta >= 0) & (ta < 1) & (tb >= 0) & (tb < 1)


def count_crossings_all_pairs(xy: np.ndarray) -> np.ndarray:
    """The exact test on every pair, (C,) for (C, N, 2): the reference and the fallback of
    :func:`count_crossings_batch` (the same counts, ten times the work)."""
    i, j = _pairs(xy.shape[1] - 1)
    p, q = xy[:, i], xy[:, j]
    return segment_hits(p, xy[:, i + 1] - p, q, xy[:, j + 1] - q).sum(axis=1)


def midpoint_reach(xy: np.ndarray) -> float | None:
    """Midpoint distance beyond which the exact test provably finds no crossing (None: no bound).

    With ``u`` the unit roundoff and ``L`` the longest segment, the computed cross
    products are within ``3u |q - p| L`` (numerators) and ``2u L^2`` (denominator) of
    the exact ones, so a pair the test counts (``|den| > _PARALLEL_M2``, both
    parameters in [0, 1)) has exact line parameters within
    ``D = (3u |q - p| L + 2u L^2) / (_PARALLEL_M2 - 2u L^2)`` of [0, 1]: its segments
    lie within ``2 D L`` of each other. Their midpoints are then at most
    ``L + 2 D L`` apart, and with ``|q - p| <= midpoint distance + L`` that gives a
    distance of at most ``L (1 + 2k + 4u) / (1 - k)``, ``k = 7u L^2 / (_PARALLEL_M2 - 3u L^2)``
    (a few parts in a thousand above ``L`` for 3 cm segments).
    """
    seg = xy[:, 1:] - xy[:, :-1]
    longest = float(np.sqrt((seg * seg).sum(axis=2).max()))
    u = _ROUNDOFF
    room = _PARALLEL_M2 - 3.0 * u * longest * longest
    if not (np.isfinite(longest) and room > 0.0):
        return None
    k = 7.0 * u * longest * longest / room
    if k >= 1.0:
        return None
    reach = longest * (1.0 + 2.0 * k + 4.0 * u) / (1.0 - k)
    return reach * (1.0 + _REACH_SLACK) + 16.0 * u * float(np.abs(xy).max())


def count_crossings_batch(xy: np.ndarray) -> np.ndarray:
    """Self-crossings of each polyline's projection, neighbouring segments excluded.

    Each pair of non-neighbouring segments is tested exactly (the line parameters of
    their intersection in [0, 1), not parallel), but only the pairs whose midpoints
    lie within :func:`midpoint_reach`: the other pairs provably fail the test, so
    the counts equal the all-pairs test's bit for bit, at about an eighth of its cost.

    Parameters
    ----------
    xy : ndarray, shape (C, N, 2)

    Returns
    -------
    ndarray, shape (C,), int
    """
    xy = np.asarray(xy, dtype=float)
    n_poly, n = xy.shape[0], xy.shape[1] - 1
    reach = midpoint_reach(xy) if n_poly and n > 2 else None
    if reach is None:
        return count_crossings_all_pairs(xy)
    return np.concatenate([_near_pairs_count(xy[b:b + _BATCH], reach) for b in range(0, n_poly, _BATCH)])


def _near_pairs_count(xy: np.ndarray, reach: float) -> np.ndarray:
    """Crossings of each polyline (C, N, 2), testing only pairs whose midpoints lie within ``reach``, (C,)."""
    i, j = _pairs(xy.shape[1] - 1)
    mid = 0.5 * (xy[:, 1:] + xy[:, :-1])  # (C, n, 2)
    mx, my = np.ascontiguousarray(mid[..., 0].T), np.ascontiguousarray(mid[..., 1].T)  # (n, C)
    dx, dy = mx[i] - mx[j], my[i] - my[j]  # (P, C)
    pair, c = np.nonzero(dx * dx + dy * dy <= reach * reach)
    i, j = i[pair], j[pair]
    p, q = xy[c, i], xy[c, j]
    hit = segment_hits(p, xy[c, i + 1] - p, q, xy[c, j + 1] - q)
    return np.bincount(c[hit], minlength=len(xy))


def plan_move(xy: np.ndarray, strands: list[tuple[int, int]], bounds: tuple[float, float, float, float], *,
              reach_m: float, carry_lengths_m: tuple[float, ...], n_directions: int,
              effort_per_m: float, drag_per_m: float, hold_m: float,
              centre_per_m: float = 0.0) -> Move | None:
    """The best move on the given strands (None when there is none).

    Parameters
    ----------
    xy : ndarray, shape (N, 2)
        Joint positions (m) as the operator sees them.
    strands : list of (segment, crossing index)
        Per crossing the segment of the strand the operator means to carry (the one
        it takes to be on top).
    bounds : (x_min, x_max, y_min, y_max)
        Where the rope must stay (m).
    reach_m, carry_lengths_m, n_directions, effort_per_m
        See the module notes.
    """
    xy = np.asarray(xy, dtype=float)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    ang = np.arange(n_directions) * (2.0 * np.pi / n_directions)
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    carries = (np.asarray(carry_lengths_m, dtype=float)[:, None, None] * dirs[None]).reshape(-1, 2)  # (K, 2)
    lengths = np.linalg.norm(carries, axis=1)
    best: tuple[float, Move] | None = None
    fallback: tuple[tuple[int, float], Move] | None = None
    now = int(count_crossings_batch(xy[None])[0])
    centre = np.array([0.5 * (bounds[0] + bounds[1]), 0.5 * (bounds[2] + bounds[3])])
    for seg, ci in strands:
        s_c = 0.5 * (s[seg] + s[seg + 1])
        joints = np.flatnonzero(np.abs(s - s_c) <= reach_m)
        if len(joints) == 0:
            continue
        preds = drag_many(xy, joints, carries)  # (J, K, N, 2)
        counts = count_crossings_batch(preds.reshape(-1, *xy.shape)).reshape(len(joints), -1)  # (J, K)
        for joint, pred, n in zip(joints, preds, counts, strict=True):
            out = ((pred[..., 0] < bounds[0]) | (pred[..., 0] > bounds[1])
                   | (pred[..., 1] < bounds[2]) | (pred[..., 1] > bounds[3])).any(axis=1)
            disp = np.linalg.norm(pred - xy, axis=2)  # (K, N)
            moved = disp.sum(axis=1) - lengths  # all but the grasped joint
            far = disp[:, seg + 2:] if joint <= seg else disp[:, :seg]  # beyond the crossing
            out = out | (far.max(axis=1, initial=0.0) > hold_m)  # no pull through the crossing
            off = np.linalg.norm(pred.mean(axis=1) - centre, axis=1)  # (K,) the rope's centre off the table's
            score = n + effort_per_m * lengths + drag_per_m * moved + centre_per_m * off + 100.0 * out
            k = int(np.argmin(score))
            if best is None or score[k] < best[0]:
                best = (float(score[k]), Move(int(joint), carries[k].copy(), int(n[k]), int(ci)))
            k = int(np.argmin(n + 1e-3 * moved + 100.0 * out))  # fewest crossings, however much it drags
            if fallback is None or (n[k], moved[k]) < fallback[0]:
                fallback = ((int(n[k]), float(moved[k])), Move(int(joint), carries[k].copy(), int(n[k]), int(ci)))
    if best is None or fallback is None:
        return None
    return best[1] if best[1].predicted_crossings < now else fallback[1]
