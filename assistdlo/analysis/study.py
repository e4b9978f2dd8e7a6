"""The whole study analysis: descriptives, every model family, post-hoc contrasts (tidy tables).

Works for any design (:class:`~assistdlo.analysis.design.StudyDesign`): conditions
(``mode``), objects (``rope``) and groups (``expertise``) with any names and level
counts, repeated trials per participant and cell (clusters are participants).
:func:`analyse` returns a :class:`StudyAnalysis` whose ``tables`` are tidy
DataFrames with fixed column names:

- ``success_by_mode`` / ``success_by_rope`` / ``success_cells``: ``subgroup, [rope,] [mode,]
  successes, trials, n_participants, rate_pct, ci_low_pct, ci_high_pct`` (Wilson) and
  ``cluster_ci_low_pct, cluster_ci_high_pct`` (participant bootstrap, percentile)
- ``tct_by_mode`` / ``tct_by_rope`` / ``tct_cells``: ``subgroup, [rope,] [mode,] n,
  n_participants, mean, sd, median, cluster_ci_low, cluster_ci_high`` (successful trials, s)
- ``subjective_by_mode``: ``subgroup, mode, item, n, mean, sd, median``
- ``rope_items_by_rope``: the same by ``rope`` for the items about the object
- ``contrasts``: :data:`~assistdlo.analysis.contrasts.CONTRAST_COLUMNS`
- ``interactions``: :data:`~assistdlo.analysis.contrasts.INTERACTION_COLUMNS`
  (condition x group, GEE and LMM)
- ``time_to_event``: :data:`~assistdlo.analysis.survival.SURVIVAL_COLUMNS`
- ``models``: one row per model (fitted or not estimable) with its diagnostics
- ``coefficients``: every fixed-effect coefficient with its standard errors

Parameters come as the two sections the analysis reads: ``study``
(:class:`~assistdlo.analysis.params.StudyParams`: time limit, default level order) and
``analysis`` (:class:`~assistdlo.analysis.params.AnalysisParams`: models, intervals,
bootstrap).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from statsmodels.stats.proportion import proportion_confint

from assistdlo.analysis.contrasts import (
    CONTRAST_COLUMNS,
    INTERACTION_COLUMNS,
    interaction_test,
    pairwise,
)
from assistdlo.analysis.design import StudyDesign, infer_design
from assistdlo.analysis.models import ModelFit, fit_lmm, fit_success
from assistdlo.analysis.params import AnalysisParams, StudyParams
from assistdlo.analysis.survival import SURVIVAL_COLUMNS, fit_time_to_event
from assistdlo.errors import AssistDLOError

__all__ = ["StudyAnalysis", "analyse", "merge_survey"]

_FIT_ERRORS = (AssistDLOError, ArithmeticError, np.linalg.LinAlgError, ValueError, IndexError, KeyError)
INTERACTION = "mode:expertise"


@dataclass
class StudyAnalysis:
    """Result of :func:`analyse`: tidy ``tables``, the ``fits``, ``failures`` (text) and the design."""

    tables: dict[str, pd.DataFrame]
    fits: list[ModelFit]
    design: StudyDesign
    failures: list[str] = field(default_factory=list)


def merge_survey(trials: pd.DataFrame, survey: pd.DataFrame) -> pd.DataFrame:
    """Questionnaire rows with each participant's group (``expertise``) attached."""
    groups = trials.groupby("participant", sort=False)["expertise"].first()
    out = survey.copy()
    out["expertise"] = out["participant"].map(groups)
    return out


def _subset(df: pd.DataFrame, subgroup: str) -> pd.DataFrame:
    return df if subgroup == "all" else df[df["expertise"] == subgroup]


def _bootstrap(num: np.ndarray, den: np.ndarray, rng: np.random.Generator, reps: int,
               level: float) -> tuple[float, float]:
    """Percentile interval of sum(num)/sum(den) over participants resampled with replacement."""
    if len(num) < 2:
        return np.nan, np.nan
    idx = rng.integers(0, len(num), size=(reps, len(num)))
    d = den[idx].sum(axis=1)
    r = np.where(d > 0, num[idx].sum(axis=1) / np.where(d > 0, d, 1), np.nan)
    r = r[np.isfinite(r)]
    if len(r) == 0:
        return np.nan, np.nan
    return tuple(float(v) for v in np.quantile(r, [(1 - level) / 2, (1 + level) / 2]))  # type: ignore[return-value]


def _success_rows(df: pd.DataFrame, keys: list[str], subgroups: tuple[str, ...],
                  analysis: AnalysisParams) -> pd.DataFrame:
    a = analysis
    rng = np.random.default_rng(a.bootstrap_seed)
    rows = []
    for sg in subgroups:
        d = _subset(df, sg)
        for key, g in d.groupby(keys, sort=False) if keys else [((), d)]:
            k, n = int(g["success"].sum()), len(g)
            lo, hi = proportion_confint(k, n, alpha=1 - a.ci_level, method="wilson")
            per = g.groupby("participant", sort=False)["success"].agg(["sum", "count"])
            blo, bhi = _bootstrap(per["sum"].to_numpy(float), per["count"].to_numpy(float), rng,
                                  a.bootstrap_reps, a.ci_level)
            key = key if isinstance(key, tuple) else (key,)
            rows.append({"subgroup": sg, **dict(zip(keys, key, strict=True)), "successes": k,
                         "trials": n, "n_participants": len(per), "rate_pct": 100.0 * k / n,
                         "ci_low_pct": 100.0 * lo, "ci_high_pct": 100.0 * hi,
                         "cluster_ci_low_pct": 100.0 * blo, "cluster_ci_high_pct": 100.0 * bhi})
    return pd.DataFrame(rows, columns=["subgroup", *keys, "successes", "trials", "n_participants",
                                       "rate_pct", "ci_low_pct", "ci_high_pct", "cluster_ci_low_pct",
                                       "cluster_ci_high_pct"])


def _describe(x: pd.Series) -> dict[str, float]:
    x = x.dropna().astype(float)
    return {"n": len(x), "mean": x.mean() if len(x) else np.nan,
            "sd": x.std(ddof=1) if len(x) > 1 else np.nan,
            "median": x.median() if len(x) else np.nan}


def _stat_rows(df: pd.DataFrame, keys: list[str], col: str, subgroups: tuple[str, ...],
               analysis: AnalysisParams | None = None) -> pd.DataFrame:
    """Descriptives per subgroup and key; with ``analysis`` also the cluster-bootstrap interval."""
    rng = np.random.default_rng(analysis.bootstrap_seed) if analysis else None
    rows = []
    for sg in subgroups:
        d = _subset(df, sg)
        for key, g in d.groupby(keys, sort=False):
            key = key if isinstance(key, tuple) else (key,)
            row = {"subgroup": sg, **dict(zip(keys, key, strict=True)), **_describe(g[col])}
            if rng is not None:
                per = g.dropna(subset=[col]).groupby("participant", sort=False)[col].agg(["sum", "count"])
                row["n_participants"] = len(per)
                row["cluster_ci_low"], row["cluster_ci_high"] = _bootstrap(
                    per["sum"].to_numpy(float), per["count"].to_numpy(float), rng,
                    analysis.bootstrap_reps, analysis.ci_level)
            rows.append(row)
    cols = ["subgroup", *keys, "n", "mean", "sd", "median"]
    if rng is not None:
        cols += ["n_participants", "cluster_ci_low", "cluster_ci_high"]
    return pd.DataFrame(rows, columns=cols)


def _ordered(df: pd.DataFrame, design: StudyDesign) -> pd.DataFrame:
    """Sort rows by subgroup, rope, mode and item in the design's order."""
    if df.empty:
        return df
    cats = {"subgroup": list(design.analysed_subgroups()), "mode": list(design.conditions),
            "rope": list(design.objects), "item": [i.name for i in design.items]}
    keys = [c for c in ("subgroup", "rope", "mode", "item") if c in df.columns]
    order = df[keys].copy()
    for c in keys:
        order[c] = pd.Categorical(order[c], categories=cats[c], ordered=True)
    return df.loc[order.sort_values(keys, kind="stable").index].reset_index(drop=True)


def descriptives(trials: pd.DataFrame, merged: pd.DataFrame | None, analysis: AnalysisParams,
                 design: StudyDesign) -> dict[str, pd.DataFrame]:
    """The descriptive tables of the module doc (intervals: ``analysis.ci_level``, bootstrap)."""
    sgs = design.analysed_subgroups()
    ok = trials[trials["success"]]
    out = {
        "success_by_mode": _success_rows(trials, ["mode"], sgs, analysis),
        "success_by_rope": _success_rows(trials, ["rope"], sgs, analysis),
        "success_cells": _success_rows(trials, ["rope", "mode"], sgs, analysis),
        "tct_by_mode": _stat_rows(ok, ["mode"], "completion_time_s", sgs, analysis),
        "tct_by_rope": _stat_rows(ok, ["rope"], "completion_time_s", sgs, analysis),
        "tct_cells": _stat_rows(ok, ["rope", "mode"], "completion_time_s", sgs, analysis),
    }
    if merged is not None and design.items:
        names = [i.name for i in design.items]
        long = merged.melt(id_vars=["participant", "expertise", "mode", "rope"], value_vars=names,
                           var_name="item", value_name="answer")
        out["subjective_by_mode"] = _stat_rows(long, ["mode", "item"], "answer", sgs)
        by_obj = [i.name for i in design.items if i.by_object]
        if by_obj:
            out["rope_items_by_rope"] = _stat_rows(long[long["item"].isin(by_obj)], ["rope", "item"],
                                                   "answer", sgs)
    return {k: _ordered(v, design) for k, v in out.items()}


def _families(trials: pd.DataFrame, merged: pd.DataFrame | None, study: StudyParams,
              analysis: AnalysisParams, design: StudyDesign):
    """Yield (metric, subgroup, cell, terms, thunk fitting one model, factors to contrast)."""
    order = design.order()
    ok = trials[trials["success"]]
    main = ("mode", "rope")
    items = list(design.items) if merged is not None else []
    s, a = study, analysis
    for sg in design.analysed_subgroups():
        yield ("success", sg, "", main, lambda sg=sg: fit_success(
            _subset(trials, sg), s, a, subgroup=sg, order=order), main)
        yield ("tct", sg, "", main, lambda sg=sg: fit_lmm(
            _subset(ok, sg), "completion_time_s", s, a, subgroup=sg, metric="tct", order=order), main)
        for item in items:
            yield (item.name, sg, "", main, lambda sg=sg, item=item: fit_lmm(
                _subset(merged, sg), item.name, s, a, subgroup=sg, order=order),
                main if item.by_object else ("mode",))
    if len(design.objects) > 1:
        for rope in design.objects:
            for sg in design.analysed_subgroups():
                cell_t = _subset(trials[trials["rope"] == rope], sg)
                yield ("success", sg, rope, ("mode",), lambda c=cell_t, sg=sg, rope=rope: fit_success(
                    c, s, a, factors=("mode",), subgroup=sg, cell=rope, order=order), ("mode",))
                yield ("tct", sg, rope, ("mode",), lambda c=cell_t, sg=sg, rope=rope: fit_lmm(
                    c[c["success"]], "completion_time_s", s, a, factors=("mode",), subgroup=sg,
                    cell=rope, metric="tct", order=order), ("mode",))


def _interaction_families(trials: pd.DataFrame, merged: pd.DataFrame | None, study: StudyParams,
                          analysis: AnalysisParams, design: StudyDesign):
    """Condition x group models over all participants: (metric, thunk)."""
    if len(design.groups) < 2 or len(design.conditions) < 2:
        return
    order = design.order()
    f = ("mode", "expertise", INTERACTION, "rope")
    s, a = study, analysis
    yield "success", lambda: fit_success(trials, s, a, factors=f, order=order, cell="")
    yield "tct", lambda: fit_lmm(trials[trials["success"]], "completion_time_s", s, a, factors=f,
                                 metric="tct", order=order)
    for item in (design.items if merged is not None else ()):
        yield item.name, lambda item=item: fit_lmm(merged, item.name, s, a, factors=f, order=order)


def _terms(terms: tuple[str, ...]) -> str:
    return " + ".join(t.replace(":", " x ") for t in terms)


def _model_row(f: ModelFit, terms: tuple[str, ...]) -> dict:
    f.extra["terms"] = _terms(terms)
    return {"metric": f.metric, "subgroup": f.subgroup, "cell": f.cell, "model": f.kind,
            "terms": _terms(terms), "n_obs": f.n_obs, "n_participants": f.n_groups, "tests_use": f.stars_cov,
            "optimizer": f.extra.get("optimizer", ""), "reml_llf": f.extra.get("reml_llf", np.nan),
            "participant_sd": f.extra.get("participant_sd", np.nan),
            "residual_sd": f.extra.get("residual_sd", np.nan),
            "exchangeable_corr": f.extra.get("exchangeable_corr", np.nan),
            "notes": " | ".join(f.notes), "warnings": " | ".join(f.warnings)}


def _failed_row(metric: str, sg: str, cell: str, terms: tuple[str, ...], err: Exception) -> dict:
    return {"metric": metric, "subgroup": sg, "cell": cell, "model": "not estimable",
            "terms": _terms(terms), "n_obs": 0,
            "n_participants": 0, "tests_use": "", "optimizer": "", "reml_llf": np.nan,
            "participant_sd": np.nan, "residual_sd": np.nan, "exchangeable_corr": np.nan,
            "notes": f"not estimable ({err})", "warnings": ""}


def _fit_recorded(thunk) -> tuple[ModelFit | None, Exception | None]:
    """Run a fit, attaching warnings raised outside the fitters' own records to it."""
    with warnings.catch_warnings(record=True) as ws:
        warnings.simplefilter("always")
        try:
            fit = thunk()
        except _FIT_ERRORS as err:
            return None, err
    for w in ws:
        msg = f"{w.category.__name__}: {str(w.message).strip().splitlines()[0]}"
        if msg not in fit.warnings:
            fit.warnings.append(msg)
    return fit, None


def analyse(trials: pd.DataFrame, survey: pd.DataFrame | None = None, *,
            study: StudyParams | None = None, analysis: AnalysisParams | None = None,
            design: StudyDesign | None = None) -> StudyAnalysis:
    """Run every descriptive table, model and post-hoc family on validated tables.

    A model that cannot be estimated is a ``not estimable`` row of the ``models``
    table (with why) and a line of ``failures``; the other families still run.

    Parameters
    ----------
    study, analysis : StudyParams, AnalysisParams, optional
        The ``[study]`` and ``[analysis]`` sections (default: the paper's values).
    design : StudyDesign, optional
        Level order, items, subgroups, time limit (default: from the data).
    """
    study = study or StudyParams()
    analysis = analysis or AnalysisParams()
    design = infer_design(trials, survey, design, study.time_limit_s)
    merged = merge_survey(trials, survey) if survey is not None else None
    tables = descriptives(trials, merged, analysis, design)
    fits: list[ModelFit] = []
    rows, contrasts, inter, failures = [], [], [], []
    for metric, sg, cell, terms, thunk, factors in _families(trials, merged, study, analysis, design):
        fit, err = _fit_recorded(thunk)
        if fit is None:
            failures.append(f"{metric} {sg} {cell}".strip() + f": not estimable ({err})")
            rows.append(_failed_row(metric, sg, cell, terms, err))
            continue
        for factor in factors:
            if len(fit.levels.get(factor, [])) > 1:
                contrasts.append(pairwise(fit, factor, analysis))
        fits.append(fit)
        rows.append(_model_row(fit, terms))
    for metric, thunk in _interaction_families(trials, merged, study, analysis, design):
        terms = ("mode", "expertise", INTERACTION, "rope")
        fit, err = _fit_recorded(thunk)
        if fit is None:
            failures.append(f"{metric} condition x group: not estimable ({err})")
            rows.append(_failed_row(metric, "all", "", terms, err))
            inter.append({**dict.fromkeys(INTERACTION_COLUMNS, np.nan), "metric": metric,
                          "subgroup": "all", "model": "not estimable", "term": INTERACTION,
                          "cov": "", "cov_small_sample": "", "note": f"not estimable ({err})"})
            continue
        fits.append(fit)
        rows.append(_model_row(fit, terms))
        inter.append(interaction_test(fit, INTERACTION, analysis))
    tte = []
    for sg in design.analysed_subgroups():
        try:
            tte.append(fit_time_to_event(_subset(trials, sg), design.time_limit_s
                                         or study.time_limit_s, study, analysis, sg, design.order()))
        except _FIT_ERRORS as err:
            failures.append(f"time to event {sg}: not estimable ({err})")
    tables["contrasts"] = (pd.concat(contrasts, ignore_index=True) if contrasts
                           else pd.DataFrame(columns=CONTRAST_COLUMNS))
    tables["interactions"] = pd.DataFrame(inter, columns=INTERACTION_COLUMNS)
    tables["time_to_event"] = (pd.concat(tte, ignore_index=True) if tte
                               else pd.DataFrame(columns=SURVIVAL_COLUMNS))
    tables["models"] = pd.DataFrame(rows)
    coefs = [f.coef_table() for f in fits]
    tables["coefficients"] = pd.concat(coefs, ignore_index=True) if coefs else pd.DataFrame(
        columns=["model", "cell", "subgroup", "metric", "term", "estimate"])
    return StudyAnalysis(tables=tables, fits=fits, design=design, failures=failures)
