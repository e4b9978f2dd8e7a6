"""Figures of the funnel-versus-magnet experiment (matplotlib, Agg backend).

Two 2-D orthographic views, after the AssistDLO paper's Figures 4 and 5:

* top view (x-y): the barrier surface ``z_b + eps`` (the height where h = 0)
  as filled contours with labelled contour lines, the rope (the intervening
  strand highlighted), the target's ``r_step`` neighbourhood and the three
  commanded paths;
* front view (x-z, z exaggerated): the barrier profile under the path for the
  'all' and 'target' barriers, a light wireframe of the 'all' surface (its
  profiles on parallel slices a few centimetres either side of the path), the
  rope's cross-sections and the three paths.

Both zoom on the start-to-target corridor and put the legend below the axes
(constrained layout, tight bounding box).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from assistdlo.assist.barrier import HeightFieldBarrier
from assistdlo.assist.funnel import FunnelResult, FunnelScene
from assistdlo.assist.params import AssistConfig
from assistdlo.files import atomic_path

__all__ = ["save_funnel_figures"]

_STYLES = {
    "SA-LB": ("tab:red", "-"),
    "SA-CBF (all)": ("tab:blue", "--"),
    "SA-CBF (target)": ("tab:purple", ":"),
}
_SOURCE = "after the AssistDLO paper, Figs. 4-5"
# Display choices (not tunables): margins around the corridor, slice spacing, resolution.
_MARGIN_X = 0.02  # m beyond start and the far strand
_HALF_WIDTH_Y = 0.07  # m either side of the path in the top view
_SLICES_Y = np.linspace(-0.03, 0.03, 7)  # front-view wireframe slices, m from the path
_GRID = 241  # samples per axis (top view) and along the profile
_MM = 1e3


def _extent(scene: FunnelScene) -> tuple[float, float, float]:
    """x range and path y of the corridor from the start to beyond the far strand, metres."""
    x_lo = float(min(scene.start[0], scene.target[0])) - _MARGIN_X
    x_hi = float(max(scene.start[0], scene.target[0])) + _MARGIN_X
    return x_lo, x_hi, float(scene.target[1])


def _legend_below(fig, ax, ncol: int) -> None:
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=ncol, fontsize=8, frameon=False)


def _top_view(plt, scene, results, barrier, params):
    x_lo, x_hi, y0 = _extent(scene)
    y_lo, y_hi = y0 - _HALF_WIDTH_Y, y0 + _HALF_WIDTH_Y
    gx, gy = np.meshgrid(np.linspace(x_lo, x_hi, _GRID), np.linspace(y_lo, y_hi, _GRID // 2))
    gz_mm = (barrier.surface(np.stack([gx.ravel(), gy.ravel()], 1)).reshape(gx.shape) + barrier.eps
             - params.workspace.table_height_m) * _MM
    fig, ax = plt.subplots(figsize=(10.0, 4.6), layout="constrained")
    top = float(gz_mm.max())
    levels = np.linspace(0.0, top, 11)
    cf = ax.contourf(gx, gy, gz_mm, levels=levels, cmap="Greys_r", alpha=0.45)
    cs = ax.contour(gx, gy, gz_mm, levels=[2.0, 5.0, 10.0, 15.0, 19.0], colors="0.35", linewidths=0.6)
    ax.clabel(cs, levels=[5.0, 15.0], fmt="%g mm", fontsize=7, inline_spacing=2)
    cbar = fig.colorbar(cf, ax=ax, shrink=0.9, pad=0.01)
    cbar.set_label("barrier z_b + eps above table [mm]\n(lowest allowed gripper height, h = 0)", fontsize=8)
    c = scene.centreline
    ax.plot(c[:, 0], c[:, 1], color="limegreen", linewidth=2.5, solid_capstyle="round", label="rope centreline")
    ax.plot(c[scene.strand, 0], c[scene.strand, 1], color="darkgreen", linewidth=3.0, label="intervening strand")
    ax.scatter(scene.coarse[:, 0], scene.coarse[:, 1], s=7, color="k", zorder=3, label="coarse rope points (funnels)")
    r_step = params.intent.r_step_m
    ax.add_patch(plt.Circle(scene.target[:2], r_step, fill=False, linestyle=(0, (2, 2)), color="tab:purple",
                            linewidth=0.9, label=f"target neighbourhood r_step = {r_step * 100:g} cm"))
    ax.plot(scene.human_path[:, 0], scene.human_path[:, 1], color="k", linewidth=0.8, linestyle=(0, (1, 2)),
            label="human input (straight line)")
    for label, res in results.items():
        colour, style = _STYLES.get(label, ("k", "-"))
        ax.plot(res.path[:, 0], res.path[:, 1], color=colour, linestyle=style, linewidth=1.8,
                label=f"{label}: min clearance to strand {res.min_clearance_strand * _MM:+.1f} mm")
    ax.scatter(*scene.start[:2], color="k", s=36, zorder=4, label="start")
    ax.scatter(*scene.target[:2], color="r", marker="x", s=50, zorder=4, label="target (grasp point)")
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(y_lo, y_hi)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"Funnel vs magnet, top view: barrier 'all' contours and commanded paths ({_SOURCE})", fontsize=10)
    _legend_below(fig, ax, ncol=3)
    return fig


def _front_view(plt, scene, results, barrier, barrier_target, params):
    from matplotlib.patches import Ellipse

    x_lo, x_hi, y0 = _extent(scene)
    table = params.workspace.table_height_m
    xs = np.linspace(x_lo, x_hi, _GRID)
    fig, ax = plt.subplots(figsize=(10.0, 4.8), layout="constrained")
    # light wireframe: the 'all' surface on slices parallel to the path, and lines across them
    slices = np.array([
        barrier.surface(np.column_stack([xs, np.full_like(xs, y0 + dy)])) + barrier.eps for dy in _SLICES_Y
    ])  # (S, G)
    z_mm = (slices - table) * _MM
    for k, row in enumerate(z_mm):
        ax.plot(xs, row, color="0.75", linewidth=0.5,
                label=f"'all' surface wireframe (slices y = path ±{_SLICES_Y.max() * 100:g} cm)" if k == 0 else None)
    on_path = np.column_stack([xs, np.full_like(xs, y0)])
    profile_mm = (barrier.surface(on_path) + barrier.eps - table) * _MM
    # wireframe columns from the table up to the surface slice under the path
    cols = slice(0, len(xs), 4)
    ax.vlines(xs[cols], 0.0, np.maximum(profile_mm[cols], z_mm[:, cols].max(axis=0)), color="0.82",
              linewidth=0.5, zorder=0)
    ax.plot(xs, profile_mm, color="0.2", linewidth=1.6, label="barrier 'all' under the path (h = 0)")
    ax.plot(xs, (barrier_target.surface(on_path) + barrier_target.eps - table) * _MM, color="tab:purple",
            linewidth=1.0, alpha=0.6, linestyle="-.", label="barrier 'target' under the path (h = 0)")
    ax.axhline(0.0, color="saddlebrown", linewidth=1.2, label="table")
    # rope cross-sections where the path crosses the strands (z exaggerated: drawn as ellipses)
    r = scene.radius_m
    near = np.abs(scene.coarse[:, 1] - y0) < 1e-3 + r
    for k, p in enumerate(scene.coarse[near]):
        ax.add_patch(Ellipse((p[0], (p[2] - table) * _MM), 2 * r, 2 * r * _MM, color="darkgreen", alpha=0.45,
                             zorder=1,
                             label=f"rope cross-section (radius {r * _MM:.1f} mm)" if k == 0 else None))
    ax.plot(scene.human_path[:, 0], (scene.human_path[:, 2] - table) * _MM, color="k", linewidth=0.8,
            linestyle=(0, (1, 2)), label="human input (straight line)")
    for label, res in results.items():
        colour, style = _STYLES.get(label, ("k", "-"))
        ax.plot(res.path[:, 0], (res.path[:, 2] - table) * _MM, color=colour, linestyle=style, linewidth=1.8,
                zorder=3, label=f"{label}: min clearance to strand {res.min_clearance_strand * _MM:+.1f} mm")
    ax.scatter(scene.start[0], (scene.start[2] - table) * _MM, color="k", s=36, zorder=4, label="start")
    ax.scatter(scene.target[0], (scene.target[2] - table) * _MM, color="r", marker="x", s=50, zorder=5,
               label="target (grasp point)")
    z_top = max(float(z_mm.max()), float((scene.start[2] - table) * _MM)) + 3.0
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(-1.5, z_top)
    ax.set_xlabel("x [m] (along the human path)")
    ax.set_ylabel("z above table [mm]")
    ax.grid(True, linewidth=0.3, alpha=0.5)
    ax.set_title(f"Funnel vs magnet, front view (z exaggerated): barrier profiles and commanded heights ({_SOURCE})",
                 fontsize=10)
    _legend_below(fig, ax, ncol=3)
    return fig


def save_funnel_figures(
    scene: FunnelScene, results: dict[str, FunnelResult], params: AssistConfig, out_dir: Path
) -> list[Path]:
    """Save the top and front views (PNG) of the three paths with the barrier.

    Parameters
    ----------
    scene : FunnelScene
    results : dict[str, FunnelResult]
        Label -> measured path (as from :func:`~assistdlo.assist.funnel.run_funnel`).
    params : AssistConfig
    out_dir : Path
        Folder (created if missing).

    Returns
    -------
    list of Path
        ``out_dir/funnel_magnet_top.png`` and ``out_dir/funnel_magnet_front.png``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    barrier = HeightFieldBarrier.from_params(scene.coarse, params, funnels="all")
    barrier_target = HeightFieldBarrier.from_params(scene.coarse, params, funnels="target", target=scene.target)
    figures = {
        "top": _top_view(plt, scene, results, barrier, params),
        "front": _front_view(plt, scene, results, barrier, barrier_target, params),
    }
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    written = []
    for view, fig in figures.items():
        target = Path(out_dir) / f"funnel_magnet_{view}.png"
        with atomic_path(target) as tmp:
            fig.savefig(tmp, dpi=150, format="png", bbox_inches="tight", pad_inches=0.05)
        plt.close(fig)
        written.append(target)
    return written
