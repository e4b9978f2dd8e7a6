"""The report's matplotlib figures (PNG, written atomically).

- ``success_by_mode.png``: success rate by mode, naive | expert, Wilson 95 % intervals
- ``tct_by_mode.png``: completion time of successful trials by mode, mean +/- 1 SD
- ``tct_by_rope.png``: completion time by rope, naive | expert, mean +/- 1 SD
- ``subjective_naive.png`` / ``subjective_expert.png``: violins of the 12 subjective
  metrics by mode (2 x 6 grid), mean (diamond) and median (bar)
- ``rope_likert.png``: R-EXP and R-PROP by rope, violins, naive and expert side by side
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from assistdlo.analysis.schema import item_scale
from assistdlo.files import atomic_path
from assistdlo.params import Params

__all__ = ["write_figures"]

_MODE_COLOURS = ("#7f7f7f", "#1f77b4", "#ff7f0e", "#2ca02c")
_ROPE_COLOURS = {"Green": "#2ca02c", "Blue": "#1f77b4", "Red": "#d62728", "Orange": "#ff7f0e"}
_GROUPS = ("naive", "expert")
_DPI = 100
# Paper figure order of the 2 x 6 subjective grid.
_GRID = ("MD", "PD", "TD", "PS", "EF", "CTRL", "HELP", "UND", "INT", "WANT", "FGHT", "SAVE")


def _save(fig: plt.Figure, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=_DPI)
    plt.close(fig)
    return path


def _bars(ax: plt.Axes, labels: list[str], mean: np.ndarray, lo: np.ndarray, hi: np.ndarray,
          colours: list[str], ylabel: str, title: str) -> None:
    x = np.arange(len(labels))
    ax.bar(x, mean, color=colours, edgecolor="black", linewidth=0.6)
    ax.errorbar(x, mean, yerr=[mean - lo, hi - mean], fmt="none", ecolor="black", capsize=4)
    ax.set_xticks(x, labels)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)


def _success(tables: dict[str, pd.DataFrame], params: Params, out: Path) -> Path:
    t = tables["success_by_mode"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True, layout="constrained")
    for ax, g in zip(axes, _GROUPS, strict=True):
        d = t[t["subgroup"] == g].set_index("mode").reindex(params.study.modes)
        _bars(ax, list(d.index), d["rate_pct"].to_numpy(), d["ci_low_pct"].to_numpy(),
              d["ci_high_pct"].to_numpy(), list(_MODE_COLOURS), "success rate (%)",
              f"{g.capitalize()} users")
        ax.set_ylim(0, 105)
    fig.suptitle(f"Success rate by mode ({params.analysis.ci_level:.0%} Wilson intervals)")
    return _save(fig, out / "success_by_mode.png")


def _tct(tables: dict[str, pd.DataFrame], key: str, levels: tuple[str, ...], colours: list[str],
         title: str, path: Path) -> Path:
    t = tables[f"tct_by_{key}"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True, layout="constrained")
    for ax, g in zip(axes, _GROUPS, strict=True):
        d = t[t["subgroup"] == g].set_index(key).reindex(levels)
        m, s = d["mean"].to_numpy(float), np.nan_to_num(d["sd"].to_numpy(float))
        _bars(ax, list(levels), m, m - s, m + s, colours, "completion time (s)", f"{g.capitalize()} users")
    fig.suptitle(title)
    return _save(fig, path)


def _violins(ax: plt.Axes, data: list[np.ndarray], positions: np.ndarray, colours: list[str],
             width: float = 0.7) -> None:
    keep = [i for i, d in enumerate(data) if len(d) > 1 and np.ptp(d) > 0]
    if keep:
        parts = ax.violinplot([data[i] for i in keep], positions=positions[keep], widths=width,
                              showextrema=False)
        for body, i in zip(parts["bodies"], keep, strict=True):
            body.set_facecolor(colours[i])
            body.set_edgecolor("black")
            body.set_alpha(0.6)
    for i, d in enumerate(data):
        if len(d):
            ax.scatter(positions[i], np.mean(d), marker="D", s=18, color="lightgrey",
                       edgecolor="black", zorder=3)
            ax.hlines(np.median(d), positions[i] - width / 4, positions[i] + width / 4, color="black",
                      linewidth=2.5, zorder=3)


def _subjective(merged: pd.DataFrame, group: str, params: Params, out: Path) -> Path:
    modes = list(params.study.modes)
    d = merged[merged["expertise"] == group]
    fig, axes = plt.subplots(2, 6, figsize=(16, 5.6))
    fig.subplots_adjust(left=0.03, right=0.99, top=0.88, bottom=0.12, wspace=0.3, hspace=0.55)
    for ax, item in zip(axes.ravel(), _GRID, strict=True):
        data = [d.loc[d["mode"] == m, item].dropna().to_numpy(float) for m in modes]
        _violins(ax, data, np.arange(len(modes), dtype=float), list(_MODE_COLOURS))
        lo, hi = item_scale(item)
        ax.set_ylim(lo - 0.5, hi + 0.5)
        ax.set_xticks(range(len(modes)), modes, rotation=45, fontsize=8)
        ax.set_title(item)
        ax.grid(axis="y", alpha=0.3)
    n = d["participant"].nunique()
    fig.suptitle(f"Subjective metrics, {group} users (N={n}): violins, mean (diamond), median (bar)")
    return _save(fig, out / f"subjective_{group}.png")


def _rope_likert(merged: pd.DataFrame, params: Params, out: Path) -> Path:
    ropes = list(params.study.ropes)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), layout="constrained")
    for ax, item in zip(axes, ("R-EXP", "R-PROP"), strict=True):
        for k, g in enumerate(_GROUPS):
            d = merged[merged["expertise"] == g]
            data = [d.loc[d["rope"] == r, item].dropna().to_numpy(float) for r in ropes]
            pos = np.arange(len(ropes)) * 2.5 + k * 1.0
            _violins(ax, data, pos, [_ROPE_COLOURS.get(r, "grey") for r in ropes], width=0.9)
        ax.set_xticks(np.arange(len(ropes)) * 2.5 + 0.5,
                      [f"{r}\n(naive | expert)" for r in ropes], fontsize=8)
        lo, hi = item_scale(item)
        ax.set_ylim(lo - 0.5, hi + 0.5)
        better = "higher is better" if item == "R-EXP" else "lower is better"
        ax.set_title(f"{item} ({better})")
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("Rope ratings by rope")
    return _save(fig, out / "rope_likert.png")


def write_figures(tables: dict[str, pd.DataFrame], merged: pd.DataFrame | None, out: Path,
                  params: Params | None = None) -> list[Path]:
    """Write every figure of the module doc into ``out``; returns the paths written."""
    params = params or Params()
    out.mkdir(parents=True, exist_ok=True)
    paths = [
        _success(tables, params, out),
        _tct(tables, "mode", params.study.modes, list(_MODE_COLOURS),
             "Completion time of successful trials by mode (mean +/- 1 SD)", out / "tct_by_mode.png"),
        _tct(tables, "rope", params.study.ropes, [_ROPE_COLOURS.get(r, "grey") for r in params.study.ropes],
             "Completion time of successful trials by rope (mean +/- 1 SD)", out / "tct_by_rope.png"),
    ]
    if merged is not None:
        paths += [_subjective(merged, g, params, out) for g in _GROUPS]
        paths.append(_rope_likert(merged, params, out))
    return paths


