"""Voronoi trace extraction on masks drawn with known centrelines (cv2.polylines)."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from assistdlo.errors import InputError
from assistdlo.params import PerceptionParams, load_params
from assistdlo.perception.skeleton import skeleton_trace
from assistdlo.perception.trace import Trace, contour_samples, extract_trace, prune_graph

H, W = 360, 640
PP = load_params().perception


def draw(centreline: np.ndarray, width: int = 10, closed: bool = False, shape=(H, W)) -> np.ndarray:
    """Rasterise a thick polyline (sub-pixel vertices, shift=4) -> bool mask."""
    m = np.zeros(shape, np.uint8)
    pts = np.rint(centreline * 16).astype(np.int32)
    cv2.polylines(m, [pts], closed, 1, thickness=width, lineType=cv2.LINE_8, shift=4)
    return m > 0


def s_curve(n: int = 2000) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)
    return np.column_stack([40 + 560 * t, 180 + 100 * np.sin(3 * np.pi * t)])


def figure_eight(n: int = 3000) -> np.ndarray:
    s = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([320 + 200 * np.sin(s), 180 + 100 * np.sin(2 * s)])


def precision_recall(nodes: np.ndarray, centreline: np.ndarray, tol: float = 3.0) -> tuple[float, float]:
    d_nodes, _ = cKDTree(centreline).query(nodes)
    d_line, _ = cKDTree(nodes).query(centreline)
    return float(np.mean(d_nodes <= tol)), float(np.mean(d_line <= tol))


@pytest.mark.parametrize("width", [6, 10, 16])
def test_s_curve_trace_matches_centreline(width: int) -> None:
    cl = s_curve()
    tr = extract_trace(draw(cl, width), PP)
    prec, rec = precision_recall(tr.nodes_px, cl)
    assert prec >= 0.99 and rec >= 0.99, (prec, rec)
    assert len(tr.paths) == 1
    # every node is on the main path: a single open curve keeps no side branch
    assert len(tr.path) == len(tr.nodes_px)
    # consecutive path nodes no farther apart than node_spacing_px
    steps = np.linalg.norm(np.diff(tr.nodes_px[tr.path], axis=0), axis=1)
    assert steps.max() <= PP.node_spacing_px + 1e-9
    # endpoints near the curve's ends (within the half-width plus the end-cap corner)
    ends = tr.endpoints
    d0 = min(np.linalg.norm(ends - cl[0], axis=1))
    d1 = min(np.linalg.norm(ends - cl[-1], axis=1))
    assert d0 <= width and d1 <= width, (d0, d1)
    # the path length is the curve length up to the end caps and the pixel-level zig-zag
    # of Voronoi vertices (a few per cent)
    true_len = np.linalg.norm(np.diff(cl, axis=0), axis=1).sum()
    assert abs(tr.path_length_px() - true_len) <= 0.05 * true_len + width


def test_path_is_ordered_along_the_curve() -> None:
    cl = s_curve()
    tr = extract_trace(draw(cl), PP)
    _, idx = cKDTree(cl).query(tr.nodes_px[tr.path])
    steps = np.diff(idx)
    # monotone parameter along the curve, in one direction or the other
    assert np.mean(steps >= 0) > 0.97 or np.mean(steps <= 0) > 0.97


def test_figure_eight_loop_survives_pruning() -> None:
    cl = figure_eight()
    tr = extract_trace(draw(cl, 10, closed=True), PP)
    prec, rec = precision_recall(tr.nodes_px, cl)
    assert prec >= 0.99 and rec >= 0.99, (prec, rec)
    # a closed curve crossing itself: the pruned graph keeps its cycles (E >= V)
    assert len(tr.edges) >= len(tr.nodes_px)
    # both lobes are covered: nodes on the left and on the right of the crossing
    assert (tr.nodes_px[:, 0] < 200).any() and (tr.nodes_px[:, 0] > 440).any()


def test_open_loop_with_crossing_keeps_the_loop() -> None:
    """A rope that crosses itself once (a trochoid loop) and has two free ends."""
    th = np.linspace(-np.pi, np.pi, 3000)
    cl = np.column_stack([320 + 80 * th - 130 * np.sin(th), 190 - 120 * np.cos(th)])
    tr = extract_trace(draw(cl, 10), PP)
    prec, rec = precision_recall(tr.nodes_px, cl)
    assert prec >= 0.98 and rec >= 0.98, (prec, rec)
    assert len(tr.edges) >= len(tr.nodes_px)  # a tree has V - 1 edges: at least one cycle
    ends = tr.endpoints
    assert min(ends[:, 0]) < 80 and max(ends[:, 0]) > 560


def test_spurs_are_pruned() -> None:
    """A short bump on a straight rope is not traced; the main path stays straight."""
    cl = np.column_stack([np.linspace(50, 590, 600), np.full(600, 180.0)])
    m = draw(cl, 10)
    cv2.rectangle(m.view(np.uint8), (300, 170), (306, 160), 1, -1)  # bump above the rope
    tr = extract_trace(m, PP)
    assert np.all(np.abs(tr.nodes_px[:, 1] - 180) <= 3.0), tr.nodes_px[:, 1].min()
    assert len(tr.path) == len(tr.nodes_px)


def test_long_terminal_branches_are_kept_short_ones_pruned() -> None:
    """A T junction, stem 40 px = 4 rope widths: kept by default (3 widths), pruned otherwise."""
    bar = np.column_stack([np.linspace(50, 590, 600), np.full(600, 180.0)])
    stem = np.column_stack([np.full(200, 320.0), np.linspace(180, 140, 200)])
    m = draw(bar, 10) | draw(stem, 10)
    default = extract_trace(m, PP)
    assert default.nodes_px[:, 1].min() <= 150  # the stem is rope (e.g. a strand leaving the image)
    stem_nodes = default.nodes_px[default.nodes_px[:, 1] < 170]
    assert np.all(np.abs(stem_nodes[:, 0] - 320) <= 3)
    paper = replace(PP, min_branch_widths=0.0, min_branch_px=0.0)
    assert extract_trace(m, paper).nodes_px[:, 1].min() >= 175  # the paper's single trace
    longer = replace(PP, min_branch_widths=0.0, min_branch_px=60.0)
    assert extract_trace(m, longer).nodes_px[:, 1].min() >= 175
    shorter = replace(PP, min_branch_widths=0.0, min_branch_px=20.0)
    assert extract_trace(m, shorter).nodes_px[:, 1].min() <= 150


def test_multiple_components_are_all_traced_longest_first() -> None:
    a = np.column_stack([np.linspace(40, 400, 400), np.full(400, 100.0)])
    b = np.column_stack([np.linspace(100, 300, 300), np.full(300, 260.0)])
    tr = extract_trace(draw(a) | draw(b), PP)
    assert len(tr.paths) == 2
    assert np.all(np.abs(tr.nodes_px[tr.paths[0], 1] - 100) <= 2)
    assert np.all(np.abs(tr.nodes_px[tr.paths[1], 1] - 260) <= 2)
    assert tr.path_length_px(tr.paths[0]) > tr.path_length_px(tr.paths[1])


def test_component_shorter_than_min_trace_is_ignored() -> None:
    a = np.column_stack([np.linspace(40, 400, 400), np.full(400, 100.0)])
    speck = np.array([[500.0, 300.0], [505.0, 300.0]])  # ~5 px long: below min_trace_px
    tr = extract_trace(draw(a) | draw(speck), PP)
    assert len(tr.paths) == 1
    assert tr.nodes_px[:, 0].max() < 420


def test_empty_and_degenerate_masks_give_empty_traces() -> None:
    for m in (np.zeros((H, W), bool), np.ones((4, 4), bool), np.eye(50, dtype=bool)):
        tr = extract_trace(m, PP)
        assert isinstance(tr, Trace) and tr.is_empty
        assert tr.nodes_px.shape == (0, 2) and tr.edges.shape == (0, 2) and tr.path.shape == (0,)
        assert tr.endpoints.shape == (0, 2)


def test_all_foreground_mask_is_not_a_rope_error() -> None:
    tr = extract_trace(np.ones((H, W), bool), PP)
    assert isinstance(tr, Trace)  # a full rectangle has a medial axis; no exception


def test_uint8_mask_equals_bool_mask() -> None:
    m = draw(s_curve())
    a, b = extract_trace(m, PP), extract_trace(m.astype(np.uint8) * 255, PP)
    np.testing.assert_array_equal(a.nodes_px, b.nodes_px)
    np.testing.assert_array_equal(a.edges, b.edges)


def test_trace_is_deterministic() -> None:
    m = draw(figure_eight(), closed=True)
    a, b = extract_trace(m, PP), extract_trace(m.copy(), PP)
    assert a.nodes_px.tobytes() == b.nodes_px.tobytes()
    assert a.edges.tobytes() == b.edges.tobytes()


@pytest.mark.parametrize(
    ("mask", "match"),
    [
        (np.zeros((10, 10), np.float32), "dtype bool or uint8"),
        (np.zeros((10, 10, 3), bool), "2-D"),
        ([[True, False]], "numpy array"),
    ],
)
def test_bad_masks_raise_input_error(mask, match: str) -> None:
    with pytest.raises(InputError, match=match):
        extract_trace(mask, PP)


def test_contour_samples_spacing() -> None:
    cl = np.column_stack([np.linspace(50, 590, 600), np.full(600, 180.0)])
    c = contour_samples(draw(cl, 10), 3)
    # perimeter ~ 2 * 540 + 2 * 10 px, one sample per 3 px
    assert 330 <= len(c) <= 400, len(c)


def test_prune_graph_keeps_cycles_and_protected_paths() -> None:
    # a triangle 0-1-2 with a tail 2-3-4 and a spur 1-5; protect 4
    edges = np.array([[0, 1], [1, 2], [2, 0], [2, 3], [3, 4], [1, 5]])
    alive = prune_graph(6, edges, {4}, np.ones(6), 0.0)
    assert alive.tolist() == [True, True, True, True, True, False]
    alive = prune_graph(6, edges, set(), np.ones(6), 0.0)
    assert alive.tolist() == [True, True, True, False, False, False]


@settings(max_examples=25, deadline=None)
@given(
    x0=st.floats(20, 200), y0=st.floats(20, 340), x1=st.floats(420, 620), y1=st.floats(20, 340),
    width=st.integers(5, 14),
)
def test_nodes_lie_inside_the_mask_and_near_the_segment(x0, y0, x1, y1, width) -> None:
    cl = np.column_stack([np.linspace(x0, x1, 500), np.linspace(y0, y1, 500)])
    m = draw(cl, width)
    tr = extract_trace(m, PP)
    u, v = np.rint(tr.nodes_px).astype(int).T
    assert m[v, u].all()
    prec, rec = precision_recall(tr.nodes_px, cl)
    assert prec >= 0.97 and rec >= 0.97, (prec, rec)


def test_params_object_types() -> None:
    assert isinstance(PP, PerceptionParams)
    tr = extract_trace(draw(s_curve()))  # default params
    assert not tr.is_empty


def test_skeletonize_baseline_agrees_with_voronoi() -> None:
    """The benchmark's baseline (skimage skeleton + the same pruning) traces the same curves."""
    for cl, closed in ((s_curve(), False), (figure_eight(), True)):
        m = draw(cl, 10, closed=closed)
        sk = skeleton_trace(m, PP)
        prec, rec = precision_recall(sk.nodes_px, cl)
        assert prec >= 0.97 and rec >= 0.97, (prec, rec)
        vo = extract_trace(m, PP)
        d, _ = cKDTree(sk.nodes_px).query(vo.nodes_px)
        assert np.mean(d <= 2.0) >= 0.97
    assert len(sk.edges) >= len(sk.nodes_px)  # the figure-eight's cycles survive there too


def test_medial_graph_radius_equals_a_kdtree_query_to_the_bit() -> None:
    """The Voronoi-vertex radius (min over its ridge points) is exactly the nearest contour sample."""
    from assistdlo.perception.trace import medial_graph

    for m in (draw(s_curve(), 10), draw(figure_eight(), 12, closed=True)):
        c = contour_samples(m, PP.contour_step_px)
        g = medial_graph(m, c, PP.edge_samples)
        ref, _ = cKDTree(c).query(g.nodes_px)
        assert len(g.nodes_px) > 100
        np.testing.assert_array_equal(g.radius_px, ref)
        # and the trace with the k-d tree query gives the same bytes
        from assistdlo.perception.trace import trace_graph

        a = trace_graph(g.nodes_px, g.edges, g.lengths_px, c, PP, radius_px=g.radius_px)
        b = trace_graph(g.nodes_px, g.edges, g.lengths_px, c, PP)
        assert a.nodes_px.tobytes() == b.nodes_px.tobytes() and a.edges.tobytes() == b.edges.tobytes()


def test_repeated_edges_and_self_loops_are_summed_like_scipy() -> None:
    """The direct CSR build falls back to coo_matrix.tocsr (which sums) on repeated edges."""
    from scipy.sparse import coo_matrix

    from assistdlo.perception.trace import _symmetric

    for edges in (np.array([[0, 1], [1, 2], [2, 0]]), np.array([[0, 1], [1, 0], [2, 2], [1, 2]])):
        w = np.arange(1.0, len(edges) + 1)
        g = _symmetric(3, edges, w)
        i2, j2 = np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]]
        ref = coo_matrix((np.r_[w, w], (i2, j2)), shape=(3, 3)).tocsr()
        np.testing.assert_array_equal(g.indptr, ref.indptr)
        np.testing.assert_array_equal(g.indices, ref.indices)
        np.testing.assert_array_equal(g.data, ref.data)


def _random_masks(n: int, seed: int = 0) -> list[np.ndarray]:
    """Seeded thick random polylines (open and closed, 1-3 strands, widths 2-24 px)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        m = np.zeros((H, W), np.uint8)
        for _ in range(rng.integers(1, 4)):
            pts = np.cumsum(rng.normal(0, 30, (rng.integers(3, 12), 2)), axis=0) + np.array([W / 2, H / 2])
            cv2.polylines(m, [pts.astype(np.int32)], bool(rng.integers(0, 2)), 255, int(rng.integers(2, 25)))
        out.append(m > 0)
    return out


def test_qhull_options_give_scipys_default_voronoi_to_the_bit() -> None:
    """Q5 (no final outer-plane check) leaves the Voronoi vertices and ridges of contour samples unchanged."""
    from scipy.spatial import Voronoi

    from assistdlo.perception.trace import QHULL_OPTIONS

    checked = 0
    for m in [*_random_masks(30), draw(figure_eight(), 12, closed=True)]:
        for step in (2, 3, 4):
            c = contour_samples(m, step)
            if len(c) < 4:
                continue
            ref, ours = Voronoi(c), Voronoi(c, qhull_options=QHULL_OPTIONS)
            assert ours.vertices.tobytes() == ref.vertices.tobytes()
            assert ours.ridge_points.tobytes() == ref.ridge_points.tobytes()
            assert ours.ridge_vertices == ref.ridge_vertices
            checked += 1
    assert checked >= 80


def test_core_distance_equals_multi_source_dijkstra_to_the_bit() -> None:
    """The peeled forest's distances and predecessors are what Dijkstra from the core gives."""
    from scipy.sparse.csgraph import dijkstra

    from assistdlo.perception.trace import _core_distance, _peel, _symmetric, medial_graph

    for m in _random_masks(12, seed=1):
        g = medial_graph(m, contour_samples(m, PP.contour_step_px), PP.edge_samples)
        n = len(g.nodes_px)
        G = _symmetric(n, g.edges, g.lengths_px)
        alive = np.zeros(n, bool)
        alive[g.edges.ravel()] = True
        prot = np.zeros(n, bool)
        prot[np.flatnonzero(alive)[:: max(1, n // 3)]] = True  # a few protected nodes keep a core
        peeled = _peel(alive, G, prot)
        dist, pred = _core_distance(peeled)
        ref, ref_pred = dijkstra(G, directed=True, indices=np.flatnonzero(peeled.core), min_only=True,
                                 return_predecessors=True)[:2]
        assert dist.tobytes() == ref.tobytes()
        off = np.isfinite(ref) & ~peeled.core
        np.testing.assert_array_equal(np.asarray(pred)[off], ref_pred[off])


def test_resampled_paths_walk_the_unresampled_paths() -> None:
    """Resampling inserts nodes on the path edges only, in walking order, at most node_spacing_px apart."""
    sparse = replace(PP, node_spacing_px=0.0)
    for m in [*_random_masks(10, seed=2), draw(figure_eight(), 12, closed=True)]:
        a, b = extract_trace(m, sparse), extract_trace(m, PP)
        assert len(a.paths) == len(b.paths)
        for pa, pb in zip(a.paths, b.paths, strict=True):
            xa, xb = a.nodes_px[pa], b.nodes_px[pb]
            assert np.linalg.norm(np.diff(xb, axis=0), axis=1).max() <= PP.node_spacing_px + 1e-9
            # the original path nodes appear in order, and every inserted node lies on the step it splits
            at = [int(np.flatnonzero((xb == x).all(axis=1))[0]) for x in xa]
            assert at == sorted(at) and at[0] == 0 and at[-1] == len(xb) - 1
            for k in range(len(at) - 1):
                seg = xb[at[k] : at[k + 1] + 1]
                d = xa[k + 1] - xa[k]
                cross = (seg[:, 0] - xa[k, 0]) * d[1] - (seg[:, 1] - xa[k, 1]) * d[0]
                assert np.abs(cross).max() <= 1e-6 * max(1.0, float(d @ d))
        assert len(b.edges) >= len(a.edges) and len(b.nodes_px) >= len(a.nodes_px)


def test_trace_radii_are_the_kdtree_query_and_the_traversal_is_the_same_without_them() -> None:
    """Trace.radius_px (the Voronoi nodes' radii, NaN on resampled nodes) is the k-d tree query, to the bit."""
    from dataclasses import replace as dc_replace

    from assistdlo.perception.traverse import traverse

    for m in [*_random_masks(8, seed=5), draw(figure_eight(), 12, closed=True)]:
        tr = extract_trace(m, PP)
        if tr.is_empty:
            continue
        known = ~np.isnan(tr.radius_px)
        assert known.sum() >= len(tr.nodes_px) // 2
        ref, _ = cKDTree(tr.contour_px).query(tr.nodes_px[known])
        assert tr.radius_px[known].tobytes() == ref.tobytes()
        a, b = traverse(tr, PP), traverse(dc_replace(tr, radius_px=None), PP)
        assert [p.tobytes() for p in a.paths] == [p.tobytes() for p in b.paths]
        assert a.crossings == b.crossings and a.width_px == b.width_px
