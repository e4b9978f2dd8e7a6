"""The whole study analysis: descriptives, every model family, post-hoc contrasts (tidy tables).

:func:`analyse` returns a :class:`StudyAnalysis` whose ``tables`` are tidy
DataFrames with fixed column names (one row per observation of a statistic):

- ``success_by_mode`` / ``success_by_rope`` / ``success_cells``: ``subgroup, [rope,] [mode,]
  successes, trials, rate_pct, ci_low_pct, ci_high_pct`` (Wilson interval)
- ``tct_by_mode`` / ``tct_by_rope`` / ``tct_cells``: ``subgroup, [rope,] [mode,] n, mean, sd, median``
  (completion time of successful trials, s)
- ``subjective_by_mode``: ``subgroup, mode, item, n, mean, sd, median``
- ``rope_items_by_rope``: ``subgroup, rope, item, n, mean, sd, median`` (R-EXP, R-PROP)
- ``contrasts``: :data:`~assistdlo.analysis.models.CONTRAST_COLUMNS`
- ``models``: one row per fitted model with its diagnostics
- ``coefficients``: every fixed-effect coefficient with its standard errors
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from statsmodels.stats.proportion import proportion_confint

from assistdlo.analysis.models import CONTRAST_COLUMNS, ModelFit, fit_lmm, fit_success, pairwise
from assistdlo.analysis.schema import SURVEY_ITEMS
from assistdlo.errors import AssistDLOError
from assistdlo.params import Params

__all__ = ["ROPE_ITEMS", "SUBGROUPS", "StudyAnalysis", "analyse", "merge_survey"]

SUBGROUPS = ("all", "naive", "expert")
#: Items whose rope contrasts the paper tests (with completion time and success).
ROPE_ITEMS = ("R-EXP", "R-PROP")


@dataclass
class StudyAnalysis:
    """Result of :func:`analyse`: tidy ``tables``, the ``fits`` and ``failures`` (text)."""

    tables: dict[str, pd.DataFrame]
    fits: list[ModelFit]
    failures: list[str] = field(default_factory=list)


def merge_survey(trials: pd.DataFrame, survey: pd.DataFrame) -> pd.DataFrame:
    """Trial rows joined with their questionnaire answers (left join on participant, mode, rope)."""
    return trials.merge(survey, on=["participant", "mode", "rope"], how="left", validate="1:1")


def _subset(df: pd.DataFrame, subgroup: str) -> pd.DataFrame:
    return df if subgroup == "all" else df[df["expertise"] == subgroup]


def _describe(x: pd.Series) -> dict[str, float]:
    x = x.dropna().astype(float)
    return {"n": len(x), "mean": x.mean() if len(x) else np.nan,
            "sd": x.std(ddof=1) if len(x) > 1 else np.nan,
            "median": x.median() if len(x) else np.nan}


def _success_rows(df: pd.DataFrame, keys: list[str], ci: float) -> pd.DataFrame:
    rows = []
    for sg in SUBGROUPS:
        d = _subset(df, sg)
        for key, g in d.groupby(keys, sort=False) if keys else [((), d)]:
            k, n = int(g["success"].sum()), len(g)
            lo, hi = proportion_confint(k, n, alpha=1 - ci, method="wilson")
            key = key if isinstance(key, tuple) else (key,)
            rows.append({"subgroup": sg, **dict(zip(keys, key, strict=True)), "successes": k,
                         "trials": n, "rate_pct": 100.0 * k / n, "ci_low_pct": 100.0 * lo,
                         "ci_high_pct": 100.0 * hi})
    return pd.DataFrame(rows)


def _stat_rows(df: pd.DataFrame, keys: list[str], col: str) -> pd.DataFrame:
    rows = []
    for sg in SUBGROUPS:
        d = _subset(df, sg)
        for key, g in d.groupby(keys, sort=False):
            key = key if isinstance(key, tuple) else (key,)
            rows.append({"subgroup": sg, **dict(zip(keys, key, strict=True)), **_describe(g[col])})
    return pd.DataFrame(rows)


def _ordered(df: pd.DataFrame, params: Params) -> pd.DataFrame:
    """Sort rows by subgroup, rope and mode in the study's order."""
    cats = {"subgroup": list(SUBGROUPS), "mode": list(params.study.modes),
            "rope": list(params.study.ropes)}
    keys = [c for c in ("subgroup", "rope", "mode", "item") if c in df.columns]
    order = df[keys].copy()
    for c in keys:
        if c in cats:
            order[c] = pd.Categorical(order[c], categories=cats[c], ordered=True)
    return df.loc[order.sort_values(keys, kind="stable").index].reset_index(drop=True)


def descriptives(trials: pd.DataFrame, merged: pd.DataFrame | None, params: Params) -> dict[str, pd.DataFrame]:
    """The descriptive tables of the module doc."""
    ci = params.analysis.ci_level
    ok = trials[trials["success"]]
    out = {
        "success_by_mode": _success_rows(trials, ["mode"], ci),
        "success_by_rope": _success_rows(trials, ["rope"], ci),
        "success_cells": _success_rows(trials, ["rope", "mode"], ci),
        "tct_by_mode": _stat_rows(ok, ["mode"], "completion_time_s"),
        "tct_by_rope": _stat_rows(ok, ["rope"], "completion_time_s"),
        "tct_cells": _stat_rows(ok, ["rope", "mode"], "completion_time_s"),
    }
    if merged is not None:
        long = merged.melt(id_vars=["participant", "expertise", "mode", "rope"],
                           value_vars=list(SURVEY_ITEMS), var_name="item", value_name="answer")
        out["subjective_by_mode"] = _stat_rows(long, ["mode", "item"], "answer")
        out["rope_items_by_rope"] = _stat_rows(long[long["item"].isin(ROPE_ITEMS)], ["rope", "item"],
                                               "answer")
    return {k: _ordered(v, params) for k, v in out.items()}


def _families(trials: pd.DataFrame, merged: pd.DataFrame | None, params: Params):
    """Yield (label, thunk fitting one model, factors to contrast)."""
    ok = trials[trials["success"]]
    for sg in SUBGROUPS:
        yield (f"success {sg}", lambda sg=sg: fit_success(_subset(trials, sg), params, subgroup=sg),
               ("mode", "rope"))
        yield (f"tct {sg}", lambda sg=sg: fit_lmm(_subset(ok, sg), "completion_time_s", params,
                                                 subgroup=sg, metric="tct"), ("mode", "rope"))
        if merged is not None:
            for item in SURVEY_ITEMS:
                factors = ("mode", "rope") if item in ROPE_ITEMS else ("mode",)
                yield (f"{item} {sg}", lambda sg=sg, item=item: fit_lmm(
                    _subset(merged, sg), item, params, subgroup=sg), factors)
    for rope in params.study.ropes:
        for sg in SUBGROUPS:
            cell_t = _subset(trials[trials["rope"] == rope], sg)
            yield (f"success {sg} {rope}", lambda c=cell_t, sg=sg, rope=rope: fit_success(
                c, params, factors=("mode",), subgroup=sg, cell=rope), ("mode",))
            yield (f"tct {sg} {rope}", lambda c=cell_t, sg=sg, rope=rope: fit_lmm(
                c[c["success"]], "completion_time_s", params, factors=("mode",), subgroup=sg,
                cell=rope, metric="tct"), ("mode",))


def _model_row(f: ModelFit) -> dict:
    return {"metric": f.metric, "subgroup": f.subgroup, "cell": f.cell, "model": f.kind,
            "n_obs": f.n_obs, "n_participants": f.n_groups, "tests_use": f.stars_cov,
            "optimizer": f.extra.get("optimizer", ""), "reml_llf": f.extra.get("reml_llf", np.nan),
            "participant_sd": f.extra.get("participant_sd", np.nan),
            "residual_sd": f.extra.get("residual_sd", np.nan),
            "exchangeable_corr": f.extra.get("exchangeable_corr", np.nan),
            "notes": " | ".join(f.notes), "warnings": " | ".join(f.warnings)}


def analyse(trials: pd.DataFrame, survey: pd.DataFrame | None = None,
            params: Params | None = None) -> StudyAnalysis:
    """Run every descriptive table, model and post-hoc family on validated tables.

    A model that fails is listed in ``failures`` and in the ``models`` table; the
    other families still run.
    """
    params = params or Params()
    merged = merge_survey(trials, survey) if survey is not None else None
    tables = descriptives(trials, merged, params)
    fits: list[ModelFit] = []
    contrasts: list[pd.DataFrame] = []
    failures: list[str] = []
    for label, thunk, factors in _families(trials, merged, params):
        # Warnings raised outside the fitters' own records (numpy on degenerate cells, ...)
        # are attached to the fit too: surfaced in the report, never swallowed.
        with warnings.catch_warnings(record=True) as ws:
            warnings.simplefilter("always")
            try:
                fit = thunk()
            except (AssistDLOError, np.linalg.LinAlgError, ValueError) as err:
                failures.append(f"{label}: {type(err).__name__}: {err}")
                continue
            for factor in factors:
                if len(fit.levels.get(factor, [])) > 1:
                    contrasts.append(pairwise(fit, factor, params))
        fits.append(fit)
        for w in ws:
            msg = f"{w.category.__name__}: {str(w.message).strip().splitlines()[0]}"
            if msg not in fit.warnings:
                fit.warnings.append(msg)
    tables["contrasts"] = (pd.concat(contrasts, ignore_index=True) if contrasts
                           else pd.DataFrame(columns=CONTRAST_COLUMNS))
    tables["models"] = pd.DataFrame([_model_row(f) for f in fits])
    tables["coefficients"] = pd.concat([f.coef_table() for f in fits], ignore_index=True)
    return StudyAnalysis(tables=tables, fits=fits, failures=failures)
