"""Ordered traversal of a trace graph through crossings (minimal bending, after mBEST).

The Voronoi trace (:mod:`assistdlo.perception.trace`) of a rope that crosses
itself or another rope is a graph with junctions; its endpoint-to-endpoint
geodesic skips every loop. :func:`traverse` turns the graph into one ordered
centreline per strand that goes *through* each crossing:

1. The graph (sorted neighbour lists built with numpy) is cut into *segments*:
   maximal chains whose inner nodes have degree 2, between junctions (degree >= 3)
   and ends (degree 1).
2. Junctions joined by a segment shorter than ``crossing_merge_widths`` rope
   widths are one *cluster* (an X crossing gives two degree-3 Voronoi nodes a
   short segment apart). A shallow crossing puts them farther apart: two
   clusters with an odd number of strand ends each, joined by a segment
   shorter than ``crossing_merge_odd_widths``, are one cluster too. Segments
   inside a cluster are dropped. A strand end within ``crossing_gap_widths``
   of a cluster (a dark seam at the crossing cut the mask) joins it.
3. Each remaining segment end at a cluster is a *port* with the direction in
   which the strand leaves the cluster and its width, both measured between
   ``crossing_dir_start_widths`` and ``crossing_dir_widths`` widths along the
   segment, past the junction's distortion (the width is twice the median
   inscribed radius, the Voronoi node's distance to the contour, there).
   Ports are paired by minimal bending: a maximum-weight matching
   (``networkx.max_weight_matching``, not called where the answer is certain)
   with weight ``max_bend - bend`` for each pair whose bending angle ``bend = angle(d_i, -d_j)`` is below
   ``crossing_max_bend_deg`` and whose widths differ by less than the factor
   ``crossing_width_ratio_max`` (width continuity: a thin cable touching a
   thick one does not continue as it). A T (a strand ending on another)
   pairs the two straight ports and leaves the third as an end.
4. Segments joined through paired ports are chains: each is one ordered path
   (a closed loop without ends is opened at its lowest port). Inside a cluster
   the path is the straight line between the two ports' junctions.
5. A cluster passed by ``k >= 2`` strand pairs holds ``k (k - 1) / 2``
   crossings. Each :class:`Crossing` names its pixel (the cluster centre), the
   two paths and the index along each path where it is passed. With depth,
   the strand nearer the camera (smaller median depth at its pass) is *over*.

Everything is deterministic: nodes, segments and ports are visited in index order.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import NamedTuple

import networkx as nx
import numpy as np

from assistdlo.perception.params import PerceptionParams, or_defaults
from assistdlo.perception.trace import Trace, _median

__all__ = ["Crossing", "Traversal", "crossing_over", "traverse"]


@dataclass(frozen=True)
class Crossing:
    """One crossing of two strand passes.

    Attributes
    ----------
    pixel_uv : tuple of float
        Cluster centre, pixels ``(u, v)``.
    paths : tuple of int
        Indices (into :attr:`Traversal.paths`) of the two passes' paths; equal for a
        self-crossing; ``-1`` for a strand of another cable that was not selected.
    positions : tuple of int
        Index along each path's points where it passes the crossing.
    over : int or None
        0 when the first pass is over (nearer the camera), 1 when the second is, None without depth.
    """

    pixel_uv: tuple[float, float]
    paths: tuple[int, int]
    positions: tuple[int, int]
    over: int | None = None

    @property
    def is_self(self) -> bool:
        """True when one path crosses itself."""
        return self.paths[0] == self.paths[1] >= 0

    def to_json(self) -> dict:
        return {
            "pixel_uv": [round(self.pixel_uv[0], 2), round(self.pixel_uv[1], 2)],
            "paths": list(self.paths),
            "positions": list(self.positions),
            "over": self.over,
        }


@dataclass(frozen=True)
class Traversal:
    """Ordered strands through crossings.

    Attributes
    ----------
    paths : tuple of ndarray, each (K_i, 2) float64
        One ordered centreline per strand, pixels ``(u, v)``, longest first.
    crossings : tuple of Crossing
    width_px : float
        Rope width used for the thresholds (twice the median inscribed radius).
    """

    paths: tuple[np.ndarray, ...]
    crossings: tuple[Crossing, ...]
    width_px: float

    @classmethod
    def empty(cls) -> Traversal:
        return cls((), (), 0.0)

    def length_px(self, i: int = 0) -> float:
        """Polyline length of path ``i``, pixels (0 when absent)."""
        if i >= len(self.paths) or len(self.paths[i]) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.paths[i], axis=0), axis=1).sum())

    def select(self, keep: list[int]) -> Traversal:
        """The paths ``keep`` (in that order) and every crossing they take part in, renumbered.

        A crossing with a strand that is not kept (another cable) names that
        strand as path ``-1`` at position ``-1``.
        """
        new = {old: k for k, old in enumerate(keep)}
        cr = []
        for c in self.crossings:
            if c.paths[0] not in new and c.paths[1] not in new:
                continue
            paths = tuple(new.get(p, -1) for p in c.paths)
            pos = tuple(i if p in new else -1 for p, i in zip(c.paths, c.positions, strict=True))
            cr.append(Crossing(c.pixel_uv, paths, pos, c.over))  # type: ignore[arg-type]
        return Traversal(tuple(self.paths[i] for i in keep), tuple(cr), self.width_px)

    def crossings_of(self, path: int) -> tuple[Crossing, ...]:
        """Every crossing that path ``path`` takes part in (with itself or another path)."""
        return tuple(c for c in self.crossings if path in c.paths)


class _Adjacency(NamedTuple):
    """The simple undirected graph of a trace's edges (self-loops and repeats dropped), as Python lists."""

    indptr: list[int]  # (N + 1,): node v's neighbours are cols[indptr[v]:indptr[v + 1]], ascending
    cols: list[int]
    deg: np.ndarray  # (N,) int, the number of distinct neighbours
    edges: np.ndarray  # (E', 2) int, the edges without self-loops, in their order


def _adjacency(edges: np.ndarray, n: int) -> _Adjacency:
    """Neighbour lists of the graph of ``edges`` (E, 2) on ``n`` nodes."""
    e = edges[edges[:, 0] != edges[:, 1]]
    key = np.concatenate([e[:, 0] * n + e[:, 1], e[:, 1] * n + e[:, 0]])  # both directions
    key.sort()  # by node, then by neighbour
    distinct = np.ones(len(key), dtype=bool)
    np.not_equal(key[1:], key[:-1], out=distinct[1:])
    row, col = np.divmod(key[distinct], n)
    deg = np.bincount(row, minlength=n)
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(deg, out=indptr[1:])
    return _Adjacency(indptr.tolist(), col.tolist(), deg, e)


def _first_neighbour(adj: _Adjacency, v: int) -> int:
    """``v``'s neighbour on its first edge in edge order (the first in networkx's adjacency)."""
    e = adj.edges
    row = int(((e[:, 0] == v) | (e[:, 1] == v)).nonzero()[0][0])
    return int(e[row, 1] if e[row, 0] == v else e[row, 0])


def _segments(adj: _Adjacency) -> list[list[int]]:
    """Maximal chains between nodes of degree != 2 (and pure cycles, opened at their lowest node).

    Chains start at every node of degree 1 or >= 3, in ascending order, along each of its
    edges in ascending neighbour order that no earlier chain took. A pure cycle (a component
    whose nodes all have degree 2) starts at its lowest node towards that node's first
    neighbour in edge order, the direction ``networkx.find_cycle`` takes.
    """
    indptr, cols = adj.indptr, adj.cols
    deg = adj.deg.tolist()
    segs: list[list[int]] = []
    # the chains' first and last edges: the only walked edges that touch a node of degree != 2,
    # so the only ones a later chain start can meet
    taken: set[tuple[int, int]] = set()
    for s in ((adj.deg != 2) & (adj.deg > 0)).nonzero()[0].tolist():
        for nb in cols[indptr[s]:indptr[s + 1]]:
            if (min(s, nb), max(s, nb)) in taken:
                continue
            chain, prev, cur = [s], s, nb
            while deg[cur] == 2 and cur != s:
                chain.append(cur)
                a = cols[indptr[cur]]
                prev, cur = cur, (cols[indptr[cur] + 1] if a == prev else a)
            taken.add((min(s, nb), max(s, nb)))
            taken.add((min(prev, cur), max(prev, cur)))
            chain.append(cur)
            segs.append(chain)
    on_chain = np.zeros(len(deg), dtype=bool)
    if segs:
        on_chain[np.fromiter(itertools.chain.from_iterable(segs), dtype=np.int64)] = True
    for c0 in ((adj.deg == 2) & ~on_chain).nonzero()[0].tolist():  # pure cycles, by lowest node
        if on_chain[c0]:
            continue
        cyc, prev, cur = [c0], c0, _first_neighbour(adj, c0)
        while cur != c0:
            cyc.append(cur)
            a = cols[indptr[cur]]
            prev, cur = cur, (cols[indptr[cur] + 1] if a == prev else a)
        on_chain[cyc] = True
        segs.append([*cyc, c0])
    return segs


def _seg_len(xy: np.ndarray) -> np.ndarray:
    """Cumulative arc length (K,) of a polyline (K, 2).

    ``concatenate([0], cumsum(norm(diff(xy), axis=1)))`` to the bit, in fewer calls.
    """
    out = np.zeros(len(xy))
    if len(xy) > 1:
        d = xy[1:] - xy[:-1]
        sq = d * d
        np.cumsum(np.sqrt(sq[:, 0] + sq[:, 1]), out=out[1:])
    return out


def _port_window(s: np.ndarray, width: float, pp: PerceptionParams) -> tuple[float, float]:
    """Arc-length window (d1, d2) of a segment, from its port, where its direction and width are read."""
    total = float(s[-1])
    return (min(pp.crossing_dir_start_widths * width, pp.crossing_dir_start_frac * total),
            min(pp.crossing_dir_widths * width, total))


def _port_width(radius: np.ndarray, s: np.ndarray, window: tuple[float, float]) -> float:
    """Twice the median inscribed radius (K,) of a segment's nodes in its port window, pixels."""
    d1, d2 = window
    r = radius[(s >= d1) & (s <= d2)]
    return 2.0 * _median(r if len(r) else radius)


def _port_direction(xy: np.ndarray, s: np.ndarray, window: tuple[float, float]) -> np.ndarray:
    """Unit direction (2,) in which a segment (K, 2), starting at its port, leaves the cluster."""
    u = np.interp(window, s, xy[:, 0])  # (2,): at d1 and d2
    v = np.interp(window, s, xy[:, 1])
    d = np.array([u[1] - u[0], v[1] - v[0]])
    n = float(np.hypot(d[0], d[1]))
    if n < 1e-9:
        d = xy[-1] - xy[0]
        n = float(np.hypot(d[0], d[1])) or 1.0
    return d / n


def _line(a: np.ndarray, b: np.ndarray, spacing: float) -> np.ndarray:
    """Points strictly between ``a`` and ``b`` (2,), at most ``spacing`` apart, shape (k, 2)."""
    n = math.ceil(float(np.hypot(*(b - a))) / max(spacing, 1e-6))
    if n <= 1:
        return np.zeros((0, 2))
    t = np.arange(1, n)[:, None] / n
    return a + t * (b - a)


def traverse(
    trace: Trace, params: PerceptionParams | None = None, width_px: float | None = None,
    depth_m: np.ndarray | None = None,
) -> Traversal:
    """Ordered strands and crossings of ``trace``'s pruned graph.

    Parameters
    ----------
    trace : Trace
    width_px : float, optional
        Rope width in pixels; default twice the median distance from the trace
        nodes to the contour samples.
    depth_m : ndarray, shape (H, W), optional
        Aligned depth (NaN or 0 invalid) to decide which strand is over at each crossing.
    """
    pp = or_defaults(params)
    if trace.is_empty or len(trace.edges) == 0:
        return Traversal.empty()
    nodes = trace.nodes_px
    radius = _radii(trace)  # (N,) inscribed radius of each node, pixels
    if width_px is None:
        width_px = 2.0 * _median(radius) if len(radius) else 1.0
    width = max(float(width_px), 1.0)
    adj = _adjacency(trace.edges, len(nodes))
    deg = adj.deg.tolist()
    segs = _segments(adj)
    # ----- clusters of junctions joined by short segments (union-find through networkx)
    merge = pp.crossing_merge_widths * width
    J = nx.Graph()
    J.add_nodes_from((adj.deg >= 3).nonzero()[0].tolist())
    # lengths only of the segments between two junctions: the only ones the merges look at
    lens = [float(_seg_len(nodes[sg])[-1]) if sg[0] != sg[-1] and deg[sg[0]] >= 3 and deg[sg[-1]] >= 3
            else math.inf for sg in segs]
    internal = [False] * len(segs)
    for k, sg in enumerate(segs):
        if lens[k] < merge:
            J.add_edge(sg[0], sg[-1])
            internal[k] = True
    cluster_of, members = _clusters(J)
    # a shallow crossing: two 3-port clusters farther apart; join odd clusters a short segment apart
    n_ports = [0] * len(members)
    for k, sg in enumerate(segs):
        if not internal[k]:
            for node in (sg[0], sg[-1]):
                if node in cluster_of:
                    n_ports[cluster_of[node]] += 1
    merge_odd = pp.crossing_merge_odd_widths * width
    joined = False
    for k in sorted(range(len(segs)), key=lambda k: lens[k]):
        a, b = segs[k][0], segs[k][-1]
        if lens[k] >= merge_odd:
            break  # sorted: no later segment is shorter
        if internal[k]:
            continue
        ca, cb = cluster_of[a], cluster_of[b]
        if ca != cb and n_ports[ca] % 2 == 1 and n_ports[cb] % 2 == 1:
            J.add_edge(a, b)
            internal[k] = True
            n_ports[ca] = n_ports[cb] = 0  # each cluster joins at most once
            joined = True
    if joined:
        cluster_of, members = _clusters(J)
    centre = [nodes[m].mean(axis=0) for m in members]
    # a strand end just short of a cluster (a dark seam at the crossing cut the mask) joins it
    ends = (adj.deg == 1).nonzero()[0].tolist()
    if ends and cluster_of:
        in_cluster = sorted(cluster_of)
        dist, near = _nearest(nodes[ends], nodes[in_cluster], [cluster_of[n] for n in in_cluster])
        for e, d, j in zip(ends, dist.tolist(), near.tolist(), strict=True):
            if d <= pp.crossing_gap_widths * width:
                cluster_of[e] = cluster_of[in_cluster[j]]
    # ----- ports: (segment, end) at a cluster, with their leaving direction
    ports: dict[int, list[tuple[int, int]]] = {ci: [] for ci in range(len(members))}
    for k, sg in enumerate(segs):
        if internal[k]:
            continue
        for end, node in ((0, sg[0]), (1, sg[-1])):
            if node in cluster_of:
                ports[cluster_of[node]].append((k, end))
    # the strand graph: (segment, end) nodes; a segment joins its two ends, a pairing two ports
    max_bend = math.radians(pp.crossing_max_bend_deg)
    passes: dict[int, list[tuple[tuple[int, int], tuple[int, int]]]] = {}
    partner: dict[tuple[int, int], tuple[int, int]] = {}  # port -> the port it is paired with
    seg_xy: dict[int, np.ndarray] = {}  # segment -> its nodes (K, 2) and radii (K,), from its first end
    seg_r: dict[int, np.ndarray] = {}
    for ci, pl in ports.items():
        if len(pl) < 2:
            continue
        dirs, widths = [], []
        for k, end in pl:
            if k not in seg_xy:
                seg_xy[k] = nodes[segs[k]]
            if k not in seg_r:
                seg_r[k] = radius[segs[k]]
            xy, r = (seg_xy[k], seg_r[k]) if end == 0 else (seg_xy[k][::-1], seg_r[k][::-1])
            s_len = _seg_len(xy)
            window = _port_window(s_len, width, pp)
            dirs.append(_port_direction(xy, s_len, window))
            widths.append(max(_port_width(r, s_len, window), 1.0))
        pairs = []
        for i in range(len(pl)):
            for j in range(i + 1, len(pl)):
                if pl[i][0] == pl[j][0]:
                    continue  # a segment's two ends at one cluster: a small loop, never paired to itself
                bend = math.acos(max(-1.0, min(1.0, -float(dirs[i] @ dirs[j]))))
                ratio = max(widths[i], widths[j]) / min(widths[i], widths[j])
                if bend < max_bend and ratio < pp.crossing_width_ratio_max:
                    pairs.append((i, j, max_bend - bend))
        for i, j in _matching(pairs):
            partner[pl[i]], partner[pl[j]] = pl[j], pl[i]
            passes.setdefault(ci, []).append((pl[i], pl[j]))
    # ----- chains: each component of the strand graph is a path or a cycle of alternating segment/pass edges
    spacing = pp.node_spacing_px
    chains: list[tuple[np.ndarray, dict[tuple[int, int], int]]] = []
    for order in _strand_walks([k for k in range(len(segs)) if not internal[k]], partner):
        pts: list[np.ndarray] = []
        at_pass: dict[tuple[int, int], int] = {}
        n_pts = 0
        for a, b in zip(order[::2], order[1::2], strict=False):
            k = a[0]
            if k not in seg_xy:
                seg_xy[k] = nodes[segs[k]]
            xy = seg_xy[k] if a[1] == 0 else seg_xy[k][::-1]
            if pts:
                gap = _line(pts[-1][-1], xy[0], spacing)
                at_pass[a] = n_pts + len(gap) // 2  # the index where this pass crosses its cluster
                pts.append(gap)
                n_pts += len(gap)
            pts.append(xy)
            n_pts += len(xy)
            at_pass[b] = n_pts - 1
        if not pts:
            continue
        path = np.concatenate(pts)
        if len(path) >= 2:
            chains.append((path, at_pass))
    if not chains:
        return Traversal.empty()
    lengths = [float(_seg_len(p)[-1]) for p, _ in chains]
    rank = sorted(range(len(chains)), key=lambda i: (-lengths[i], chains[i][0][0, 0], chains[i][0][0, 1]))
    keep = [i for i in rank if lengths[i] >= pp.min_trace_px]
    paths = tuple(chains[i][0] for i in keep)
    where: dict[tuple[int, int], tuple[int, int]] = {}  # port -> (path index, position)
    for new_i, old_i in enumerate(keep):
        for port, pos in chains[old_i][1].items():
            where[port] = (new_i, pos)
    crossings: list[Crossing] = []
    for ci in sorted(passes):
        pl = [p for p in passes[ci] if p[0] in where and p[1] in where]
        for x in range(len(pl)):
            for y in range(x + 1, len(pl)):
                (pa, ia), (pb, ib) = _pass_position(pl[x], where), _pass_position(pl[y], where)
                c = Crossing((float(centre[ci][0]), float(centre[ci][1])), (pa, pb), (ia, ib))
                crossings.append(c)
    if depth_m is not None:
        crossings = [crossing_over(c, paths, depth_m, width, pp) for c in crossings]
    return Traversal(paths, tuple(crossings), width)


def _clusters(J: nx.Graph) -> tuple[dict[int, int], list[list[int]]]:
    """Node -> cluster index and the clusters' sorted members, clusters ordered by lowest node."""
    cluster_of: dict[int, int] = {}
    members = sorted((sorted(c) for c in nx.connected_components(J)), key=lambda c: c[0])
    for ci, comp in enumerate(members):
        for n in comp:
            cluster_of[n] = ci
    return cluster_of, members


# A cluster with at most this many candidate pairs has its matchings enumerated (a few dozen at
# most for the 3-6 ports of a crossing); a larger one goes to networkx directly.
_ENUMERATE_MAX_PAIRS = 12
# The enumerated best matching is used only when it beats every other matching of most pairs by
# this much (radians of summed bending): far above the rounding of networkx's floating-point
# blossom algorithm, which can only then return the same matching. A nearer tie goes to networkx.
_UNIQUE_BEST_MARGIN_RAD = 1e-9


def _matching(pairs: list[tuple[int, int, float]]) -> list[tuple[int, int]]:
    """The pairs ``(i, j)`` (i < j, sorted) of a maximum-weight matching among those of most pairs.

    This is ``networkx.max_weight_matching(maxcardinality=True)`` of the pairs ``(i, j, weight)``
    (ascending), which is only called when the answer is not already certain: when no two pairs
    share a port, every pair is in the one matching of most pairs; a small cluster whose
    matchings, enumerated, have one clear best gives that one.
    """
    used = [p for i, j, _ in pairs for p in (i, j)]
    if len(set(used)) == len(used):
        return [(i, j) for i, j, _ in pairs]
    if len(pairs) <= _ENUMERATE_MAX_PAIRS:
        best = _clear_best_matching(pairs)
        if best is not None:
            return best
    M = nx.Graph()
    for i, j, w in pairs:
        M.add_edge(i, j, weight=w)
    return sorted(tuple(sorted(e)) for e in nx.max_weight_matching(M, maxcardinality=True))


def _clear_best_matching(pairs: list[tuple[int, int, float]]) -> list[tuple[int, int]] | None:
    """The matching of most pairs with the largest weight, or None when another one comes within
    :data:`_UNIQUE_BEST_MARGIN_RAD` of it (every matching enumerated, each once)."""
    found: list[tuple[int, float, list[int]]] = []  # (pairs in it, weight, pair indices)

    def grow(first: int, taken: int, weight: float, chosen: list[int]) -> None:
        found.append((len(chosen), weight, chosen))
        for e in range(first, len(pairs)):
            i, j, w = pairs[e]
            if not (taken >> i) & 1 and not (taken >> j) & 1:
                grow(e + 1, taken | (1 << i) | (1 << j), weight + w, [*chosen, e])

    grow(0, 0, 0.0, [])
    most = max(f[0] for f in found)
    ranked = sorted((f for f in found if f[0] == most), key=lambda f: -f[1])
    if len(ranked) > 1 and ranked[0][1] - ranked[1][1] <= _UNIQUE_BEST_MARGIN_RAD:
        return None
    return sorted((pairs[e][0], pairs[e][1]) for e in ranked[0][2])


def _strand_walks(
    kept: list[int], partner: dict[tuple[int, int], tuple[int, int]]
) -> list[list[tuple[int, int]]]:
    """The node order of each component of the strand graph, components by lowest node.

    Its nodes are the ends ``(k, 0)``, ``(k, 1)`` of the segments ``kept`` (ascending);
    each segment joins its two ends and ``partner`` pairs ports. A component is a path
    or a cycle whose edges alternate: a path is walked from its lower end, a cycle
    from its lowest node along that node's segment.
    """
    seen: set[tuple[int, int]] = set()
    walks = []
    for node in ((k, e) for k in kept for e in (0, 1)):
        if node in seen:
            continue  # ascending: the first unseen node is its component's lowest
        walk = _walk_from(node, partner)
        if walk[-1] != node and node in partner:  # a path through node: prepend the part behind it
            back = _walk_from(node, partner, via_pass=True)
            walk = back[::-1][:-1] + walk
            if walk[-1] < walk[0]:
                walk = walk[::-1]
        elif walk[-1] == node and len(walk) > 1:  # a cycle: back at the start
            walk = walk[:-1]
        seen.update(walk)
        walks.append(walk)
    return walks


def _walk_from(
    start: tuple[int, int], partner: dict[tuple[int, int], tuple[int, int]], via_pass: bool = False
) -> list[tuple[int, int]]:
    """Nodes from ``start``, alternating segment and pass edges (the first ``via_pass`` or along the
    segment), to a node without the next edge; a cycle ends with ``start`` again."""
    walk, cur, pass_next = [start], start, via_pass
    while True:
        if pass_next:
            if cur not in partner:
                return walk
            cur = partner[cur]
        else:
            cur = (cur[0], 1 - cur[1])
        walk.append(cur)
        if cur == start:
            return walk
        pass_next = not pass_next


def _nearest(q: np.ndarray, pts: np.ndarray, group: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Distance to and index of the nearest of ``pts`` (P, 2) for each of ``q`` (Q, 2): a k-d tree query.

    The few ends and junction nodes are compared all against all: the same distances,
    ``sqrt(du**2 + dv**2)``, to the bit. Where two nearest points at exactly the same distance
    have different ``group`` s (clusters), which one the tree returns matters, so the tree answers.
    """
    d = q[:, None, :] - pts[None, :, :]  # (Q, P, 2)
    sq = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]
    near = sq.argmin(axis=1)
    best = sq[np.arange(len(q)), near]
    tied = (sq == best[:, None]).sum(axis=1) > 1
    g = np.asarray(group)
    if tied.any() and any(len(set(g[sq[i] == best[i]].tolist())) > 1 for i in tied.nonzero()[0].tolist()):
        from scipy.spatial import cKDTree

        dist, idx = cKDTree(pts).query(q)
        return np.asarray(dist, dtype=np.float64), np.asarray(idx)
    return np.sqrt(best), near


def _pass_position(pair: tuple[tuple[int, int], tuple[int, int]], where: dict) -> tuple[int, int]:
    """(path, index) of a pass between two ports: the midpoint of the gap the walk filled there."""
    (pa, ia), (_, ib) = where[pair[0]], where[pair[1]]
    return pa, (ia + ib) // 2


def _radii(trace: Trace) -> np.ndarray:
    """Inscribed radius (N,) of each trace node: its distance to the nearest contour sample, pixels.

    The trace's own radii where it has them (its Voronoi nodes: the same value, to the bit);
    a k-d tree query of the contour samples for the rest.
    """
    from scipy.spatial import cKDTree

    if len(trace.contour_px) < 2 or len(trace.nodes_px) == 0:
        return np.full(len(trace.nodes_px), 0.5)
    if trace.radius_px is None or len(trace.radius_px) != len(trace.nodes_px):
        r, _ = cKDTree(trace.contour_px).query(trace.nodes_px)
        return np.asarray(r, dtype=np.float64)
    r = trace.radius_px.copy()
    miss = np.isnan(r)
    if miss.any():
        r[miss] = cKDTree(trace.contour_px).query(trace.nodes_px[miss])[0]
    return r


def crossing_over(
    c: Crossing, paths: tuple[np.ndarray, ...], depth_m: np.ndarray, width: float,
    params: PerceptionParams | None = None,
) -> Crossing:
    """``c`` with ``over`` set from the depth of each pass just beside the crossing.

    Each pass is sampled at its own path points between
    ``crossing_over_from_widths`` and ``crossing_over_to_widths`` widths of arc
    length from the crossing (outside the other strand, which covers the
    centre of both); the pass with the smaller median valid depth (nearer the
    camera) is over. Undecided (None) when either pass has no valid depth
    there or the two agree within ``crossing_over_min_m``.
    """
    pp = or_defaults(params)
    h, w = depth_m.shape
    meds = []
    for p, i in zip(c.paths, c.positions, strict=True):
        xy = paths[p]
        s = _seg_len(xy)
        ds = np.abs(s - s[min(i, len(s) - 1)])
        near = (ds >= pp.crossing_over_from_widths * width) & (ds <= pp.crossing_over_to_widths * width)
        uv = np.rint(xy[near]).astype(int)
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        d = depth_m[uv[ok, 1], uv[ok, 0]].astype(np.float64)
        d = d[np.isfinite(d) & (d > 0)]
        meds.append(_median(d) if len(d) else math.nan)
    if not all(map(math.isfinite, meds)) or abs(meds[0] - meds[1]) < pp.crossing_over_min_m:
        return c
    return Crossing(c.pixel_uv, c.paths, c.positions, 0 if meds[0] < meds[1] else 1)
