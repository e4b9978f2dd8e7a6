"""Ordered traversal through crossings: strands, crossing list, over/under (synthetic masks)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from assistdlo.params import load_params
from assistdlo.perception.trace import extract_trace
from assistdlo.perception.traverse import traverse

PP = load_params().perception


def _mask(polylines, shape=(300, 400), width=9) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    for pl in polylines:
        cv2.polylines(m, [np.rint(np.asarray(pl) * 16).astype(np.int32)], False, 1, width, shift=4)
    return m > 0


def _line(a, b, n=400) -> np.ndarray:
    t = np.linspace(0, 1, n)[:, None]
    return np.asarray(a, float) + t * (np.asarray(b, float) - np.asarray(a, float))


def _share_near(points: np.ndarray, curve: np.ndarray, tol: float = 3.0) -> float:
    return float(np.mean(cKDTree(curve).query(points)[0] <= tol))


@pytest.mark.parametrize("angle_deg", [90.0, 50.0, 30.0])
def test_two_strands_cross_once_and_each_path_goes_straight_through(angle_deg) -> None:
    c = np.array([200.0, 150.0])
    a = np.radians(angle_deg)
    d1, d2 = np.array([1.0, 0.0]), np.array([np.cos(a), np.sin(a)])
    l1, l2 = _line(c - 150 * d1, c + 150 * d1), _line(c - 120 * d2, c + 120 * d2)
    tv = traverse(extract_trace(_mask([l1, l2]), PP), PP)
    assert len(tv.paths) == 2 and len(tv.crossings) == 1
    # each ordered path lies on one line (through the crossing, not turning onto the other)
    on = sorted((_share_near(p, l1), _share_near(p, l2)) for p in tv.paths)
    assert on[0][1] >= 0.97 and on[1][0] >= 0.97, on
    # and covers it
    cov = max(_share_near(l1, p) for p in tv.paths), max(_share_near(l2, p) for p in tv.paths)
    assert min(cov) >= 0.95, cov
    x = tv.crossings[0]
    assert np.hypot(*(np.array(x.pixel_uv) - c)) < 0.5 * tv.width_px + 3.0
    assert sorted(x.paths) == [0, 1] and not x.is_self and x.over is None
    for p, i in zip(x.paths, x.positions, strict=True):  # the index along each path is at the crossing
        assert np.hypot(*(tv.paths[p][i] - c)) < tv.width_px


def test_a_self_loop_is_one_path_through_its_crossing() -> None:
    # an alpha loop: the curve crosses itself once
    t = np.linspace(-1.8, 1.8, 800)
    curve = np.column_stack([200 + 40 * t * (t**2 - 1), 60 + 60 * t**2])  # crosses itself at t = +-1
    m = _mask([curve], shape=(400, 400))
    tr = extract_trace(m, PP)
    tv = traverse(tr, PP)
    assert len(tv.paths) == 1 and len(tv.crossings) == 1 and tv.crossings[0].is_self
    assert _share_near(curve, tv.paths[0]) >= 0.97  # the whole loop, not the geodesic shortcut
    assert _share_near(curve, tr.nodes_px[tr.path]) < 0.8  # what the endpoint geodesic covers
    i, j = tv.crossings[0].positions
    assert abs(i - j) > 50  # two passes far apart along the path


def test_over_under_from_depth() -> None:
    l1, l2 = _line((40, 150), (360, 150)), _line((200, 20), (200, 280))
    m = _mask([l1, l2])
    depth = np.full(m.shape, 0.60, np.float32)
    horiz, vert = _mask([l1]), _mask([l2])
    depth[horiz] = 0.45
    depth[vert & ~horiz] = 0.42  # the vertical strand is nearer: over, everywhere including the centre
    tv = traverse(extract_trace(m, PP), PP, depth_m=depth)
    (x,) = tv.crossings
    over_path = tv.paths[x.paths[x.over]]
    assert _share_near(over_path, l2) >= 0.97
    tv2 = traverse(extract_trace(m, PP), PP, depth_m=np.where(vert & ~horiz, 0.48, depth).astype(np.float32))
    assert _share_near(tv2.paths[tv2.crossings[0].paths[tv2.crossings[0].over]], l1) >= 0.97


def test_a_dark_seam_at_the_crossing_does_not_break_it() -> None:
    l1, l2 = _line((40, 150), (360, 150)), _line((200, 20), (200, 280))
    m = _mask([l1, l2])
    m[140:161, 193:195] = False  # the under strand is cut by a 2 px seam beside the crossing
    tv = traverse(extract_trace(m, PP), PP)
    assert len(tv.crossings) == 1 and len(tv.paths) == 2


def test_a_t_junction_is_not_a_crossing_and_results_are_deterministic() -> None:
    l1, l2 = _line((40, 150), (360, 150)), _line((200, 150), (200, 280))
    m = _mask([l1, l2])
    a, b = traverse(extract_trace(m, PP), PP), traverse(extract_trace(m, PP), PP)
    assert len(a.crossings) == 0 and len(a.paths) == 2
    assert all(np.array_equal(p, q) for p, q in zip(a.paths, b.paths, strict=True))


def test_empty_mask_gives_an_empty_traversal() -> None:
    tv = traverse(extract_trace(np.zeros((50, 50), bool), PP), PP)
    assert tv.paths == () and tv.crossings == () and tv.length_px() == 0.0


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(10, 290), st.floats(10, 190)), min_size=2, max_size=7),
       st.integers(3, 12))
def test_traversal_invariants_on_random_polylines(points, width) -> None:
    m = _mask([np.array(points)], shape=(200, 300), width=width)
    tv = traverse(extract_trace(m, PP), PP)
    for p in tv.paths:
        assert p.ndim == 2 and p.shape[1] == 2 and np.all(np.isfinite(p))
        assert np.all((p >= -0.5) & (p <= np.array([299.5, 199.5])))
    lengths = [tv.length_px(i) for i in range(len(tv.paths))]
    assert lengths == sorted(lengths, reverse=True)  # longest first
    for c in tv.crossings:
        for path, pos in zip(c.paths, c.positions, strict=True):
            assert 0 <= path < len(tv.paths) and 0 <= pos < len(tv.paths[path])


def test_pairing_keeps_width_continuity_where_bending_alone_would_swap_cables() -> None:
    # a thin cable (5 px) bent into a V touches a thick one (15 px) bent into a Λ tip to tip:
    # by bending alone, thin-left continues straight into thick-right (bend ~0); by width it
    # cannot (15 / 5 > crossing_width_ratio_max) and each cable stays one path.
    m = np.zeros((300, 400), np.uint8)
    thin_pts = np.array([[20.0, 246.5], [200.0, 156.5], [380.0, 246.5]])
    thick_pts = np.array([[20.0, 53.5], [200.0, 143.5], [380.0, 53.5]])
    for pts, w in ((thin_pts, 5), (thick_pts, 15)):
        cv2.polylines(m, [np.rint(pts * 16).astype(np.int32)], False, 1, w, lineType=cv2.LINE_AA, shift=4)
    tv = traverse(extract_trace(m > 0, PP), PP)
    assert len(tv.paths) == 2
    for p in tv.paths:
        ends = sorted(np.rint(p[[0, -1], 1]).tolist())
        assert ends[1] - ends[0] < 10, ends  # both ends on the same cable (same side of the touch)


def test_over_under_thresholds_are_parameters() -> None:
    # depths 0.45 and 0.42 m beside the crossing differ by 30 mm: decided by default (1 mm),
    # undecided when crossing_over_min_m asks for 5 cm
    l1, l2 = _line((40, 150), (360, 150)), _line((200, 20), (200, 280))
    m = _mask([l1, l2])
    depth = np.full(m.shape, 0.60, np.float32)
    horiz, vert = _mask([l1]), _mask([l2])
    depth[horiz] = 0.45
    depth[vert & ~horiz] = 0.42
    tr = extract_trace(m, PP)
    assert traverse(tr, PP, depth_m=depth).crossings[0].over is not None
    strict = load_params(overrides={"perception": {"crossing_over_min_m": 0.05}}).perception
    assert traverse(tr, strict, depth_m=depth).crossings[0].over is None
    # sampling only beyond the strands' ends (50-60 widths away) finds no depth: undecided
    far = load_params(overrides={"perception": {"crossing_over_from_widths": 50.0,
                                                "crossing_over_to_widths": 60.0}}).perception
    assert traverse(tr, far, depth_m=depth).crossings[0].over is None


def test_port_matching_is_networkx_max_weight_matching() -> None:
    """The shortcuts (disjoint pairs, a clear enumerated best) give networkx's matching, ties included."""
    import networkx as nx

    from assistdlo.perception.traverse import _matching

    rng = np.random.default_rng(3)
    for _ in range(3000):
        n = int(rng.integers(2, 8))
        pairs = [(i, j, float(rng.choice([rng.uniform(0.0, 1.3), 0.25, 0.5, 1.0])))  # exact ties too
                 for i in range(n) for j in range(i + 1, n) if rng.random() < 0.5]
        if not pairs:
            continue
        M = nx.Graph()
        for i, j, w in pairs:
            M.add_edge(i, j, weight=w)
        ref = sorted(tuple(sorted(e)) for e in nx.max_weight_matching(M, maxcardinality=True))
        assert _matching(pairs) == ref, pairs


def test_a_closed_loop_is_opened_at_its_lowest_node_like_networkx_find_cycle() -> None:
    """A pure cycle runs from its lowest node towards that node's first neighbour in edge order."""
    import networkx as nx

    from assistdlo.perception.traverse import _adjacency, _segments

    rng = np.random.default_rng(4)
    for _ in range(200):
        k = int(rng.integers(3, 12))
        ids = rng.permutation(40)[:k]
        cyc = [(int(ids[i]), int(ids[(i + 1) % k])) for i in range(k)]
        edges = np.array([cyc[i][:: int(rng.choice([-1, 1]))] for i in rng.permutation(k)])
        G = nx.Graph()
        G.add_edges_from(edges.tolist())
        ref = [e[0] for e in nx.find_cycle(G, int(ids.min()))]
        assert _segments(_adjacency(edges, 40)) == [[*ref, ref[0]]]


def test_nearest_junction_is_the_kdtree_query() -> None:
    """The all-against-all nearest cluster node gives the tree's distances and clusters, ties included."""
    from assistdlo.perception.traverse import _nearest

    rng = np.random.default_rng(5)
    for k in range(2000):
        pts = rng.uniform(0, 40, (int(rng.integers(1, 20)), 2))
        q = rng.uniform(0, 40, (int(rng.integers(1, 10)), 2))
        if k % 2:  # half-pixel grids: exact ties
            pts, q = np.round(pts * 2) / 2, np.round(q * 2) / 2
        group = rng.integers(0, 4, len(pts))
        d_ref, i_ref = cKDTree(pts).query(q)
        d, i = _nearest(q, pts, group.tolist())
        assert d.tobytes() == np.asarray(d_ref, dtype=np.float64).tobytes()
        np.testing.assert_array_equal(group[i], group[i_ref])
