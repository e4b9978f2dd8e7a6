"""Accuracy of the perception pipeline against synthetic ground truth.

Metrics
-------
trace precision
    share of trace nodes within ``tol_px`` of the projected *visible* centreline;
trace recall
    share of visible centreline samples within ``tol_px`` of a trace node;
cloud error
    mean distance (m) from the points to the true centreline polyline;
coverage
    share of (all) true centreline samples within ``tol_m`` of a point.

Distances to a polyline are computed against the polyline resampled at a
tenth of its spacing, which bounds the discretisation error to 5% of the
sample spacing (< 0.1 px, < 0.1 mm here).

The scenes come from :mod:`assistdlo.sim.scene` (this module lives in ``sim`` because
it needs the simulator; the pipeline itself never does). The functions read the
``[sim]`` and ``[perception]`` sections (:class:`SceneConfig`; the aggregate
:class:`~assistdlo.params.Params` is one). The colour segmenter is prompted
like the paper's labelled reference images: on a *different* seeded scene of
the same rope (seed 1000), at ``n_prompts`` points evenly spaced along its
visible centreline.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
from scipy.spatial import cKDTree

from assistdlo.params import load_params
from assistdlo.perception.params import PerceptionParams
from assistdlo.perception.pipeline import Observation, RopeEstimator
from assistdlo.perception.segment import ColourModelSegmenter
from assistdlo.perception.single import draw_overlay
from assistdlo.sim import scene as scenes
from assistdlo.sim.params import SimParams
from assistdlo.types import RopeState

__all__ = [
    "SceneConfig",
    "SceneResult",
    "cloud_metrics",
    "densify",
    "evaluate_scene",
    "plot_top_view",
    "plot_trace_stages",
    "prompt_points",
    "reference_segmenter",
    "trace_metrics",
]


def densify(polyline: np.ndarray, factor: int = 10) -> np.ndarray:
    """Insert ``factor - 1`` points between consecutive rows of ``polyline`` (N, D)."""
    p = np.asarray(polyline, dtype=np.float64)
    if len(p) < 2:
        return p
    t = np.arange(factor)[None, :, None] / factor
    seg = p[:-1, None, :] + t * (p[1:] - p[:-1])[:, None, :]  # (N-1, factor, D)
    return np.concatenate([seg.reshape(-1, p.shape[1]), p[-1:]])


def trace_metrics(
    nodes_px: np.ndarray, centreline_px: np.ndarray, visible: np.ndarray, tol_px: float = 3.0
) -> tuple[float, float]:
    """(precision, recall) of trace nodes (K, 2) against the visible centreline (N, 2)."""
    vis = np.asarray(visible, bool)
    if vis.sum() == 0 or len(nodes_px) == 0:
        return (float("nan") if len(nodes_px) == 0 else 0.0), (float("nan") if vis.sum() == 0 else 0.0)
    px = np.asarray(centreline_px, dtype=np.float64)
    pair = vis[:-1] & vis[1:]  # fill only between consecutive visible samples
    a, b = px[:-1][pair], px[1:][pair]
    t = (np.arange(10) / 10.0)[None, :, None]
    dense = np.concatenate([(a[:, None] + t * (b - a)[:, None]).reshape(-1, 2), px[vis]])
    d_nodes, _ = cKDTree(dense).query(nodes_px)
    d_line, _ = cKDTree(nodes_px).query(centreline_px[vis])
    return float(np.mean(d_nodes <= tol_px)), float(np.mean(d_line <= tol_px))


def cloud_metrics(points: np.ndarray, centreline: np.ndarray, tol_m: float = 0.01) -> tuple[float, float]:
    """(mean distance m from points to the centreline, coverage of the centreline within tol_m)."""
    if len(points) == 0:
        return float("nan"), 0.0
    d_pts, _ = cKDTree(densify(centreline)).query(points)
    d_cl, _ = cKDTree(points).query(centreline)
    return float(d_pts.mean()), float(np.mean(d_cl <= tol_m))


def prompt_points(centreline_px: np.ndarray, visible: np.ndarray, n: int = 6) -> np.ndarray:
    """``n`` prompt pixels (n, 2) evenly spaced along the visible centreline (a labeller's clicks)."""
    idx = np.flatnonzero(visible)
    if len(idx) == 0:
        return np.zeros((0, 2))
    pick = idx[np.linspace(0, len(idx) - 1, n + 2).round().astype(int)[1:-1]]
    return centreline_px[pick]


class SceneConfig(Protocol):
    """The sections a synthetic-scene evaluation reads (:class:`~assistdlo.params.Params` is one)."""

    @property
    def sim(self) -> SimParams: ...

    @property
    def perception(self) -> PerceptionParams: ...


def reference_segmenter(
    rope: str, params: SceneConfig, seed: int = 1000, n_prompts: int = 6
) -> ColourModelSegmenter:
    """A colour segmenter prompted on a reference scene of ``rope`` (an s-curve, ``seed``), left view.

    The reference seed differs from the evaluated scenes' seeds, as the paper's
    labelled reference images differ from the trial frames.
    """
    ref = scenes.make_scene(rope, "s_curve", seed=seed, params=params.sim)
    K = scenes.intrinsics(params.sim.width_px, params.sim.height_px, params.sim.hfov_deg)
    T = scenes.wrist_camera_pose(scenes.default_ee_poses(ref, params.sim)["left"], params.sim)
    view = scenes.render(ref, T, K, width=params.sim.width_px, height=params.sim.height_px,
                      camera="left", seed=seed, params=params.sim)
    pts = prompt_points(view.centreline_px, view.centreline_visible, n_prompts)
    return ColourModelSegmenter.from_rgb(view.frame.rgb, pts, params=params.perception)


@dataclass
class SceneResult:
    """Per-camera and fused accuracy on one synthetic scene."""

    rope: str
    shape: str
    seed: int
    precision: dict[str, float] = field(default_factory=dict)
    recall: dict[str, float] = field(default_factory=dict)
    cloud_error_m: dict[str, float] = field(default_factory=dict)
    coverage: dict[str, float] = field(default_factory=dict)
    fused_error_m: float = float("nan")
    fused_coverage: float = 0.0
    visible_share: dict[str, float] = field(default_factory=dict)
    observations: dict[str, Observation] = field(default_factory=dict)
    state: RopeState | None = None
    centreline: np.ndarray | None = None
    overlay_rgb: np.ndarray | None = None
    left_rgb: np.ndarray | None = None

    def summary(self) -> str:
        cams = " ".join(
            f"{c}: P={self.precision[c]:.3f} R={self.recall[c]:.3f} cov={self.coverage[c]:.2f}"
            for c in self.precision
        )
        return (f"{cams} | fused: err={1e3 * self.fused_error_m:.2f} mm cov={self.fused_coverage:.2f} "
                f"({0 if self.state is None else len(self.state.fine)} fine pts)")


def evaluate_scene(
    rope: str, shape: str, seed: int = 0, params: SceneConfig | None = None,
    segmenter: ColourModelSegmenter | None = None, tol_px: float = 3.0, tol_m: float = 0.01,
) -> SceneResult:
    """Render both wrist views of a seeded scene, run the estimator and score it."""
    params = load_params() if params is None else params
    sp = params.sim
    sc = scenes.make_scene(rope, shape, seed=seed, params=sp)
    K = scenes.intrinsics(sp.width_px, sp.height_px, sp.hfov_deg)
    ee = scenes.default_ee_poses(sc, sp)
    seg = reference_segmenter(rope, params) if segmenter is None else segmenter
    est = RopeEstimator(params.perception, ("left", "right"), {c: copy.deepcopy(seg) for c in ("left", "right")})
    res = SceneResult(rope, shape, seed, centreline=sc.centreline)
    for i, cam in enumerate(("left", "right")):
        view = scenes.render(sc, scenes.wrist_camera_pose(ee[cam], sp), K, width=sp.width_px,
                          height=sp.height_px, stamp=0.0, camera=cam, seed=seed * 10 + i, params=sp)
        obs = est.process(view.frame)
        res.observations[cam] = obs
        nodes = obs.trace.nodes_px if obs.trace is not None else np.zeros((0, 2))
        res.precision[cam], res.recall[cam] = trace_metrics(
            nodes, view.centreline_px, view.centreline_visible, tol_px
        )
        res.cloud_error_m[cam], res.coverage[cam] = cloud_metrics(obs.points_world, sc.centreline, tol_m)
        res.visible_share[cam] = float(np.mean(view.centreline_visible))
        if cam == "left" and obs.trace is not None:
            res.overlay_rgb = draw_overlay(view.frame.rgb, obs.mask, obs.trace)
            res.left_rgb = view.frame.rgb
    res.state = est.state(0.0)
    res.fused_error_m, res.fused_coverage = cloud_metrics(res.state.fine, sc.centreline, tol_m)
    return res


def plot_top_view(res: SceneResult, path: str | Path) -> None:
    """Top view (x-y, metres) of each camera's points, the fused cloud and the true centreline."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from assistdlo.files import atomic_path

    fig, ax = plt.subplots(figsize=(7, 5), dpi=120)
    cl = res.centreline
    ax.plot(cl[:, 0], cl[:, 1], "-", color="0.6", lw=6, alpha=0.5, label="true centreline")
    colours = {"left": "tab:blue", "right": "tab:orange"}
    for cam, obs in res.observations.items():
        p = obs.points_world
        ax.plot(p[:, 0], p[:, 1], ".", ms=2, color=colours.get(cam, "k"), label=f"{cam} camera ({len(p)})")
    if res.state is not None and len(res.state.coarse):
        c = res.state.coarse
        ax.plot(c[:, 0], c[:, 1], "x", ms=4, color="k", label=f"fused coarse ({len(c)})")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.set_title(f"{res.rope} {res.shape} seed {res.seed}: fused error "
                 f"{1e3 * res.fused_error_m:.1f} mm, coverage {res.fused_coverage:.2f}")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)


def plot_trace_stages(rgb: np.ndarray, mask: np.ndarray, pp: PerceptionParams, path: str | Path) -> None:
    """The trace extraction in four panels, as the paper's pipeline figure.

    (a) image, (b) mask M with the sparse contour samples, (c) the Voronoi
    diagram of the samples, (d) the pruned graph's trace nodes.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from scipy.spatial import Voronoi

    from assistdlo.files import atomic_path
    from assistdlo.perception.trace import extract_trace

    tr = extract_trace(mask, pp)
    c = tr.contour_px
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.2), dpi=110)
    titles = ("(a) image", "(b) mask M and contour samples", "(c) Voronoi diagram of the samples",
              "(d) pruned graph: trace nodes")
    tint = rgb.copy()
    tint[mask] = (0.5 * tint[mask] + 0.5 * np.array([0, 200, 0])).astype(np.uint8)
    for ax, title in zip(axes.ravel(), titles, strict=True):
        ax.set_title(title, fontsize=9)
        ax.set_axis_off()
    axes[0, 0].imshow(rgb)
    axes[0, 1].imshow(tint)
    axes[0, 1].plot(c[:, 0], c[:, 1], ".", ms=3, color="tab:blue")
    axes[1, 0].imshow(tint)
    if len(c) >= 4:
        vor = Voronoi(c)
        rv = np.asarray(vor.ridge_vertices)
        rv = rv[(rv >= 0).all(axis=1)]
        segs = vor.vertices[rv]
        axes[1, 0].add_collection(LineCollection(segs, colors="magenta", linewidths=0.5))
        axes[1, 0].set_xlim(0, rgb.shape[1])
        axes[1, 0].set_ylim(rgb.shape[0], 0)
    axes[1, 1].imshow(tint)
    axes[1, 1].plot(tr.nodes_px[:, 0], tr.nodes_px[:, 1], ".", ms=1.5, color="yellow")
    if mask.any():  # zoom every panel on the rope
        vv, uu = np.nonzero(mask)
        pad = 20
        for ax in axes.ravel():
            ax.set_xlim(max(uu.min() - pad, 0), min(uu.max() + pad, rgb.shape[1]))
            ax.set_ylim(min(vv.max() + pad, rgb.shape[0]), max(vv.min() - pad, 0))
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)
