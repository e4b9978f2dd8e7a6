"""Figures of the funnel-versus-magnet experiment (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from assistdlo.assist.barrier import HeightFieldBarrier
from assistdlo.assist.funnel import FunnelResult, FunnelScene
from assistdlo.files import atomic_path
from assistdlo.params import Params

__all__ = ["save_funnel_figures"]

_STYLES = {
    "SA-LB": ("tab:red", "-"),
    "SA-CBF (all)": ("tab:blue", "--"),
    "SA-CBF (target)": ("tab:purple", ":"),
}
_FRONT_BAND = 0.03  # front view: wireframe rows within this of the path's y, m
_VIEWS = {"top": (90.0, -90.0), "front": (0.0, -90.0)}
_GRID = 60  # wireframe resolution per axis


def save_funnel_figures(
    scene: FunnelScene, results: dict[str, FunnelResult], params: Params, out_dir: Path
) -> list[Path]:
    """Save top and front views (PNG) of the three paths over the 'all' barrier wireframe.

    Returns the written paths (``out_dir/funnel_magnet_top.png``, ``..._front.png``).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    barrier = HeightFieldBarrier(scene.coarse, params, funnels="all")
    lo = np.minimum(scene.start, scene.centreline.min(axis=0)) - 0.03
    hi = np.maximum(scene.start, scene.centreline.max(axis=0)) + 0.03
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], _GRID), np.linspace(lo[1], hi[1], _GRID))
    gz = barrier.surface(np.stack([gx.ravel(), gy.ravel()], 1)).reshape(gx.shape) + barrier.eps
    written = []
    for view, (elev, azim) in _VIEWS.items():
        fig = plt.figure(figsize=(10.0, 6.0))
        ax = fig.add_subplot(projection="3d")
        ax.set_proj_type("ortho")
        span = hi - lo
        ax.set_box_aspect((span[0], span[1], span[0] * 0.6) if view == "front" else (span[0], span[1], 0.02), zoom=1.3)
        rows = slice(None)
        if view == "front":
            band = np.abs(gy[:, 0] - scene.target[1]) < _FRONT_BAND
            rows = np.flatnonzero(band)
        ax.plot_wireframe(gx[rows], gy[rows], gz[rows], rstride=1 if view == "front" else 2, cstride=1,
                          color="0.65", linewidth=0.3, label="barrier z_b + eps (h = 0)")
        if view == "top":  # seen from above the wireframe is a flat grid: add its contours
            ax.contour(gx, gy, gz, levels=8, zdir="z", offset=float(gz.max()), cmap="Greys", linewidths=0.6)
        c = scene.centreline
        ax.scatter(scene.coarse[:, 0], scene.coarse[:, 1], scene.coarse[:, 2], s=6, color="limegreen", label="rope points")
        ax.plot(c[scene.strand, 0], c[scene.strand, 1], c[scene.strand, 2], color="darkgreen", linewidth=2.0, label="intervening strand")
        for label, res in results.items():
            p = res.path
            colour, style = _STYLES.get(label, ("k", "-"))
            ax.plot(p[:, 0], p[:, 1], p[:, 2], color=colour, linestyle=style, linewidth=1.8,
                    label=f"{label}: strand clearance {res.min_clearance_strand * 1e3:+.1f} mm")
        ax.scatter(*scene.start, color="k", s=30, label="start")
        ax.scatter(*scene.target, color="r", marker="x", s=40, label="target")
        ax.view_init(elev=elev, azim=azim)
        ax.set_xlabel("x [m]")
        if view == "top":
            ax.set_ylabel("y [m]")
            ax.set_zticks([])
        else:
            ax.set_zlabel("z [m]")
            ax.set_yticks([])
        ax.set_title(f"Funnel vs magnet ({view} view): SA-LB and SA-CBF on one straight human path")
        fig.legend(loc="center right", fontsize=7)
        fig.subplots_adjust(left=0.0, right=0.72)
        target = Path(out_dir) / f"funnel_magnet_{view}.png"
        with atomic_path(target) as tmp:
            fig.savefig(tmp, dpi=120, format="png")
        plt.close(fig)
        written.append(target)
    return written
