"""Voronoi trace extraction: rope mask ``M`` -> ordered 2D trace nodes.

Steps (paper, "DLO Trace Extraction"):

1. Sparse contour samples ``C``: every ``contour_step_px``-th point of every
   contour of ``M`` (outer boundaries and the boundaries of holes, i.e. loops),
   from ``cv2.findContours``.
2. ``scipy.spatial.Voronoi(C)`` (Qhull options: scipy's default ``Qbb Qc Qz``
   plus ``Q5``, see :data:`QHULL_OPTIONS`). A vertex is kept when it lies inside ``M``;
   an edge when both endpoints and its interior samples lie inside ``M``.
   Interior samples: at least ``edge_samples`` per edge and at least one per
   pixel of edge length, so a long edge cannot jump a gap between two strands.
   All the inside tests are one vectorised lookup.
3. Graph ``G`` (``scipy.sparse`` CSR, Euclidean edge lengths). For each
   connected component, the endpoints are the pair of (approximately) maximum
   geodesic distance: a double Dijkstra sweep (``scipy.sparse.csgraph``), exact
   on trees, plus one more sweep that can only lengthen the pair on graphs
   with loops.
4. Terminal branches other than the endpoints' are pruned iteratively (only
   degree-1 nodes are ever removed, so loops at crossings survive). A
   terminal branch at least ``max(min_branch_px, min_branch_widths x rope
   width)`` long is kept: it is a strand that leaves the image or emerges from
   under a crossing, which the paper's single trace would drop (Voronoi spurs
   are shorter than one rope width). Both 0 gives the paper's single trace.
5. Edges longer than ``node_spacing_px`` are resampled, so consecutive nodes
   along the trace are at most that far apart.

Multiple components (a rope cut by an occluder or leaving and re-entering the
image) are all traced when their geodesic length is at least
``min_trace_px``; ``Trace.paths`` holds one ordered path per component,
longest first, ``Trace.path`` the longest.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import chain
from typing import NamedTuple

import cv2
import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import QhullError, Voronoi, cKDTree

from assistdlo.perception.mask import check_mask
from assistdlo.perception.params import PerceptionParams, or_defaults

__all__ = [
    "QHULL_OPTIONS",
    "MedialGraph", "Trace", "contour_samples", "extract_trace", "medial_graph", "prune_graph", "trace_graph",
    "voronoi_graph",
]


# scipy's default Voronoi options (Qbb: scale the lifted coordinate, Qc: keep coplanar points,
# Qz: a point at infinity for cocircular input) plus Q5: skip Qhull's final outer-plane check
# (qh_check_maxout), which only updates its precision bookkeeping (the maximum outer plane and the
# coplanar sets), not the Delaunay facets the Voronoi vertices and ridges come from. About 10 % of
# the Qhull time; identical vertices and ridges, to the bit, on 1560 contour sets (synthetic, sim and
# real-photo masks, contour steps 2-4) and in the test suite (docs/perception.md, "Trace speed").
QHULL_OPTIONS = "Qbb Qc Qz Q5"


def _empty_int(shape: tuple[int, ...]) -> np.ndarray:
    return np.zeros(shape, dtype=np.int64)


@dataclass(frozen=True)
class Trace:
    """The rope trace of one mask.

    Attributes
    ----------
    nodes_px : ndarray, shape (K, 2), float64
        Node pixel coordinates ``(u, v)``. The nodes of ``paths`` come first,
        in path order; nodes only on loops or on kept terminal branches
        (strands leaving the image) follow, connected through ``edges``.
    edges : ndarray, shape (E, 2), int
        Node index pairs of the pruned graph (path edges and loop edges).
    path : ndarray, shape (P,), int
        Node indices of the longest component's path, endpoint to endpoint.
    paths : tuple of ndarray
        One ordered path per traced component, longest first.
    contour_px : ndarray, shape (C, 2), float64
        The sparse contour samples fed to Voronoi (for overlays).
    radius_px : ndarray, shape (K,), float64, or None
        Each node's inscribed radius (its distance to the nearest contour sample, pixels)
        where :func:`medial_graph` knew it: NaN for the nodes inserted by resampling, None
        for a trace built without radii (the traversal then queries them).
    """

    nodes_px: np.ndarray
    edges: np.ndarray
    path: np.ndarray
    paths: tuple[np.ndarray, ...] = ()
    contour_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    radius_px: np.ndarray | None = None

    @classmethod
    def empty(cls, contour_px: np.ndarray | None = None) -> Trace:
        c = np.zeros((0, 2)) if contour_px is None else contour_px
        return cls(np.zeros((0, 2)), _empty_int((0, 2)), _empty_int((0,)), (), c)

    @property
    def is_empty(self) -> bool:
        return len(self.nodes_px) == 0

    @property
    def endpoints(self) -> np.ndarray:
        """Pixel coordinates of the main path's two ends, shape (2, 2) (empty: (0, 2))."""
        if len(self.path) == 0:
            return np.zeros((0, 2))
        return self.nodes_px[[self.path[0], self.path[-1]]]

    def path_length_px(self, path: np.ndarray | None = None) -> float:
        """Polyline length of ``path`` (default the main path), pixels."""
        p = self.path if path is None else path
        if len(p) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.nodes_px[p], axis=0), axis=1).sum())


def contour_samples(mask: np.ndarray, step_px: int) -> np.ndarray:
    """Every ``step_px``-th boundary pixel of every contour (outer and hole), shape (C, 2) (u, v)."""
    m = np.ascontiguousarray(check_mask(mask)).view(np.uint8)  # no copy: findContours only reads it
    contours, _ = cv2.findContours(m, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    step = max(1, int(step_px))
    parts = [c[::step, 0, :] for c in contours if len(c) >= 3]
    if not parts:
        return np.zeros((0, 2))
    return np.concatenate(parts).astype(np.float64)


def _inside(mask: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Whether points (N, 2) (u, v) round to a pixel of ``mask``, shape (N + 1,).

    False outside the image. The extra last entry is False, so that index -1
    (Qhull's vertex at infinity) reads as outside.
    """
    h, w = mask.shape
    uv = np.rint(pts).astype(np.int64)  # (N, 2); a negative index wraps to a huge unsigned one
    in_image = uv.view(np.uint64) < np.array([w, h], dtype=np.uint64)
    idx = (in_image[:, 0] & in_image[:, 1]).nonzero()[0]
    ok = np.zeros(len(pts) + 1, dtype=bool)
    ok[idx] = mask.ravel()[uv[idx, 1] * w + uv[idx, 0]]
    return ok


def _ridges(vor: Voronoi) -> np.ndarray:
    """``vor.ridge_vertices`` as an (R, 2) int array (one flat pass over scipy's list of pairs)."""
    rv = vor.ridge_vertices
    flat = np.fromiter(chain.from_iterable(rv), dtype=np.int64)
    if len(flat) != 2 * len(rv):  # every 2-D ridge is a segment; keep a general fallback anyway
        return np.asarray([r for r in rv if len(r) == 2], dtype=np.int64).reshape(-1, 2)
    return flat.reshape(-1, 2)


def _row_norm(d: np.ndarray) -> np.ndarray:
    """Row lengths (N,) of ``d`` (N, 2): ``np.linalg.norm(d, axis=1)`` to the bit, without its overhead."""
    sq = d * d
    return np.sqrt(sq[:, 0] + sq[:, 1])


class MedialGraph(NamedTuple):
    """The Voronoi medial-axis graph of one mask (:func:`medial_graph`)."""

    nodes_px: np.ndarray  # (V, 2) float64, pixel (u, v)
    edges: np.ndarray  # (E, 2) int, indices into nodes_px
    lengths_px: np.ndarray  # (E,) float64
    radius_px: np.ndarray  # (V,) float64, distance of each node to its nearest contour sample


def _empty_graph() -> MedialGraph:
    return MedialGraph(np.zeros((0, 2)), _empty_int((0, 2)), np.zeros(0), np.zeros(0))


def _vertex_radius_sq(vor: Voronoi, ridges: np.ndarray, vin: np.ndarray) -> np.ndarray:
    """Squared distance of every Voronoi vertex to its nearest input point, shape (V,) (inf where not ``vin``).

    ``vin`` (V + 1,) bool marks the vertices wanted; its last entry, read for index -1
    (the vertex at infinity), is False.

    A Voronoi vertex is the centre of an empty circle through the input points
    of its ridges, so the nearest sample is one of them: the minimum over the
    (at most a few) ridge points equals a k-d tree query over all samples, to
    the bit once rooted (the same ``du**2 + dv**2``), without building the tree.
    ``sqrt`` is correctly rounded and monotonic, so the root of the minimum is
    the minimum of the roots: the caller draws it once per vertex it keeps.
    """
    v = ridges[:, _RIDGE_END].ravel()  # (4R,): each ridge's two vertices, each with both input points it separates
    s = vor.ridge_points[:, _RIDGE_SITE].ravel()
    keep = vin[v]  # vin (V + 1,): index -1 (the vertex at infinity) reads False
    v = v[keep]
    d = vor.vertices[v] - vor.points[s[keep]]  # (K, 2)
    sq = np.full(len(vor.vertices), np.inf)
    np.minimum.at(sq, v, d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    return sq


# column picks that list a ridge's (vertex, input point) pairs: (end 0, site 0), (0, 1), (1, 0), (1, 1)
_RIDGE_END = np.array([0, 0, 1, 1])
_RIDGE_SITE = np.array([0, 1, 0, 1])


def medial_graph(mask: np.ndarray, contour_px: np.ndarray, edge_samples: int) -> MedialGraph:
    """Voronoi vertices and edges of ``contour_px`` that lie inside ``mask``, with their radii.

    ``mask`` is (H, W) bool; ``contour_px`` (C, 2) the contour samples (u, v).
    """
    if len(contour_px) < 4:
        return _empty_graph()
    try:
        vor = Voronoi(contour_px, qhull_options=QHULL_OPTIONS)
    except (QhullError, ValueError):
        return _empty_graph()  # degenerate (collinear) samples: a one-pixel line has no medial axis
    verts = vor.vertices  # (V, 2)
    all_ridges = _ridges(vor)
    vin = _inside(mask, verts)  # (V + 1,): False for index -1, the vertex at infinity
    ends_in = vin[all_ridges]  # (R, 2)
    ridges = all_ridges[ends_in[:, 0] & ends_in[:, 1]]
    if len(ridges) == 0:
        return _empty_graph()
    a = verts[ridges[:, 0]]
    d = verts[ridges[:, 1]] - a  # (R, 2)
    length = _row_norm(d)
    # samples per edge (>= 1: a zero-length edge's one sample is its inside end)
    n = np.maximum(max(int(edge_samples), 1), np.ceil(length).astype(np.int64))
    start = n.cumsum() - n
    k1 = np.arange(1, int(start[-1] + n[-1]) + 1) - np.repeat(start, n)  # 1..n within each edge
    t = k1 / np.repeat(n + 1.0, n)  # (S,), = (k + 1.0) / (n + 1.0)
    px = np.rint(np.repeat(a, n, axis=0) + t[:, None] * np.repeat(d, n, axis=0)).astype(np.int64)  # (S, 2)
    # both ends of every edge are inside the image, so its samples are too: a flat lookup, no bounds
    sample_in = mask.ravel()[px[:, 1] * mask.shape[1] + px[:, 0]]
    good = np.logical_and.reduceat(sample_in, start)  # (R,): every sample of the edge inside
    ridges, length = ridges[good], length[good]
    used = np.zeros(len(verts) + 1, dtype=bool)  # np.unique(ridges, return_inverse=True) without the sort
    used[ridges.ravel()] = True
    radius_sq = _vertex_radius_sq(vor, all_ridges, used)
    used = used[:-1]
    new_id = used.cumsum() - 1
    return MedialGraph(verts[used], new_id[ridges], length, np.sqrt(radius_sq[used]))


def voronoi_graph(
    mask: np.ndarray, contour_px: np.ndarray, edge_samples: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Voronoi vertices and edges of ``contour_px`` that lie inside ``mask``.

    Returns
    -------
    nodes_px : (V, 2) float64
    edges : (E, 2) int, indices into ``nodes_px``
    lengths : (E,) float64, pixels
    """
    return medial_graph(mask, contour_px, edge_samples)[:3]


def _argmax_finite(dist: np.ndarray) -> np.ndarray:
    """Per row of ``dist`` (k, n), the index of the farthest reachable node."""
    return np.argmax(np.where(np.isfinite(dist), dist, -1.0), axis=1)


def _walk(pred: np.ndarray, source: int, target: int) -> list[int]:
    """Node indices from ``source`` to ``target`` along Dijkstra's predecessor row ``pred`` (n,)."""
    prev = pred.tolist()  # one conversion; indexing a list per step is cheaper than numpy scalars
    path = [target]
    while path[-1] != source:
        path.append(prev[path[-1]])
    return path[::-1]


def _median(x: np.ndarray) -> float:
    """``np.median`` of a non-empty finite 1-D array, to the bit (mean of the two middle values for even n)."""
    h = len(x) // 2
    if len(x) % 2:
        return float(np.partition(x, h)[h])
    part = np.partition(x, (h - 1, h))
    return float((part[h - 1] + part[h]) / 2.0)


class _Peeled(NamedTuple):
    """What :func:`_peel` removed: the forest hanging off the core."""

    core: np.ndarray  # (n,) bool, the surviving nodes
    removed: list[int]  # removed nodes, in removal order
    parent: list[int]  # per node: its last live neighbour when removed (-1: none, or never removed)
    weight: list[float]  # per node: the weight of the edge to that parent


def _peel(alive: np.ndarray, G: csr_matrix, prot: np.ndarray) -> _Peeled:
    """Remove unprotected nodes of degree <= 1 until none is left (a queue over the CSR graph).

    The surviving set does not depend on the removal order, so this equals
    peeling leaf layers one by one; it costs one step per removed node. The
    removed nodes form trees, each joined to the core by at most one edge
    (two would close a cycle, which peeling never removes), so every removed
    node's path to the core is unique: it runs through the parents recorded here.
    """
    indptr, indices, data = G.indptr.tolist(), G.indices.tolist(), G.data.tolist()
    keep = alive.tolist()
    prot_l = prot.tolist()
    row_len = G.indptr[1:] - G.indptr[:-1]
    deg = row_len.tolist()
    parent = [-1] * len(keep)
    weight = [0.0] * len(keep)
    removed = []
    stack = (alive & (row_len <= 1) & ~prot).nonzero()[0].tolist()
    while stack:
        i = stack.pop()
        if not keep[i]:
            continue
        keep[i] = False
        removed.append(i)
        for pos in range(indptr[i], indptr[i + 1]):
            j = indices[pos]
            if keep[j]:  # at most one: i had degree <= 1
                parent[i], weight[i] = j, data[pos]
                deg[j] -= 1
                if deg[j] <= 1 and not prot_l[j]:
                    stack.append(j)
    return _Peeled(np.array(keep, dtype=bool), removed, parent, weight)


def _core_distance(peeled: _Peeled) -> tuple[np.ndarray, list[int]]:
    """Geodesic distance (n,) of every node to the core (0 on it, inf where unreachable) and predecessors.

    Walks the peeled forest from the core outwards (reverse removal order), so
    each distance is summed in the same order as a multi-source Dijkstra from the
    core would (the path is unique), to the bit.
    """
    dist = np.where(peeled.core, 0.0, np.inf).tolist()
    parent, weight = peeled.parent, peeled.weight
    for i in reversed(peeled.removed):
        p = parent[i]
        if p >= 0:
            dist[i] = dist[p] + weight[i]
    return np.array(dist), parent


def prune_graph(
    n_nodes: int,
    edges: np.ndarray,
    protected: set[int],
    lengths: np.ndarray,
    min_branch: float,
    G: csr_matrix | None = None,
) -> np.ndarray:
    """Iteratively remove terminal branches whose leaf is not ``protected``.

    Every unprotected degree-1 node is removed until none is left; what remains
    (the *core*) is the paths between protected nodes and every cycle. With
    ``min_branch > 0`` terminal branches are then given back, longest first,
    when they are at least ``min_branch`` pixels long: a branch runs from its
    leaf along the shortest path towards the core until it meets a node already
    kept (the core or a longer branch), so short spurs on a kept branch stay
    pruned.

    Parameters
    ----------
    G : csr_matrix, optional
        The symmetric weighted graph of ``edges`` (built here when omitted).

    Returns
    -------
    ndarray, shape (n_nodes,), bool
        Surviving nodes.
    """
    e0, e1 = edges[:, 0], edges[:, 1]
    alive = np.zeros(n_nodes, dtype=bool)
    alive[e0] = True
    alive[e1] = True
    prot = np.zeros(n_nodes, dtype=bool)
    prot[list(protected)] = True
    if G is None:
        G = _symmetric(n_nodes, edges, lengths)
    peeled = _peel(alive, G, prot)
    core = peeled.core
    n_core = np.count_nonzero(core)
    if min_branch <= 0 or n_core == 0 or n_core == np.count_nonzero(alive):  # core is a subset of alive
        return core
    dist, pred = _core_distance(peeled)
    degree = np.bincount(e0, minlength=n_nodes) + np.bincount(e1, minlength=n_nodes)
    leaves = (alive & ~core & (degree == 1) & np.isfinite(dist)).nonzero()[0]
    keep = core.copy()
    for leaf in leaves[(-dist[leaves]).argsort(kind="stable")].tolist():
        if dist[leaf] < min_branch:
            break  # sorted: no later leaf is far enough from the core either
        chain, cur = [], leaf
        while not keep[cur]:
            chain.append(cur)
            cur = pred[cur]
        if dist[leaf] - dist[cur] >= min_branch:
            keep[chain] = True
    return keep


def _symmetric(n: int, edges: np.ndarray, lengths: np.ndarray) -> csr_matrix:
    """Symmetric CSR adjacency with edge lengths (coincident vertices stay connected).

    The canonical CSR (column indices sorted in each row) is built directly; a
    graph with repeated edges or self-loops goes through ``coo_matrix.tocsr``,
    which sums them.
    """
    w = np.maximum(lengths, 1e-9)
    w2 = np.concatenate([w, w])
    ij = np.concatenate([edges, edges[:, ::-1]])  # (2E, 2): both directions
    i2, j2 = ij[:, 0], ij[:, 1]
    key = i2 * n + j2  # row-major entry key: one stable sort orders rows, then columns (= lexsort)
    order = key.argsort(kind="stable")
    key_s = key[order]
    if len(order) > 1 and (key_s[1:] == key_s[:-1]).any():
        return coo_matrix((w2, (i2, j2)), shape=(n, n)).tocsr()
    indptr = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(np.bincount(i2, minlength=n), out=indptr[1:])
    return csr_matrix((w2[order], j2[order].astype(np.int32), indptr), shape=(n, n))


def extract_trace(mask: np.ndarray, params: PerceptionParams | None = None) -> Trace:
    """Trace the rope in ``mask`` (H, W) bool.

    Returns an empty :class:`Trace` for an empty or all-background mask.
    """
    pp = or_defaults(params)
    m = check_mask(mask)
    if pp.mask_erode_px > 0:
        k = 2 * int(pp.mask_erode_px) + 1
        m = cv2.erode(m.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
    contour = contour_samples(m, pp.contour_step_px)
    g = medial_graph(m, contour, pp.edge_samples)
    return trace_graph(g.nodes_px, g.edges, g.lengths_px, contour, pp, radius_px=g.radius_px)


def trace_graph(
    nodes: np.ndarray,
    edges: np.ndarray,
    lengths: np.ndarray,
    contour: np.ndarray,
    pp: PerceptionParams,
    radius_px: np.ndarray | None = None,
) -> Trace:
    """Endpoints, pruning, ordering and resampling of a medial-axis graph (steps 3-5).

    Parameters
    ----------
    nodes : (V, 2) float, pixel (u, v)
    edges : (E, 2) int
    lengths : (E,) float, pixels
    contour : (C, 2) float, the mask's contour samples (for the rope width)
    radius_px : (V,) float, optional
        Each node's distance to the nearest contour sample (:func:`medial_graph` has it);
        queried from a k-d tree of ``contour`` when omitted.
    """
    if len(edges) == 0:
        return Trace.empty(contour)
    n = len(nodes)
    G = _symmetric(n, edges, lengths)
    # G is symmetric, so directed=True gives the undirected distances without scipy's extra transpose
    d_first = dijkstra(G, directed=True, indices=[0])  # (1, n)
    if np.isfinite(d_first).all():  # one component (node 0 reaches every node): no labelling needed
        n_comp, comp = 1, np.zeros(n, dtype=np.int32)
        comp_nodes, comp_edges = np.array([n]), np.array([len(edges)])
        comp_len = lengths.cumsum()[-1:]  # summed in edge order, as bincount does
    else:
        # G is symmetric: its strong components are the undirected ones, without scipy's transpose
        n_comp, comp = connected_components(G, directed=True, connection="strong")
        comp_nodes = np.bincount(comp, minlength=n_comp)
        edge_comp = comp[edges[:, 0]]
        comp_edges = np.bincount(edge_comp, minlength=n_comp)
        comp_len = np.bincount(edge_comp, weights=lengths, minlength=n_comp)
    first = np.full(n_comp, -1, dtype=np.int64)
    first[comp[::-1]] = np.arange(n)[::-1]  # lowest node index of each component
    comps: list[tuple[float, list[int]]] = []
    cand = ((comp_nodes >= 2) & (comp_len >= pp.min_trace_px)).nonzero()[0]
    if len(cand):
        # double sweep, all components at once (one Dijkstra call per sweep)
        d0 = d_first if n_comp == 1 else dijkstra(G, directed=True, indices=first[cand])
        a = _argmax_finite(d0)
        d1, p1 = dijkstra(G, directed=True, indices=a, return_predecessors=True)
        b = _argmax_finite(d1)
        d_ab = d1[np.arange(len(cand)), b]
        cyc = comp_edges[cand] >= comp_nodes[cand]  # components with a cycle: one more sweep
        d2 = p2 = None
        if cyc.any():
            d2, p2 = dijkstra(G, directed=True, indices=b[cyc], return_predecessors=True)
            c2 = _argmax_finite(d2)
        k_cyc = 0
        for k in range(len(cand)):
            path, length = None, float(d_ab[k])
            if cyc[k]:
                d_bc = float(d2[k_cyc, c2[k_cyc]])
                if d_bc > length + 1e-9:
                    path, length = _walk(p2[k_cyc], int(b[k]), int(c2[k_cyc])), d_bc
                k_cyc += 1
            if length >= pp.min_trace_px:
                comps.append((length, path or _walk(p1[k], int(a[k]), int(b[k]))))
    if not comps:
        return Trace.empty(contour)
    comps.sort(key=lambda x: (-x[0], x[1][0]))
    protected = {p[0] for _, p in comps} | {p[-1] for _, p in comps}
    min_branch = float(pp.min_branch_px)
    if pp.min_branch_widths > 0:
        main = np.asarray(comps[0][1])
        if radius_px is None:
            radius, _ = cKDTree(contour).query(nodes[main])  # inscribed radius along the main path
        else:
            radius = radius_px[main]
        min_branch = max(min_branch, pp.min_branch_widths * 2.0 * _median(radius))
    alive = prune_graph(n, edges, protected, lengths, min_branch, G)
    if n_comp > 1:
        traced = np.zeros(n_comp, dtype=bool)
        traced[[comp[p[0]] for _, p in comps]] = True
        alive &= traced[comp]
    # order: path nodes first (in order), then the remaining survivors (loops)
    on_path = np.zeros(n, dtype=bool)
    path_nodes = np.fromiter(chain.from_iterable(p for _, p in comps), dtype=np.int64)
    on_path[path_nodes] = True
    order = np.concatenate([path_nodes, (alive & ~on_path).nonzero()[0]])
    new_id = np.full(n, -1, dtype=np.int64)
    new_id[order] = np.arange(len(order))
    keep_e = alive[edges[:, 0]] & alive[edges[:, 1]]
    e = new_id[edges[keep_e]]
    radius = None if radius_px is None else radius_px[order]
    return _resample(nodes[order], e, [len(p) for _, p in comps], pp.node_spacing_px, contour, radius)


def _resample(
    nodes: np.ndarray, edges: np.ndarray, path_lens: list[int], spacing: float, contour: np.ndarray,
    radius: np.ndarray | None = None,
) -> Trace:
    """Insert nodes on edges longer than ``spacing`` and splice them into the paths (vectorised).

    The paths are consecutive runs of ``nodes``: path k is the next ``path_lens[k]`` nodes, in
    walking order, and each step between two of them is one of ``edges``; the other nodes follow.
    The output lists every path with the nodes inserted on its steps (in walking order), then the
    other nodes, then the nodes inserted on the other edges (in edge order). ``radius`` (N,), the
    nodes' inscribed radii, goes with them (NaN for the inserted nodes).
    """
    ends = np.cumsum(path_lens).tolist()
    paths = [np.arange(e - ln, e) for e, ln in zip(ends, path_lens, strict=True)]
    if spacing <= 0 or len(edges) == 0:
        return Trace(nodes, edges, paths[0], tuple(paths), contour, radius)
    n, n_edges, n_path = len(nodes), len(edges), ends[-1]
    ei, ej = edges[:, 0], edges[:, 1]
    a = nodes[ei]
    d = nodes[ej] - a  # (E, 2)
    length = _row_norm(d)
    extra = np.maximum(np.ceil(length / spacing - 1e-9).astype(np.int64) - 1, 0)  # new nodes per edge
    n_new = int(extra.sum())
    if n_new == 0:
        return Trace(nodes, edges, paths[0], tuple(paths), contour, radius)
    start = extra.cumsum() - extra
    edge_of = np.repeat(np.arange(n_edges), extra)
    k = np.arange(n_new) - start[edge_of]  # 0..extra-1 within each edge, from ei towards ej
    t = (k + 1.0) / (extra[edge_of] + 1.0)
    new_px = a[edge_of] + t[:, None] * d[edge_of]  # (n_new, 2)
    # the step leaving path node i is the edge between i and i + 1 (first such edge if repeated)
    lo = np.minimum(ei, ej)
    cand = ((np.abs(ei - ej) == 1) & (lo < n_path - 1)).nonzero()[0][::-1]
    step_edge = np.full(n_path, -1, dtype=np.int64)
    step_edge[lo[cand]] = cand
    step_edge[np.asarray(ends) - 1] = -1  # a path's last node starts no step
    on_step = step_edge >= 0
    steps = step_edge[on_step]
    emitted = np.ones(n_path, dtype=np.int64)  # output nodes per path node: itself + its step's new nodes
    emitted[on_step] += extra[steps]
    pos = emitted.cumsum() - emitted  # output position of each path node
    tail = n_path + int(extra[steps].sum())  # first position after the paths
    pos_orig = np.concatenate([pos, np.arange(tail, tail + n - n_path)])
    is_step = np.zeros(n_edges, dtype=bool)
    is_step[steps] = True
    fwd = ei < ej
    other = np.where(is_step, 0, extra)
    base = np.where(  # output position of each edge's k = 0 node; a reversed step counts down
        is_step,
        pos[np.minimum(lo, n_path - 1)] + np.where(fwd, 1, extra),
        tail + n - n_path + other.cumsum() - other,
    )
    pos_new = base[edge_of] + np.where((is_step & ~fwd)[edge_of], -k, k)
    out = np.empty((n + n_new, 2))
    out[pos_orig] = nodes
    out[pos_new] = new_px
    # each edge becomes the chain ei, its new nodes, ej: consecutive pairs of one flat sequence
    size = extra + 2
    off = size.cumsum() - size
    seq = np.empty(n_new + 2 * n_edges, dtype=np.int64)
    seq[off] = pos_orig[ei]
    seq[off + size - 1] = pos_orig[ej]
    seq[off[edge_of] + 1 + k] = pos_new
    link = np.ones(len(seq) - 1, dtype=bool)
    link[off[1:] - 1] = False  # no pair across two chains
    out_edges = np.empty((int(np.count_nonzero(link)), 2), dtype=np.int64)
    out_edges[:, 0] = seq[:-1][link]
    out_edges[:, 1] = seq[1:][link]
    first = pos[np.asarray(ends) - np.asarray(path_lens)].tolist()
    last = pos[np.asarray(ends) - 1].tolist()
    out_paths = tuple(np.arange(f, la + 1) for f, la in zip(first, last, strict=True))
    out_radius = None
    if radius is not None:
        out_radius = np.full(len(out), np.nan)
        out_radius[pos_orig] = radius
    return Trace(out, out_edges, out_paths[0], out_paths, contour, out_radius)
