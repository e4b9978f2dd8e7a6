"""The report's content as :class:`~assistdlo.analysis.report.Block` s (Markdown and HTML share it).

The blocks read the ``[study]`` section (``alpha``, the time limit) and the ``[analysis]``
section (what the methods say, which p the tables use), passed as those sections.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from assistdlo.analysis.params import AnalysisParams, StudyParams
from assistdlo.analysis.report import Block
from assistdlo.analysis.study import StudyAnalysis
from assistdlo.analysis.views import (
    contrast_view,
    interaction_view,
    object_view,
    subjective_view,
    success_view,
    survival_view,
    tct_view,
)

__all__ = ["methods_items", "report_blocks"]


def methods_items(a: StudyAnalysis, study: StudyParams, analysis: AnalysisParams) -> tuple[str, ...]:
    """The Methods list: the models, inference and intervals as ``analysis`` sets them."""
    an = analysis
    limit = a.design.time_limit_s or study.time_limit_s
    small = ("p-values behind the stars and the 95 % CIs use Student's t (contrasts) or F (joint "
             "tests) on (participants - 1) degrees of freedom (small-sample correction, "
             "analysis.small_sample); the asymptotic z / chi-square p-values are shown beside them"
             if an.small_sample else "tests are asymptotic (Wald z / chi-square)")
    return (
        "Success: GEE, binomial family, logit link, exchangeable working correlation, clusters = "
        "participant, fixed effects condition (mode) + object (rope) (statsmodels). Both the robust "
        "sandwich and the bias-reduced (Mancl-DeRouen) covariance are reported; the tests use the "
        f"{an.gee_stars_cov.replace('_', '-')} covariance.",
        "Separation (a level at 0 % or 100 % success, a NaN coefficient, or |coef| > "
        f"{an.separation_abs_coef:g}): Firth's penalised logistic regression with penalised "
        "likelihood-ratio tests replaces the GEE (observations treated as independent); Fisher's "
        "exact test on the pooled 2 x 2 table is shown as a check.",
        "Completion time (successful trials only) and each questionnaire item: linear mixed model, "
        "random intercept per participant, fixed effects condition + object, REML (statsmodels "
        f"MixedLM) with the optimizers {', '.join(an.lmm_optimizers)} (and "
        f"{', '.join(an.lmm_fallback_optimizers)} when those disagree or fail); the highest REML "
        "log-likelihood is kept. Fixed-effect standard errors are lme4's (X' V^-1 X)^-1.",
        f"Inference: {small}. Families fitted on fewer than {an.min_clusters_for_stars} participants "
        "get no stars (analysis.min_clusters_for_stars).",
        "Post-hoc: all pairwise contrasts of the fitted coefficients, Holm-corrected within each "
        f"family (metric x subgroup x cell x factor). Stars on the Holm p: * < {an.star_1:g}, "
        f"** < {an.star_2:g}, *** < {an.star_3:g}. Effect sizes with 95 % CIs: odds ratios for "
        "success, mean differences in seconds for completion time, differences divided by the "
        "model's total SD (participant + residual) for questionnaire items.",
        "Condition x group interaction (does the effect of the condition depend on the group?): "
        "joint Wald test of the interaction coefficients in a model with condition, group, their "
        "interaction and object; GEE with the robust covariance (chi-square, as geepack's anova) "
        f"and the {an.gee_stars_cov.replace('_', '-')} covariance (F on participants - 1 "
        "denominator df); LMM with the REML covariance.",
        "Time to event: a Cox model (statsmodels PHReg, Efron ties) over every trial, a success "
        f"being an event at its completion time and a failure censored at the {limit:g} s time "
        "limit, fixed effects condition + object, robust errors clustered by participant. Unlike "
        "the successful-trials analysis it does not condition on success: a condition that rescues "
        "hard, slow trials is not penalised for them. Hazard ratio > 1: faster completion.",
        "Intervals in the figures: percentile cluster bootstrap over participants "
        f"({an.bootstrap_reps} resamples, seed {an.bootstrap_seed}); n per bar is printed.",
    )


def _table(df: pd.DataFrame, caption: str) -> Block:
    return Block("table", caption, table=df) if len(df) else Block("p", f"{caption}: none.")


def report_blocks(a: StudyAnalysis, study: StudyParams, analysis: AnalysisParams, source: str,
                  figures: list[Path],
                  pub: dict | None = None, desc: pd.DataFrame | None = None,
                  tests: pd.DataFrame | None = None, disc: pd.DataFrame | None = None) -> list[Block]:
    """Every block of the report; the paper's sections only when ``pub`` is given."""
    T, c, alpha = a.tables, a.tables["contrasts"], study.alpha
    b = [Block("h1", "Study analysis"), Block("p", source), Block("h2", "Methods"),
         Block("ul", items=methods_items(a, study, analysis))]
    if a.design.notes:
        b.append(Block("ul", items=tuple(f"Design: {n}" for n in a.design.notes)))
    b += [Block("h2", "Success rate"), Block("table", table=success_view(T, pub)),
          _table(contrast_view(c[(c["metric"] == "success") & (c["cell"] == "")]),
                 "GEE / Firth contrasts of success")]
    b += [Block("h2", "Condition x group interaction"),
          Block("p", "Does the effect of the condition differ between groups? Joint Wald test of "
                "the interaction coefficients (asymptotic chi-square and small-sample F)."),
          _table(interaction_view(T["interactions"]), "Interaction tests")]
    b += [Block("h2", "Task completion time (successful trials)"), Block("table", table=tct_view(T, pub)),
          _table(contrast_view(c[(c["metric"] == "tct") & (c["cell"] == "")]),
                 "LMM contrasts of completion time")]
    b += [Block("h2", "Completion time as time to event (every trial)"),
          Block("p", "Failures are censored at the time limit instead of left out (see Methods); "
                "hazard ratio > 1 means faster completion."),
          _table(survival_view(T["time_to_event"]), "Cox model, clustered robust errors")]
    b += [Block("h2", "Objects"), Block("table", table=object_view(T, pub))]
    cells = c[(c["cell"] != "") & (c["p_holm_small" if analysis.small_sample else "p_holm"] < alpha)]
    b.append(_table(contrast_view(cells), "Object x condition cells: contrasts with Holm p < alpha "
                    "(all cells: tables/contrasts.csv)"))
    if "subjective_by_mode" in T:
        b += [Block("h2", "Questionnaire (all participants)" + (": ours (published)" if pub else "")),
              Block("table", table=subjective_view(T, a.design, pub))]
        items = [i.name for i in a.design.items]
        col = "p_holm_small" if analysis.small_sample else "p_holm"
        sig = c[c["metric"].isin(items) & (c[col] < alpha)]
        b.append(_table(contrast_view(sig), "Questionnaire contrasts with Holm p < alpha "
                        "(all: tables/contrasts.csv)"))
    if pub is not None and tests is not None and desc is not None and disc is not None:
        b += [Block("h2", "Published tests and ours"),
              Block("p", "Every qualitative claim of the paper about a contrast: significance and, "
                    "for directed claims, the sign. The bundled data reproduces the paper's "
                    "descriptive numbers, not its trials, so model p-values differ; they are shown "
                    "side by side, not tuned."),
              Block("table", table=_tests_view(tests)),
              Block("h2", "Published descriptive numbers and ours"),
              Block("p", f"{int(desc['agrees'].sum())} of {len(desc)} published descriptive numbers "
                    "agree to printed precision."),
              Block("table", table=desc), Block("h2", "Discrepancies")]
        b.append(Block("ul", items=tuple(disc["text"])) if len(disc) else Block("p", "None."))
    m = T["models"]
    flagged = m[(m["notes"] != "") | (m["warnings"] != "")]
    b += [Block("h2", "Model diagnostics"),
          Block("p", f"{len(m)} models; {int((m['model'] == 'not estimable').sum())} not estimable; "
                f"{len(flagged)} with notes or warnings (all: tables/models.csv)."),
          Block("table", table=flagged[["metric", "subgroup", "cell", "model", "terms", "notes",
                                        "warnings"]])]
    if a.failures:
        b.append(Block("ul", items=tuple(a.failures)))
    b.append(Block("h2", "Figures"))
    b += [Block("img", str(p), items=(p.stem,)) for p in figures]
    return b


def _tests_view(t: pd.DataFrame) -> pd.DataFrame:
    from assistdlo.analysis.report import fmt_p

    return pd.DataFrame({"claim": t["quantity"], "published p": t["published_p"],
                         "claimed direction": t["claimed_direction"],
                         "ours: estimate": t["estimate"].map(lambda v: f"{v:.3f}" if v == v else ""),
                         "ours: p Holm": t["p_holm"].map(fmt_p),
                         "ours: p Holm (small sample)": t["p_holm_small"].map(fmt_p),
                         "stars": t["stars"], "same conclusion": t["same_conclusion"], "note": t["note"]})
