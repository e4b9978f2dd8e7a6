"""The report's LaTeX tables (``latex/*.tex``, booktabs, see :mod:`assistdlo.analysis.latex`)
and ``latex/tables.tex``, a standalone document that inputs them all (compiles with pdflatex)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from assistdlo.analysis.latex import to_booktabs
from assistdlo.analysis.params import AnalysisParams
from assistdlo.analysis.study import StudyAnalysis
from assistdlo.analysis.views import DASH, contrast_view, interaction_view, survival_view
from assistdlo.files import atomic_write_text

__all__ = ["write_latex"]


def _num(v: float, d: int = 2) -> str:
    return f"{v:.{d}f}" if v is not None and np.isfinite(v) else ""


def _by_condition(t: pd.DataFrame, a: StudyAnalysis, fmt) -> pd.DataFrame:
    rows = []
    for mode in a.design.conditions:
        row = {"Condition": mode}
        for sg in a.design.analysed_subgroups():
            r = t[(t["subgroup"] == sg) & (t["mode"] == mode)]
            row[sg] = fmt(r.iloc[0]) if len(r) else ""
        rows.append(row)
    return pd.DataFrame(rows)


def _notes(a: StudyAnalysis, analysis: AnalysisParams, source: str, model: str) -> str:
    corr = ("Holm within each family; p from Student's t on (participants " + "\u2212" + " 1) df"
            if analysis.small_sample else "Holm within each family; asymptotic Wald tests")
    return f"{model}. {corr}. {source}"


def write_latex(a: StudyAnalysis, analysis: AnalysisParams, source: str, pub: dict | None,
                out: Path) -> list[Path]:
    """Write every table; returns the paths (under ``out/latex``).

    ``analysis`` (the ``[analysis]`` section) names the covariance and the tests in the notes.
    """
    T, c = a.tables, a.tables["contrasts"]
    sbm = T["success_by_mode"]
    n_part = int(sbm.loc[sbm["subgroup"] == "all", "n_participants"].max()) if len(sbm) else 0
    gee = (f"GEE (binomial, logit, exchangeable, clusters = participants, {n_part} participants), "
           f"{analysis.gee_stars_cov.replace('_', '-')} covariance")
    lmm = "Linear mixed model, random intercept per participant, REML"
    succ = _by_condition(T["success_by_mode"], a, lambda r: f"{r['rate_pct']:.2f} ({r['successes']}/{r['trials']})")
    if pub is not None:
        succ["published (all)"] = [f"{pub['success_by_mode_all'][m]['rate_pct']:.2f}"
                                   if m in pub["success_by_mode_all"] else "" for m in succ["Condition"]]
    tct = _by_condition(T["tct_by_mode"], a, lambda r: f"{_num(r['mean'])} ± {_num(r['sd'])} (n={r['n']})")
    if pub is not None:
        tp = pub["tct_by_mode_all_successful"]
        tct["published (all)"] = [f"{tp[m]['mean']:.2f} ± {tp[m]['sd']:.2f}" if m in tp else ""
                                  for m in tct["Condition"]]
    sub_cols = list(a.design.analysed_subgroups())
    views: dict[str, tuple] = {
        "success_rate": (succ, "Success rate (%) by condition", _notes(a, analysis, source, gee),
                         dict.fromkeys(sub_cols, "max")),
        "completion_time": (tct, "Task completion time of successful trials (s), mean ± SD",
                            _notes(a, analysis, source, lmm), dict.fromkeys(sub_cols, "min")),
    }
    main = c[(c["cell"] == "") & c["metric"].isin(["success", "tct"])]
    if len(main):
        v = contrast_view(main, with_cell=False).drop(columns=["note"])
        views["contrasts"] = (v, f"Pairwise contrasts (A {DASH} B) of success (log odds) and completion "
                              "time (s)", _notes(a, analysis, source, f"{gee}; {lmm}"), None)
    if len(T["interactions"]):
        views["interactions"] = (interaction_view(T["interactions"]).drop(columns=["note"]),
                                 "Condition x group interaction: joint Wald tests",
                                 _notes(a, analysis, source, "chi-square: GEE robust / LMM REML covariance; "
                                        "F: small-sample on (participants " + "\u2212" + " 1) denominator df"),
                                 None)
    if len(T["time_to_event"]):
        views["time_to_event"] = (survival_view(T["time_to_event"]).drop(columns=["note"]),
                                  "Completion as time to event: Cox hazard ratios (failures censored)",
                                  _notes(a, analysis, source, "Cox model (Efron ties), robust errors "
                                         "clustered by participant; hazard ratio > 1: faster"), None)
    if "subjective_by_mode" in T:
        t = T["subjective_by_mode"]
        t = t[t["subgroup"] == "all"]
        rows, bold = [], {}
        for mode in a.design.conditions:
            row = {"Condition": mode}
            for it in a.design.items:
                r = t[(t["mode"] == mode) & (t["item"] == it.name)]
                row[it.name] = _num(float(r["mean"].iloc[0])) if len(r) else ""
            rows.append(row)
        for it in a.design.items:
            if it.lower_is_better is not None:
                bold[it.name] = "min" if it.lower_is_better else "max"
        views["questionnaire"] = (pd.DataFrame(rows), "Questionnaire means by condition (all participants)",
                                  _notes(a, analysis, source, lmm), bold)
    paths = []
    for name, (df, cap, notes, bold) in views.items():
        p = out / "latex" / f"{name}.tex"
        atomic_write_text(p, to_booktabs(df, cap, f"tab:{name.replace('_', '-')}", notes, bold))
        paths.append(p)
    doc = ["\\documentclass[twocolumn]{article}", "\\usepackage[T1]{fontenc}", "\\usepackage{booktabs}",
           "\\usepackage{graphicx}", "\\usepackage[margin=2cm]{geometry}", "\\begin{document}"]
    doc += [f"\\input{{{p.stem}}}" for p in paths] + ["\\end{document}"]
    p = out / "latex" / "tables.tex"
    atomic_write_text(p, "\n".join(doc) + "\n")
    return [*paths, p]
