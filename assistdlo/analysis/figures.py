"""The report's matplotlib figures, each as PNG, PDF and SVG (written atomically).

- ``success_by_mode``: success rate by condition, one panel per group
- ``tct_by_mode`` / ``tct_by_rope``: completion time of successful trials by condition / object
- ``subjective_<group>``: violins of every questionnaire item by condition, mean (diamond)
  and median (bar)
- ``rope_likert``: the items about the object, by object and group

Bars carry percentile cluster-bootstrap 95 % intervals (participants resampled,
:mod:`assistdlo.analysis.study`) and their n (trials; participants); every title names
what the bars and intervals are. ``marker`` (e.g. "reconstructed data") is stamped in
the corner of every figure.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from assistdlo.analysis.design import StudyDesign
from assistdlo.files import atomic_path

__all__ = ["FORMATS", "write_figures"]

FORMATS = ("png", "pdf", "svg")
_PALETTE = plt.get_cmap("tab10").colors
_NAMED = {"Green": "#2ca02c", "Blue": "#1f77b4", "Red": "#d62728", "Orange": "#ff7f0e"}
_DPI = 100
_SVG_HASH = {"svg.hashsalt": "assistdlo", "svg.fonttype": "none", "path.simplify": True}


def _colours(levels: tuple[str, ...] | list[str], named: bool = False) -> list:
    return [(_NAMED.get(v) if named and v in _NAMED else _PALETTE[i % len(_PALETTE)])
            for i, v in enumerate(levels)]


def _save(fig: plt.Figure, out: Path, stem: str, marker: str) -> list[Path]:
    if marker:
        fig.text(0.003, 0.995, marker, ha="left", va="top", fontsize=7, color="#b00000",
                 style="italic")
    paths = []
    with matplotlib.rc_context(_SVG_HASH):
        for ext in FORMATS:
            path = out / f"{stem}.{ext}"
            meta = {"Date": None} if ext in ("svg",) else ({"CreationDate": None} if ext == "pdf" else {})
            with atomic_path(path) as tmp:
                fig.savefig(tmp, format=ext, dpi=_DPI, metadata=meta)
            paths.append(path)
    plt.close(fig)
    return paths


def _bars(ax: plt.Axes, labels: list[str], mean: np.ndarray, lo: np.ndarray, hi: np.ndarray,
          ns: list[str], colours: list, ylabel: str, title: str) -> None:
    x = np.arange(len(labels))
    m = np.nan_to_num(mean)
    ax.bar(x, m, color=colours, edgecolor="black", linewidth=0.6)
    ok = np.isfinite(mean) & np.isfinite(lo) & np.isfinite(hi)
    if ok.any():
        err = np.vstack([np.clip(mean - lo, 0, None), np.clip(hi - mean, 0, None)])
        ax.errorbar(x[ok], mean[ok], yerr=err[:, ok], fmt="none", ecolor="black", capsize=4)
    top = np.nanmax(np.r_[hi[np.isfinite(hi)], m, 1.0])
    for xi, n in zip(x, ns, strict=True):
        ax.text(xi, 0.02 * top, n, ha="center", va="bottom", fontsize=7, color="white",
                bbox={"boxstyle": "round,pad=0.15", "fc": "black", "alpha": 0.55, "lw": 0})
    ax.set_xticks(x, labels, rotation=30 if len(labels) > 4 else 0, fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(axis="y", alpha=0.3)


def _panels(design: StudyDesign) -> tuple[str, ...]:
    sg = design.analysed_subgroups()
    return sg[1:] if len(sg) > 1 else sg


def _success(t: pd.DataFrame, design: StudyDesign, ci_level: float, out: Path, marker: str) -> list[Path]:
    panels = _panels(design)
    fig, axes = plt.subplots(1, len(panels), figsize=(4.5 * len(panels), 3.8), sharey=True,
                             layout="constrained", squeeze=False)
    for ax, g in zip(axes[0], panels, strict=True):
        d = t[t["subgroup"] == g].set_index("mode").reindex(design.conditions)
        ns = [f"{int(k)}/{int(n)}" if n == n else "0" for k, n in zip(d["successes"], d["trials"], strict=True)]
        _bars(ax, list(design.conditions), d["rate_pct"].to_numpy(float),
              d["cluster_ci_low_pct"].to_numpy(float), d["cluster_ci_high_pct"].to_numpy(float), ns,
              _colours(design.conditions), "success rate (%)",
              f"{g} ({int(d['n_participants'].max()) if d['n_participants'].notna().any() else 0} participants)")
        ax.set_ylim(0, 105)
    fig.suptitle(f"Success rate by condition: bars = observed rate, {ci_level:.0%} cluster "
                 "bootstrap intervals; model: GEE (binomial, clusters = participants)", fontsize=9)
    return _save(fig, out, "success_by_mode", marker)


def _tct(t: pd.DataFrame, key: str, levels: tuple[str, ...], design: StudyDesign, ci_level: float,
         out: Path, marker: str) -> list[Path]:
    panels = _panels(design)
    fig, axes = plt.subplots(1, len(panels), figsize=(4.5 * len(panels), 3.8), sharey=True,
                             layout="constrained", squeeze=False)
    for ax, g in zip(axes[0], panels, strict=True):
        d = t[t["subgroup"] == g].set_index(key).reindex(levels)
        ns = [f"n={int(n)}" if n == n else "n=0" for n in d["n"]]
        _bars(ax, list(levels), d["mean"].to_numpy(float), d["cluster_ci_low"].to_numpy(float),
              d["cluster_ci_high"].to_numpy(float), ns, _colours(levels, named=key == "rope"),
              "completion time (s)", g)
    what = "condition" if key == "mode" else "object"
    fig.suptitle(f"Completion time of successful trials by {what}: mean, {ci_level:.0%} "
                 "cluster bootstrap intervals; model: LMM (random intercept per participant)", fontsize=9)
    return _save(fig, out, f"tct_by_{key}", marker)


def _violins(ax: plt.Axes, data: list[np.ndarray], positions: np.ndarray, colours: list,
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


def _subjective(merged: pd.DataFrame, group: str, design: StudyDesign, out: Path, marker: str) -> list[Path]:
    modes = list(design.conditions)
    items = [i for i in design.items if not i.by_object] or list(design.items)
    d = merged if group == "all" else merged[merged["expertise"] == group]
    ncol = min(6, len(items))
    nrow = int(np.ceil(len(items) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(2.7 * ncol, 2.8 * nrow + 0.6), squeeze=False)
    fig.subplots_adjust(left=0.05, right=0.99, top=0.86 if nrow > 1 else 0.8, bottom=0.15, wspace=0.35,
                        hspace=0.6)
    for ax in axes.ravel()[len(items):]:
        ax.set_visible(False)
    for ax, item in zip(axes.ravel(), items, strict=False):
        data = [d.loc[d["mode"] == m, item.name].dropna().to_numpy(float) for m in modes]
        _violins(ax, data, np.arange(len(modes), dtype=float), _colours(modes))
        ax.set_ylim(item.lo - 0.5, item.hi + 0.5)
        ax.set_xticks(range(len(modes)), modes, rotation=45, fontsize=7)
        ax.set_title(f"{item.name} (n={sum(len(x) for x in data)})", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    n = d["participant"].nunique()
    fig.suptitle(f"Questionnaire, {group} (N={n} participants): violins, mean (diamond), median (bar); "
                 "model: LMM per item", fontsize=9)
    return _save(fig, out, f"subjective_{group.replace(' ', '_')}", marker)


def _object_items(merged: pd.DataFrame, design: StudyDesign, out: Path, marker: str) -> list[Path]:
    ropes = list(design.objects)
    items = [i for i in design.items if i.by_object]
    groups = _panels(design)
    fig, axes = plt.subplots(1, len(items), figsize=(5 * len(items), 3.8), layout="constrained",
                             squeeze=False)
    step = len(groups) + 0.5
    for ax, item in zip(axes[0], items, strict=True):
        for k, g in enumerate(groups):
            d = merged if g == "all" else merged[merged["expertise"] == g]
            data = [d.loc[d["rope"] == r, item.name].dropna().to_numpy(float) for r in ropes]
            _violins(ax, data, np.arange(len(ropes)) * step + k, _colours(ropes, named=True), width=0.9)
        ax.set_xticks(np.arange(len(ropes)) * step + (len(groups) - 1) / 2,
                      [f"{r}\n({' | '.join(groups)})" for r in ropes], fontsize=7)
        ax.set_ylim(item.lo - 0.5, item.hi + 0.5)
        better = {True: ", lower is better", False: ", higher is better"}.get(item.lower_is_better, "")
        ax.set_title(f"{item.name}{better}", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"Object ratings by object (N={merged['participant'].nunique()} participants); "
                 "model: LMM per item", fontsize=9)
    return _save(fig, out, "rope_likert", marker)


def write_figures(tables: dict[str, pd.DataFrame], merged: pd.DataFrame | None, out: Path,
                  ci_level: float, design: StudyDesign, marker: str = "") -> list[Path]:
    """Write every figure of the module doc into ``out`` (3 formats each); returns the paths.

    ``ci_level`` (``analysis.ci_level``) is the level of the tables' bootstrap intervals, named
    in the titles.
    """
    out.mkdir(parents=True, exist_ok=True)
    paths = _success(tables["success_by_mode"], design, ci_level, out, marker)
    paths += _tct(tables["tct_by_mode"], "mode", design.conditions, design, ci_level, out, marker)
    if len(design.objects) > 1:
        paths += _tct(tables["tct_by_rope"], "rope", design.objects, design, ci_level, out, marker)
    if merged is not None and design.items:
        for g in _panels(design):
            paths += _subjective(merged, g, design, out, marker)
        if any(i.by_object for i in design.items) and len(design.objects) > 1:
            paths += _object_items(merged, design, out, marker)
    return paths
