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

All candidates are predicted at once (arrays of shape (C, N, 2)), about 0.1 s
per plan for a 37-joint rope and three crossings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Move", "count_crossings_batch", "drag", "plan_move"]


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
    xy = np.asarray(xy, dtype=float)
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)  # (N-1,) rest spacing
    out = np.broadcast_to(xy, (len(carry), *xy.shape)).copy()
    out[:, joint] = xy[joint] + carry
    for step, rng in ((1, range(joint + 1, len(xy))), (-1, range(joint - 1, -1, -1))):
        for i in rng:
            prev = out[:, i - step]
            v = xy[i] - prev  # (C, 2)
            d = np.linalg.norm(v, axis=1)
            L = seg[i - 1] if step == 1 else seg[i]
            taut = d > L
            out[taut, i] = prev[taut] + v[taut] * (L / d[taut])[:, None]
    return out


def count_crossings_batch(xy: np.ndarray) -> np.ndarray:
    """Self-crossings of each polyline's projection, neighbouring segments excluded.

    Parameters
    ----------
    xy : ndarray, shape (C, N, 2)

    Returns
    -------
    ndarray, shape (C,), int
    """
    n = xy.shape[1] - 1
    i, j = np.triu_indices(n, k=2)
    p, r = xy[:, i], xy[:, i + 1] - xy[:, i]  # (C, P, 2)
    q, w = xy[:, j], xy[:, j + 1] - xy[:, j]
    den = r[..., 0] * w[..., 1] - r[..., 1] * w[..., 0]
    qp = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = (qp[..., 0] * w[..., 1] - qp[..., 1] * w[..., 0]) / den
        tb = (qp[..., 0] * r[..., 1] - qp[..., 1] * r[..., 0]) / den
    hit = (np.abs(den) > 1e-15) & (ta >= 0) & (ta < 1) & (tb >= 0) & (tb < 1)
    return hit.sum(axis=1)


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
        for joint in np.flatnonzero(np.abs(s - s_c) <= reach_m):
            pred = drag(xy, int(joint), carries)
            n = count_crossings_batch(pred)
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
