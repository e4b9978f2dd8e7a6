"""The full report: load and validate, analyse, compare with the paper, write every output.

:func:`run_report` is what ``assistdlo-stats`` and ``assistdlo demo`` call.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from assistdlo.analysis.compare import compare_descriptives, compare_tests
from assistdlo.analysis.figures import write_figures
from assistdlo.analysis.published import STUDY_DIR, load_published
from assistdlo.analysis.report import (
    Block,
    fmt_p,
    render_html,
    render_markdown,
    to_booktabs,
    write_tables,
)
from assistdlo.analysis.schema import SUBJECTIVE_ITEMS, read_table, validate_survey, validate_trials
from assistdlo.analysis.study import StudyAnalysis, analyse, merge_survey
from assistdlo.files import atomic_write_text
from assistdlo.params import Params

__all__ = ["BUNDLED_SURVEY", "BUNDLED_TRIALS", "ReportResult", "load_study", "run_report"]

BUNDLED_TRIALS = STUDY_DIR / "trials.csv"
BUNDLED_SURVEY = STUDY_DIR / "survey.csv"


@dataclass(frozen=True)
class ReportResult:
    """What :func:`run_report` wrote and found."""

    paths: list[Path]
    analysis: StudyAnalysis
    discrepancies: pd.DataFrame
    seconds: float


def load_study(trials: str | Path | pd.DataFrame | None = None, survey: str | Path | pd.DataFrame | None = None,
               params: Params | None = None) -> tuple[pd.DataFrame, pd.DataFrame | None]:
    """Read and validate the trial (and questionnaire) tables; ``None`` trials = the bundled data."""
    params = params or Params()
    if trials is None:
        trials, survey = BUNDLED_TRIALS, BUNDLED_SURVEY if survey is None else survey
    src_t = "trials" if isinstance(trials, pd.DataFrame) else str(trials)
    t = validate_trials(trials if isinstance(trials, pd.DataFrame) else read_table(trials), params, src_t)
    if survey is None:
        return t, None
    src_s = "survey" if isinstance(survey, pd.DataFrame) else str(survey)
    s = validate_survey(survey if isinstance(survey, pd.DataFrame) else read_table(survey), t, src_s)
    return t, s


def _pm(m: float, s: float) -> str:
    return f"{m:.2f} ± {s:.2f}" if np.isfinite(m) and np.isfinite(s) else ""


def _success_view(tables: dict, pub: dict) -> pd.DataFrame:
    t = tables["success_by_mode"]
    rows = []
    for r in t.itertuples(index=False):
        pubv = ""
        if r.subgroup == "all":
            pubv = f"{pub['success_by_mode_all'][r.mode]['rate_pct']:.2f}"
        elif r.mode in pub[r.subgroup]["success_rate_pct"]:
            pubv = f"{pub[r.subgroup]['success_rate_pct'][r.mode]:.2f}"
        rows.append({"subgroup": r.subgroup, "mode": r.mode, "successful/total": f"{r.successes}/{r.trials}",
                     "rate %": f"{r.rate_pct:.2f}", "95% CI %": f"{r.ci_low_pct:.1f}-{r.ci_high_pct:.1f}",
                     "published rate %": pubv})
    return pd.DataFrame(rows)


def _tct_view(tables: dict, pub: dict) -> pd.DataFrame:
    t = tables["tct_by_mode"]
    rows = []
    for r in t.itertuples(index=False):
        pv = ""
        if r.subgroup == "all":
            p = pub["tct_by_mode_all_successful"][r.mode]
            pv = f"n={p['n']}, {p['mean']:.2f} ± {p['sd']:.2f}, median {p['median']:.1f}"
        elif r.mode in pub[r.subgroup]["tct_mean"]:
            p = pub[r.subgroup]["tct_mean"][r.mode]
            pv = f"n={p['n']}, mean {p['mean']:.2f}"
        rows.append({"subgroup": r.subgroup, "mode": r.mode, "N": r.n, "mean ± SD (s)": _pm(r.mean, r.sd),
                     "median (s)": f"{r.median:.1f}", "published": pv})
    return pd.DataFrame(rows)


def _rope_view(tables: dict, pub: dict) -> pd.DataFrame:
    s, t = tables["success_by_rope"], tables["tct_by_rope"]
    rows = []
    for rope in s.loc[s["subgroup"] == "all", "rope"]:
        sr = s[(s["subgroup"] == "all") & (s["rope"] == rope)].iloc[0]
        tr = t[(t["subgroup"] == "all") & (t["rope"] == rope)].iloc[0]
        p = pub["by_rope_all"].get(rope, {})
        rows.append({"rope": rope, "success rate %": f"{sr.rate_pct:.2f}",
                     "published rate %": f"{p.get('success_rate_pct', float('nan')):.2f}",
                     "mean TCT (s)": f"{tr['mean']:.2f}", "published mean TCT (s)": f"{p.get('mean_tct', float('nan')):.2f}"})
    return pd.DataFrame(rows)


def _subjective_view(tables: dict, pub: dict, params: Params) -> pd.DataFrame:
    t = tables["subjective_by_mode"]
    sub = pub["subjective_means_all"]
    rows = []
    for mode in params.study.modes:
        row = {"mode": mode}
        for item in SUBJECTIVE_ITEMS:
            v = t[(t["subgroup"] == "all") & (t["mode"] == mode) & (t["item"] == item)]["mean"]
            pv = sub[mode][sub["columns"].index(item)] if mode in sub else float("nan")
            row[item] = f"{float(v.iloc[0]):.2f} ({pv:.2f})"
        rows.append(row)
    return pd.DataFrame(rows)


def _contrast_view(c: pd.DataFrame) -> pd.DataFrame:
    return pd.DataFrame({
        "metric": c["metric"], "subgroup": c["subgroup"], "cell": c["cell"], "factor": c["factor"],
        "contrast": c["A"] + " - " + c["B"], "estimate": c["estimate"].map(lambda v: f"{v:.3f}"),
        "SE": c["se"].map(lambda v: f"{v:.3f}"), "p": c["p_unc"].map(fmt_p),
        "p Holm": c["p_holm"].map(fmt_p), "": c["stars"],
        "p robust (GEE)": c["p_robust"].map(lambda v: fmt_p(v) if np.isfinite(v) else ""),
        "p Fisher exact": c["p_exact"].map(lambda v: fmt_p(v) if np.isfinite(v) else ""),
        "method": c["method"]})


def _tests_view(t: pd.DataFrame) -> pd.DataFrame:
    return pd.DataFrame({"test": t["quantity"], "published p": t["published_p"],
                         "ours p": t["p_unc"].map(fmt_p), "ours p Holm": t["p_holm"].map(fmt_p),
                         "": t["stars"], "same conclusion": t["same_conclusion"]})


def _blocks(a: StudyAnalysis, desc: pd.DataFrame, tests: pd.DataFrame, disc: pd.DataFrame,
            pub: dict, params: Params, source: str, figures: list[Path]) -> list[Block]:
    T = a.tables
    c = T["contrasts"]
    an = params.analysis
    b = [Block("h1", "AssistDLO study analysis"), Block("p", source)]
    b += [Block("h2", "Methods"), Block("ul", items=(
        "Success: GEE, binomial family, logit link, exchangeable working correlation, clusters = "
        "participant, fixed effects mode + rope (statsmodels). Both the robust sandwich and the "
        f"bias-reduced (Mancl-DeRouen) covariance are reported; p-values and stars use the "
        f"{an.gee_stars_cov.replace('_', '-')} covariance.",
        "Separation (a mode or rope level at 0 % or 100 % success, a NaN coefficient, or |coef| > "
        f"{an.separation_abs_coef:g}): the GEE is replaced by Firth's penalised logistic regression "
        "with penalised likelihood-ratio tests (observations treated as independent); the stars use "
        "Firth. Fisher's exact test on the pooled 2 x 2 table is shown next to it as a check.",
        "Completion time (successful trials only) and each questionnaire item: linear mixed model, "
        "random intercept per participant, fixed effects mode + rope, REML (statsmodels MixedLM), "
        f"fitted with the optimizers {', '.join(an.lmm_optimizers)} (and "
        f"{', '.join(an.lmm_fallback_optimizers)} when those disagree or fail to converge); the "
        "highest REML log-likelihood is kept.",
        "LMM fixed-effect standard errors are lme4's (X' V^-1 X)^-1 at the REML variance estimates; "
        "tests are Wald z with a normal reference (no Satterthwaite degrees of freedom), as in "
        "statsmodels. GEE and LMM coefficients and SEs agree with geepack and lme4 to 1e-4 "
        "(tests/test_stats_r.py).",
        "Post-hoc: all pairwise contrasts of the fitted coefficients (Wald z; Firth: penalised LRT), "
        "Holm-corrected within each family (metric x subgroup x cell x factor). Stars on the Holm "
        f"p: * < {an.star_1:g}, ** < {an.star_2:g}, *** < {an.star_3:g}. Rope contrasts for "
        "success, completion time, R-EXP and R-PROP; rope cells use mode-only models.",
    ))]
    b += [Block("h2", "Success rate"), Block("table", table=_success_view(T, pub)),
          Block("table", "GEE / Firth contrasts of success",
                table=_contrast_view(c[(c["metric"] == "success") & (c["cell"] == "")]))]
    b += [Block("h2", "Task completion time (successful trials)"), Block("table", table=_tct_view(T, pub)),
          Block("table", "LMM contrasts of completion time",
                table=_contrast_view(c[(c["metric"] == "tct") & (c["cell"] == "")]))]
    b += [Block("h2", "Ropes"), Block("table", table=_rope_view(T, pub))]
    cells = c[(c["cell"] != "") & (c["p_holm"] < params.study.alpha)]
    b.append(Block("table", "Rope x mode cells: contrasts with Holm p < alpha (all cells: "
                   "tables/contrasts.csv)", table=_contrast_view(cells)))
    if "subjective_by_mode" in T:
        b += [Block("h2", "Subjective ratings (all users): ours (published)"),
              Block("table", table=_subjective_view(T, pub, params))]
        sig = c[c["metric"].isin((*SUBJECTIVE_ITEMS, "R-EXP", "R-PROP")) & (c["p_holm"] < params.study.alpha)]
        b.append(Block("table", "Questionnaire contrasts with Holm p < alpha (all: tables/contrasts.csv)",
                       table=_contrast_view(sig)))
    b += [Block("h2", "Published tests and ours"),
          Block("p", "The bundled data reproduces the paper's descriptive numbers, not its trials, so "
                "model p-values differ; they are shown side by side, not tuned."),
          Block("table", table=_tests_view(tests))]
    b += [Block("h2", "Published descriptive numbers and ours"),
          Block("p", f"{int(desc['agrees'].sum())} of {len(desc)} published descriptive numbers agree "
                "to printed precision."),
          Block("table", table=desc)]
    b += [Block("h2", "Discrepancies")]
    b.append(Block("ul", items=tuple(disc["text"])) if len(disc) else Block("p", "None."))
    m = T["models"]
    flagged = m[(m["notes"] != "") | (m["warnings"] != "")]
    b += [Block("h2", "Model diagnostics"),
          Block("p", f"{len(m)} models fitted; {len(flagged)} with notes or warnings (all: "
                "tables/models.csv)."),
          Block("table", table=flagged[["metric", "subgroup", "cell", "model", "notes", "warnings"]])]
    if a.failures:
        b.append(Block("ul", items=tuple(f"FAILED: {f}" for f in a.failures)))
    b.append(Block("h2", "Figures"))
    b += [Block("img", f"figures/{p.name}", items=(p.stem,)) for p in figures]
    return b


def _discrepancies(desc: pd.DataFrame, tests: pd.DataFrame) -> pd.DataFrame:
    rows = [{"kind": "descriptive", "quantity": r.quantity,
             "text": f"{r.quantity}: published {r.published:g}, reproduced {r.reproduced:.4g}"
                     + (f" ({r.note})" if r.note else "")}
            for r in desc[~desc["agrees"]].itertuples(index=False)]
    rows += [{"kind": "test", "quantity": r.quantity,
              "text": f"{r.quantity}: published p {r.published_p}, ours Holm p {fmt_p(r.p_holm)} "
                      f"({'significant' if r.published_significant else 'not significant'} in the paper, "
                      f"{'not ' if r.published_significant else ''}significant here)"
                      + (f"; {r.note}" if r.note else "")}
             for r in tests[~tests["same_conclusion"]].itertuples(index=False)]
    return pd.DataFrame(rows, columns=["kind", "quantity", "text"])


def _latex(T: dict, pub: dict, params: Params, out: Path) -> list[Path]:
    views = {
        "success_rate": (_success_view(T, pub), "Success rate by mode"),
        "completion_time": (_tct_view(T, pub), "Task completion time of successful trials (s)"),
        "ropes": (_rope_view(T, pub), "Performance by rope (all users)"),
        "contrasts_all_users": (_contrast_view(T["contrasts"][(T["contrasts"]["subgroup"] == "all")
                                                            & (T["contrasts"]["cell"] == "")
                                                            & T["contrasts"]["metric"].isin(["success", "tct"])]
                                               ).drop(columns=["subgroup", "cell"]),
                                "Pairwise contrasts, all users (Holm within each family)"),
    }
    if "subjective_by_mode" in T:
        views["subjective_all_users"] = (_subjective_view(T, pub, params),
                                         "Subjective metrics, all users: ours (published)")
    paths = []
    for name, (df, cap) in views.items():
        p = out / "latex" / f"{name}.tex"
        atomic_write_text(p, to_booktabs(df, cap, f"tab:{name.replace('_', '-')}"))
        paths.append(p)
    return paths


def run_report(out: str | Path = "reports", trials: str | Path | pd.DataFrame | None = None,
               survey: str | Path | pd.DataFrame | None = None,
               params: Params | None = None) -> ReportResult:
    """Validate, analyse and write the full report into ``out`` (see :mod:`assistdlo.analysis.report`).

    Raises
    ------
    InputError
        The tables break the schema (TrialLogError names row and column).
    """
    t0 = time.perf_counter()
    params = params or Params()
    out = Path(out)
    bundled = trials is None
    tr, sv = load_study(trials, survey, params)
    pub = load_published()
    a = analyse(tr, sv, params)
    desc = compare_descriptives(tr, sv, a.tables, pub)
    tests = compare_tests(a.tables["contrasts"], params, pub)
    disc = _discrepancies(desc, tests)
    tables = dict(a.tables, published_descriptives=desc, published_tests=tests, discrepancies=disc)
    merged = merge_survey(tr, sv) if sv is not None else None
    figs = write_figures(a.tables, merged, out / "figures", params)
    n_p = tr["participant"].nunique()
    what = ("the bundled reconstruction in data/study/ (NOT the real study data: a seeded "
            "reconstruction consistent with the published aggregates, see data/study/README.md)"
            if bundled else "user-supplied tables")
    n_naive = int((tr.groupby("participant")["expertise"].first() == "naive").sum())
    source = (f"Data: {what}; {n_p} participants ({n_naive} naive), {len(tr)} trials, "
              f"{int(tr['success'].sum())} successful"
              + ("" if sv is not None else "; no questionnaire table") + ".")
    blocks = _blocks(a, desc, tests, disc, pub, params, source, figs)
    paths = list(figs)
    atomic_write_text(out / "report.md", render_markdown(blocks))
    atomic_write_text(out / "report.html", render_html(blocks, "AssistDLO study analysis"))
    paths += [out / "report.md", out / "report.html"]
    paths += _latex(a.tables, pub, params, out)
    meta = {"source": source, "n_participants": int(n_p), "n_trials": len(tr),
            "gee_stars_cov": params.analysis.gee_stars_cov, "failures": a.failures}
    paths += write_tables(tables, out, meta)
    return ReportResult(paths=paths, analysis=a, discrepancies=disc, seconds=time.perf_counter() - t0)
