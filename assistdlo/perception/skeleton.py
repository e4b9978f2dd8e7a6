"""The benchmark baseline: scikit-image skeletonisation with the identical graph stage.

Every public DLO tracker we know skeletonises the mask with scikit-image
(TrackDLO with the ``zha`` method, FASTDLO and DLOFTBs with ``lee``; mBEST with
its own copy of it; none uses Voronoi): docs/perception.md, "Skeleton choice".
:func:`skeleton_trace` puts that skeleton through the
same endpoints / pruning / ordering as the Voronoi trace
(:func:`~assistdlo.perception.trace.trace_graph`), so
``benchmarks/perception.py`` compares the two medial-axis steps alone.
"""

from __future__ import annotations

import numpy as np

from assistdlo.perception.mask import check_mask
from assistdlo.perception.params import PerceptionParams, or_defaults
from assistdlo.perception.trace import Trace, contour_samples, trace_graph

__all__ = ["skeleton_graph", "skeleton_trace"]

def skeleton_graph(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel graph of ``skimage.morphology.skeletonize(mask)``: the trackers' usual skeleton step.

    Nodes are skeleton pixels; edges join 8-neighbours, except a diagonal whose
    two pixels already meet through a 4-neighbour (no 3-cycles at corners).
    Returns ``(nodes (V, 2) (u, v), edges (E, 2), lengths (E,))``.
    """
    from skimage.morphology import skeletonize

    sk = skeletonize(check_mask(mask))
    h, w = sk.shape
    idx = np.full((h + 2, w + 2), -1, dtype=np.int64)  # padded index image
    vv, uu = np.nonzero(sk)
    idx[vv + 1, uu + 1] = np.arange(len(vv))
    c = idx[1:-1, 1:-1]
    pairs, lens = [], []
    for dv, du, diag in ((0, 1, False), (1, 0, False), (1, 1, True), (1, -1, True)):
        nb = idx[1 + dv : h + 1 + dv, 1 + du : w + 1 + du]
        ok = (c >= 0) & (nb >= 0)
        if diag:  # skip when the two pixels are joined through a shared 4-neighbour
            ok &= (idx[1 : h + 1, 1 + du : w + 1 + du] < 0) & (idx[1 + dv : h + 1 + dv, 1 : w + 1] < 0)
        pairs.append(np.column_stack([c[ok], nb[ok]]))
        lens.append(np.full(int(ok.sum()), np.sqrt(2.0) if diag else 1.0))
    nodes = np.column_stack([uu, vv]).astype(np.float64)
    return nodes, np.concatenate(pairs).astype(np.int64), np.concatenate(lens)


def skeleton_trace(mask: np.ndarray, params: PerceptionParams | None = None) -> Trace:
    """The same trace with ``skeletonize`` in place of Voronoi (benchmark baseline)."""
    pp = or_defaults(params)
    m = check_mask(mask)
    nodes, edges, lengths = skeleton_graph(m)
    contour = contour_samples(m, pp.contour_step_px) if pp.min_branch_widths > 0 else np.zeros((0, 2))
    return trace_graph(nodes, edges, lengths, contour, pp)
