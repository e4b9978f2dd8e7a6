"""Calibration outputs: the worked example for the rope database and figures.

>>> from assistdlo.analysis.calibration_report import worked_example
>>> rows = worked_example()
>>> [r["rope"] for r in rows]
['Blue', 'Green', 'Red', 'Orange']
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from assistdlo.analysis.calibration import free_length_for_ratio, k_from_ratio, predict
from assistdlo.analysis.elastica_table import ElasticaTable, elastica_table
from assistdlo.analysis.params import ElasticaParams
from assistdlo.files import atomic_path
from assistdlo.ropes import Rope, load_ropes

__all__ = ["Curve", "format_worked_example", "plot_calibration", "worked_example"]

#: Free lengths (m) of the worked example, and its target projection ratio.
EXAMPLE_FREE_LENGTHS_M = (0.3, 0.5)
EXAMPLE_RATIO = 0.5


def worked_example(
    ropes: Mapping[str, Rope] | None = None,
    params: ElasticaParams | None = None,
    table: ElasticaTable | None = None,
) -> list[dict]:
    """Per rope: the free length giving b/L = 1/2, and b_proj at L_free = 0.3 and 0.5 m.

    Returns one dict per rope with ``rope``, ``lambda_kg_per_m``, ``EI_Nm2``,
    ``K_half`` (K at b/L = 1/2), ``free_length_half_m`` and, for each free
    length ``L`` in :data:`EXAMPLE_FREE_LENGTHS_M`, ``K_<L>``, ``ratio_<L>``,
    ``projection_<L>_m`` and ``drop_<L>_m``.
    """
    ropes = load_ropes() if ropes is None else ropes
    params = params or ElasticaParams()
    table = table if table is not None else elastica_table(params)
    k_half = k_from_ratio(EXAMPLE_RATIO, params, table)
    rows = []
    for name, rope in ropes.items():
        row = {
            "rope": name,
            "lambda_kg_per_m": rope.lambda_kg_per_m,
            "EI_Nm2": rope.EI_Nm2,
            "K_half": k_half,
            "free_length_half_m": free_length_for_ratio(
                EXAMPLE_RATIO, rope.EI_Nm2, rope.lambda_kg_per_m, params, table
            ),
        }
        for lf in EXAMPLE_FREE_LENGTHS_M:
            p = predict(rope.EI_Nm2, rope.lambda_kg_per_m, lf, params=params, table=table)
            row.update({f"K_{lf}": p.K, f"ratio_{lf}": p.ratio, f"projection_{lf}_m": p.projection_m,
                        f"drop_{lf}_m": p.drop_m})
        rows.append(row)
    return rows


def format_worked_example(rows: Sequence[Mapping]) -> str:
    """The worked example as a markdown table (lengths in mm)."""
    l1, l2 = EXAMPLE_FREE_LENGTHS_M
    head = (
        f"| rope | lambda (kg/m) | EI (N m^2) | L_free for b/L = {EXAMPLE_RATIO} (m) "
        f"| K at {l1} m | b/L at {l1} m | b_proj at {l1} m (mm) | tip drop at {l1} m (mm) "
        f"| K at {l2} m | b/L at {l2} m | b_proj at {l2} m (mm) | tip drop at {l2} m (mm) |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        cells = [r["rope"], f"{r['lambda_kg_per_m']:.4f}", f"{r['EI_Nm2']:.4f}", f"{r['free_length_half_m']:.3f}"]
        for lf in EXAMPLE_FREE_LENGTHS_M:
            cells += [f"{r[f'K_{lf}']:.4f}", f"{r[f'ratio_{lf}']:.5f}",
                      f"{1e3 * r[f'projection_{lf}_m']:.2f}", f"{1e3 * r[f'drop_{lf}_m']:.1f}"]
        lines.append("| " + " | ".join(cells) + " |")
    k_half = rows[0]["K_half"] if rows else math.nan
    lines.append("")
    lines.append(
        f"b/L = {EXAMPLE_RATIO} needs K = {k_half:.4f}; L_free = (K EI / (lambda g))^(1/3), g = 9.80665 m/s^2."
    )
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Curve:
    """One rope to draw: its centreline (m, clamp at the origin, y up) and its point on b/L(K)."""

    label: str
    x_m: np.ndarray  # (n,)
    y_m: np.ndarray  # (n,)
    K: float
    ratio: float
    colour: str | tuple[float, float, float] = "C0"
    projection_m: float | None = None  # marked on the shape when given


def plot_calibration(path: str | Path, curves: Sequence[Curve], table: ElasticaTable, title: str = "") -> Path:
    """Deflected shapes (left) and the b/L-vs-K curve with each point marked (right).

    Written atomically with matplotlib's Agg canvas (no display needed).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax_s, ax_k = fig.subplots(1, 2)
    for c in curves:
        ax_s.plot(c.x_m, c.y_m, color=c.colour, lw=2, label=c.label)
        if c.projection_m is not None:
            ax_s.axvline(c.projection_m, color=c.colour, ls=":", lw=1)
            ax_s.plot([c.x_m[-1]], [c.y_m[-1]], "o", color=c.colour)
    ax_s.plot([-0.03, 0], [0, 0], color="k", lw=6, solid_capstyle="butt")  # the clamp
    ax_s.set_aspect("equal", adjustable="datalim")
    ax_s.set_xlabel("x (m)")
    ax_s.set_ylabel("y (m)")
    ax_s.set_title("deflected shape")
    ax_s.legend(fontsize=8)
    ax_s.grid(alpha=0.3)

    ax_k.semilogx(table.K, table.b_over_L, color="k", lw=1.5, label="heavy elastica")
    ks = table.K
    small, large = ks[ks < 3], ks[ks > 30]
    ax_k.semilogx(small, 1 - small**2 / 112, "--", color="0.5", lw=1, label="1 - K^2/112")
    ax_k.semilogx(large, np.sqrt(2 / large), ":", color="0.5", lw=1, label="sqrt(2/K)")
    for c in curves:
        ax_k.plot([c.K], [c.ratio], "o", color=c.colour, ms=7, label=f"{c.label}: K={c.K:.3g}")
    ax_k.set_ylim(0, 1.05)
    ax_k.set_xlabel("K = lambda g L_free^3 / EI")
    ax_k.set_ylabel("b_proj / L_free")
    ax_k.set_title("normalised projection")
    ax_k.legend(fontsize=8)
    ax_k.grid(alpha=0.3, which="both")
    if title:
        fig.suptitle(title)
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=120)
    return path
