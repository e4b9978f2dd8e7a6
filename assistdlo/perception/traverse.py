"""Ordered traversal of a trace graph through crossings (minimal bending, after mBEST).

The Voronoi trace (:mod:`assistdlo.perception.trace`) of a rope that crosses
itself or another rope is a graph with junctions; its endpoint-to-endpoint
geodesic skips every loop. :func:`traverse` turns the graph into one ordered
centreline per strand that goes *through* each crossing:

1. The graph (``networkx``) is cut into *segments*: maximal chains whose inner
   nodes have degree 2, between junctions (degree >= 3) and ends (degree 1).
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
   (``networkx.max_weight_matching``) with weight ``max_bend - bend`` for each
   pair whose bending angle ``bend = angle(d_i, -d_j)`` is below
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

import math
from dataclasses import dataclass

import networkx as nx
import numpy as np

from assistdlo.perception.params import PerceptionParams, or_defaults
from assistdlo.perception.trace import Trace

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


def _segments(G: nx.Graph) -> list[list[int]]:
    """Maximal chains between nodes of degree != 2 (and pure cycles, opened at their lowest node)."""
    deg = dict(G.degree())
    segs: list[list[int]] = []
    seen_edges: set[tuple[int, int]] = set()
    for s in sorted(n for n, d in deg.items() if d != 2):
        for nb in sorted(G.neighbors(s)):
            if (min(s, nb), max(s, nb)) in seen_edges:
                continue
            chain, prev, cur = [s], s, nb
            seen_edges.add((min(s, nb), max(s, nb)))
            while deg[cur] == 2 and cur != s:
                chain.append(cur)
                a, b = G.neighbors(cur)
                nxt = b if a == prev else a
                seen_edges.add((min(cur, nxt), max(cur, nxt)))
                prev, cur = cur, nxt
            chain.append(cur)
            segs.append(chain)
    for comp in sorted((sorted(c) for c in nx.connected_components(G)), key=lambda c: c[0]):
        if all(deg[n] == 2 for n in comp) and len(comp) >= 3:  # a closed loop without junctions
            cyc = [e[0] for e in nx.find_cycle(G, comp[0])]
            segs.append([*cyc, cyc[0]])
    return segs


def _seg_len(xy: np.ndarray) -> np.ndarray:
    """Cumulative arc length (K,) of a polyline (K, 2)."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])


def _port_window(s: np.ndarray, width: float, pp: PerceptionParams) -> tuple[float, float]:
    """Arc-length window (d1, d2) of a segment, from its port, where its direction and width are read."""
    total = float(s[-1])
    return (min(pp.crossing_dir_start_widths * width, pp.crossing_dir_start_frac * total),
            min(pp.crossing_dir_widths * width, total))


def _port_width(radius: np.ndarray, s: np.ndarray, width: float, pp: PerceptionParams) -> float:
    """Twice the median inscribed radius (K,) of a segment's nodes in its port window, pixels."""
    d1, d2 = _port_window(s, width, pp)
    r = radius[(s >= d1) & (s <= d2)]
    return 2.0 * float(np.median(r if len(r) else radius))


def _port_direction(xy: np.ndarray, s: np.ndarray, width: float, pp: PerceptionParams) -> np.ndarray:
    """Unit direction (2,) in which a segment (K, 2), starting at its port, leaves the cluster."""
    d1, d2 = _port_window(s, width, pp)
    p1 = np.array([np.interp(d1, s, xy[:, 0]), np.interp(d1, s, xy[:, 1])])
    p2 = np.array([np.interp(d2, s, xy[:, 0]), np.interp(d2, s, xy[:, 1])])
    d = p2 - p1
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
        width_px = 2.0 * float(np.median(radius)) if len(radius) else 1.0
    width = max(float(width_px), 1.0)
    G = nx.Graph()
    G.add_edges_from(map(tuple, trace.edges.tolist()))
    G.remove_edges_from(nx.selfloop_edges(G))
    deg = dict(G.degree())
    segs = _segments(G)
    # ----- clusters of junctions joined by short segments (union-find through networkx)
    merge = pp.crossing_merge_widths * width
    J = nx.Graph()
    J.add_nodes_from(n for n, d in deg.items() if d >= 3)
    lens = [float(_seg_len(nodes[sg])[-1]) for sg in segs]
    internal = [False] * len(segs)
    for k, sg in enumerate(segs):
        a, b = sg[0], sg[-1]
        if a != b and deg[a] >= 3 and deg[b] >= 3 and lens[k] < merge:
            J.add_edge(a, b)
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
        if internal[k] or lens[k] >= merge_odd or a not in cluster_of or b not in cluster_of:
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
    ends = [n for n, d in deg.items() if d == 1]
    if ends and cluster_of:
        from scipy.spatial import cKDTree

        in_cluster = sorted(cluster_of)
        dist, near = cKDTree(nodes[in_cluster]).query(nodes[ends])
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
    S = nx.Graph()
    for k in range(len(segs)):
        if not internal[k]:
            S.add_edge((k, 0), (k, 1), kind="segment")
    max_bend = math.radians(pp.crossing_max_bend_deg)
    passes: dict[int, list[tuple[tuple[int, int], tuple[int, int]]]] = {}
    for ci, pl in ports.items():
        if len(pl) < 2:
            continue
        dirs, widths = [], []
        for k, end in pl:
            sg = segs[k] if end == 0 else segs[k][::-1]
            xy = nodes[sg]
            s = _seg_len(xy)
            dirs.append(_port_direction(xy, s, width, pp))
            widths.append(max(_port_width(radius[sg], s, width, pp), 1.0))
        M = nx.Graph()
        for i in range(len(pl)):
            for j in range(i + 1, len(pl)):
                if pl[i][0] == pl[j][0]:
                    continue  # a segment's two ends at one cluster: a small loop, never paired to itself
                bend = math.acos(max(-1.0, min(1.0, -float(dirs[i] @ dirs[j]))))
                ratio = max(widths[i], widths[j]) / min(widths[i], widths[j])
                if bend < max_bend and ratio < pp.crossing_width_ratio_max:
                    M.add_edge(i, j, weight=max_bend - bend)
        for i, j in sorted(tuple(sorted(e)) for e in nx.max_weight_matching(M, maxcardinality=True)):
            S.add_edge(pl[i], pl[j], kind="pass", cluster=ci)
            passes.setdefault(ci, []).append((pl[i], pl[j]))
    # ----- chains: each component of S is a path or a cycle of alternating segment/pass edges
    spacing = pp.node_spacing_px
    chains: list[tuple[np.ndarray, dict[tuple[int, int], int]]] = []
    for comp in sorted((sorted(c) for c in nx.connected_components(S)), key=lambda c: c[0]):
        sub = S.subgraph(comp)
        ends = [n for n in comp if sub.degree(n) == 1]
        start = ends[0] if ends else comp[0]
        order = [start]
        prev = None
        # a cycle: leave the start along its segment edge so the walk alternates
        cur = start
        while True:
            nbrs = [n for n in sorted(sub.neighbors(cur)) if n != prev]
            if not ends and prev is None:
                nbrs = [(cur[0], 1 - cur[1])]
            if not nbrs or (nbrs[0] == start):
                break
            prev, cur = cur, nbrs[0]
            order.append(cur)
        pts: list[np.ndarray] = []
        at_pass: dict[tuple[int, int], int] = {}
        n_pts = 0
        for a, b in zip(order[::2], order[1::2], strict=False):
            k = a[0]
            sg = segs[k] if a[1] == 0 else segs[k][::-1]
            xy = nodes[sg]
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


def _pass_position(pair: tuple[tuple[int, int], tuple[int, int]], where: dict) -> tuple[int, int]:
    """(path, index) of a pass between two ports: the midpoint of the gap the walk filled there."""
    (pa, ia), (_, ib) = where[pair[0]], where[pair[1]]
    return pa, (ia + ib) // 2


def _radii(trace: Trace) -> np.ndarray:
    """Inscribed radius (N,) of each trace node: its distance to the nearest contour sample, pixels."""
    from scipy.spatial import cKDTree

    if len(trace.contour_px) < 2 or len(trace.nodes_px) == 0:
        return np.full(len(trace.nodes_px), 0.5)
    r, _ = cKDTree(trace.contour_px).query(trace.nodes_px)
    return np.asarray(r, dtype=np.float64)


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
        meds.append(float(np.median(d)) if len(d) else math.nan)
    if not all(map(math.isfinite, meds)) or abs(meds[0] - meds[1]) < pp.crossing_over_min_m:
        return c
    return Crossing(c.pixel_uv, c.paths, c.positions, 0 if meds[0] < meds[1] else 1)
