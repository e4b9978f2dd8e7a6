"""Report views: the tidy analysis tables formatted for reading (Markdown, HTML, LaTeX).

Every view works for any design. The ``pub`` argument (published numbers) adds the
paper's column and is given only when the paper comparison is on; without it no view
mentions the paper.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from assistdlo.analysis.design import StudyDesign
from assistdlo.analysis.report import fmt_p

__all__ = [
    "contrast_view",
    "interaction_view",
    "object_view",
    "subjective_view",
    "success_view",
    "survival_view",
    "tct_view",
]

DASH = "\u2013"      # en dash: ranges and contrasts


def _num(v: float, d: int = 2) -> str:
    if v is None or not np.isfinite(v):
        return ""
    s = f"{v:.{d}f}"
    return s[1:] if s.startswith("-") and float(s) == 0 else s


def _ci(lo: float, hi: float, d: int = 1) -> str:
    return f"{_num(lo, d)}{DASH}{_num(hi, d)}" if np.isfinite(lo) and np.isfinite(hi) else ""


def _pub_rate(pub: dict, sg: str, mode: str) -> str:
    if sg == "all":
        rec = pub.get("success_by_mode_all", {}).get(mode)
        return f"{rec['rate_pct']:.2f}" if isinstance(rec, dict) else ""
    v = pub.get(sg, {}).get("success_rate_pct", {}).get(mode)
    return f"{v:.2f}" if v is not None else ""


def success_view(tables: dict, pub: dict | None = None) -> pd.DataFrame:
    rows = []
    for r in tables["success_by_mode"].itertuples(index=False):
        row = {"subgroup": r.subgroup, "condition": r.mode, "successful/total": f"{r.successes}/{r.trials}",
               "participants": r.n_participants, "rate %": _num(r.rate_pct),
               "95% CI (Wilson) %": _ci(r.ci_low_pct, r.ci_high_pct),
               "95% CI (cluster bootstrap) %": _ci(r.cluster_ci_low_pct, r.cluster_ci_high_pct)}
        if pub is not None:
            row["published rate %"] = _pub_rate(pub, r.subgroup, r.mode)
        rows.append(row)
    return pd.DataFrame(rows)


def _pm(m: float, s: float) -> str:
    return f"{_num(m)} ± {_num(s)}" if np.isfinite(m) and np.isfinite(s) else _num(m)


def tct_view(tables: dict, pub: dict | None = None) -> pd.DataFrame:
    rows = []
    for r in tables["tct_by_mode"].itertuples(index=False):
        row = {"subgroup": r.subgroup, "condition": r.mode, "N": r.n, "mean ± SD (s)": _pm(r.mean, r.sd),
               "95% CI of mean (cluster bootstrap, s)": _ci(r.cluster_ci_low, r.cluster_ci_high),
               "median (s)": _num(r.median, 1)}
        if pub is not None:
            pv = ""
            if r.subgroup == "all" and r.mode in pub["tct_by_mode_all_successful"]:
                p = pub["tct_by_mode_all_successful"][r.mode]
                pv = f"n={p['n']}, {p['mean']:.2f} ± {p['sd']:.2f}, median {p['median']:.1f}"
            elif r.mode in pub.get(r.subgroup, {}).get("tct_mean", {}):
                p = pub[r.subgroup]["tct_mean"][r.mode]
                pv = f"n={p['n']}, mean {p['mean']:.2f}"
            row["published"] = pv
        rows.append(row)
    return pd.DataFrame(rows)


def object_view(tables: dict, pub: dict | None = None) -> pd.DataFrame:
    s, t = tables["success_by_rope"], tables["tct_by_rope"]
    rows = []
    for r in s[s["subgroup"] == "all"].itertuples(index=False):
        tr = t[(t["subgroup"] == "all") & (t["rope"] == r.rope)]
        row = {"object": r.rope, "success rate %": _num(r.rate_pct),
               "mean TCT (s)": _num(float(tr["mean"].iloc[0])) if len(tr) else ""}
        if pub is not None:
            p = pub["by_rope_all"].get(r.rope, {})
            p = p if isinstance(p, dict) else {}
            row["published rate %"] = _num(p.get("success_rate_pct", np.nan))
            row["published mean TCT (s)"] = _num(p.get("mean_tct", np.nan))
        rows.append(row)
    return pd.DataFrame(rows)


def subjective_view(tables: dict, design: StudyDesign, pub: dict | None = None) -> pd.DataFrame:
    """All-users mean per condition x item (``ours (published)`` with the comparison)."""
    t = tables["subjective_by_mode"]
    t = t[t["subgroup"] == "all"]
    sub = (pub or {}).get("subjective_means_all", {})
    rows = []
    for mode in design.conditions:
        row = {"condition": mode}
        for item in design.items:
            v = t[(t["mode"] == mode) & (t["item"] == item.name)]["mean"]
            txt = _num(float(v.iloc[0])) if len(v) else ""
            if pub is not None and mode in sub and item.name in sub.get("columns", []):
                txt += f" ({sub[mode][sub['columns'].index(item.name)]:.2f})"
            row[item.name] = txt
        rows.append(row)
    return pd.DataFrame(rows)


def contrast_view(c: pd.DataFrame, with_cell: bool = True) -> pd.DataFrame:
    out = pd.DataFrame({
        "metric": c["metric"], "subgroup": c["subgroup"], "cell": c["cell"], "factor": c["factor"],
        "contrast": c["A"] + f" {DASH} " + c["B"], "estimate": c["estimate"].map(lambda v: _num(v, 3)),
        "SE": c["se"].map(lambda v: _num(v, 3)),
        "effect": [f"{k}: {_num(e)} [{_ci(lo, hi, 2)}]" if np.isfinite(e) else k
                   for k, e, lo, hi in zip(c["effect_kind"], c["effect"], c["ci_low"], c["ci_high"],
                                           strict=True)],
        "p": c["p_unc"].map(fmt_p), "p Holm": c["p_holm"].map(fmt_p),
        "p Holm (t, clusters−1 df)": c["p_holm_small"].map(fmt_p), "stars": c["stars"],
        "note": c["note"]})
    return out if with_cell else out.drop(columns=["cell"])


def interaction_view(t: pd.DataFrame) -> pd.DataFrame:
    return pd.DataFrame({
        "metric": t["metric"], "model": t["model"], "Wald χ²": t["chisq"].map(lambda v: _num(v, 3)),
        "df": t["df"], "p (χ²)": t["p"].map(fmt_p), "F": t["F"].map(lambda v: _num(v, 3)),
        "df denominator": t["df_denom"], "p (F, small sample)": t["p_small_sample"].map(fmt_p),
        "participants": t["n_clusters"], "note": t["note"]})


def survival_view(t: pd.DataFrame) -> pd.DataFrame:
    return pd.DataFrame({
        "subgroup": t["subgroup"], "factor": t["factor"], "contrast": t["A"] + f" {DASH} " + t["B"],
        "hazard ratio": t["hazard_ratio"].map(_num), "95% CI": [_ci(a, b, 2) for a, b in
                                                                zip(t["ci_low"], t["ci_high"], strict=True)],
        "p": t["p_unc"].map(fmt_p), "p Holm": t["p_holm"].map(fmt_p),
        "p Holm (t, clusters−1 df)": t["p_holm_small"].map(fmt_p), "stars": t["stars"],
        "trials (completed)": [f"{n} ({e})" for n, e in zip(t["n_trials"], t["n_events"], strict=True)],
        "note": t["note"]})
