"""Post-hoc tests of fitted models: pairwise level contrasts with effect sizes, and the
condition x group interaction test.

Inference (``analysis.small_sample`` of :class:`~assistdlo.analysis.params.AnalysisParams`,
default on; both tests take that section):

- asymptotic: Wald z against the normal (``p_unc``, Holm ``p_holm``); GEE with the
  covariance named by ``analysis.gee_stars_cov``, LMM with lme4's REML covariance;
- small sample: the same Wald statistic against Student's t on ``clusters - 1`` df
  (``p_small``, Holm ``p_holm_small``); the stars and the 95 % CIs use it. With the
  bias-reduced (Mancl-DeRouen) GEE covariance this is the correction recommended for
  few clusters (Mancl & DeRouen 2001; Li & Redden 2015). Firth fits use penalised
  likelihood-ratio tests (no clustering), the same p in both columns.
- a family fitted on fewer participants than ``analysis.min_clusters_for_stars``
  gets no stars, only a note.

A contrast whose standard error is zero or not finite is not estimable: its p-values
are NaN and ``note`` says why (never a division by zero).

Effect sizes (``effect_kind``, ``effect``, ``ci_low``, ``ci_high``): odds ratio for
success, mean difference in seconds for completion time, the difference divided by
the model's total SD (participant + residual) for questionnaire items.
"""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
from scipy import stats

from assistdlo.analysis.firth import firth_logit, firth_lrt
from assistdlo.analysis.models import ModelFit, _sqrt, holm, stars
from assistdlo.analysis.params import AnalysisParams
from assistdlo.errors import InputError, SolverError

__all__ = ["CONTRAST_COLUMNS", "INTERACTION_COLUMNS", "interaction_test", "pairwise"]

CONTRAST_COLUMNS = ["metric", "subgroup", "cell", "factor", "A", "B", "estimate", "se", "z",
                    "p_unc", "p_holm", "df", "p_small", "p_holm_small", "stars", "effect_kind",
                    "effect", "ci_low", "ci_high", "se_robust", "p_robust", "p_exact", "method",
                    "n_obs", "n_clusters", "note"]
INTERACTION_COLUMNS = ["metric", "subgroup", "model", "term", "chisq", "df", "p", "F", "df_denom",
                       "p_small_sample", "cov", "cov_small_sample", "n_obs", "n_clusters", "note"]


def _null_map(names: list[str], a: str | None, b: str | None) -> np.ndarray:
    """``T`` (p, p-1) with ``beta = T gamma`` under H0 'level a = level b' (None = reference)."""
    idx = {n: i for i, n in enumerate(names)}
    T = np.eye(len(names))
    if a is None or b is None:
        return np.delete(T, idx[a or b], axis=1)  # type: ignore[index]
    T[idx[b], idx[a]] = 1.0            # beta_b follows gamma_a
    return np.delete(T, idx[b], axis=1)


def _fisher(fit: ModelFit, factor: str, a: str | None, b: str | None) -> float:
    """Fisher's exact test (two-sided) of success between levels a and b (None = reference),
    pooled over the other factors: a sensitivity check next to the Firth test."""
    idx = {n: i for i, n in enumerate(fit.names)}
    cols = [i for n, i in idx.items() if n.startswith(f"{factor}[") and ":" not in n]

    def member(col: str | None) -> np.ndarray:
        if col is None:
            return ~np.any(fit.X[:, cols] == 1.0, axis=1)
        return fit.X[:, idx[col]] == 1.0

    ma, mb = member(a), member(b)
    table = [[int(fit.y[ma].sum()), int((1 - fit.y[ma]).sum())],
             [int(fit.y[mb].sum()), int((1 - fit.y[mb]).sum())]]
    return float(stats.fisher_exact(table)[1])


def _effect(fit: ModelFit, est: float, lo: float, hi: float) -> tuple[str, float, float, float]:
    if fit.metric == "success":
        return "odds ratio", float(np.exp(est)), float(np.exp(lo)), float(np.exp(hi))
    if fit.metric == "tct":
        return "difference (s)", est, lo, hi
    sd = float(fit.extra.get("total_sd", np.nan))
    if not np.isfinite(sd) or sd <= 0:
        return "standardised difference", np.nan, np.nan, np.nan
    return "standardised difference", est / sd, lo / sd, hi / sd


def _bad_se(se: float) -> str:
    if not np.isfinite(se):
        return "not estimable: standard error not finite (covariance not positive definite)"
    if se <= 0:
        return "not estimable: standard error is 0 (no variation left to test against)"
    return ""


def pairwise(fit: ModelFit, factor: str, analysis: AnalysisParams) -> pd.DataFrame:
    """All pairwise level contrasts of ``factor`` (A minus B, A the later level), Holm within them."""
    a_par = analysis
    levels = fit.levels.get(factor, [])
    names = fit.names
    idx = {n: i for i, n in enumerate(names)}
    cov = fit.covs[fit.stars_cov]
    dfree = max(fit.n_groups - 1, 1)
    level = a_par.ci_level
    q = (stats.t.ppf(0.5 + level / 2, dfree) if a_par.small_sample and fit.kind != "Firth"
         else stats.norm.ppf(0.5 + level / 2))
    rows = []
    for b_lev, a_lev in itertools.combinations(levels, 2):
        c = np.zeros(len(names))
        ca, cb = f"{factor}[{a_lev}]", f"{factor}[{b_lev}]"
        if ca in idx:
            c[idx[ca]] += 1.0
        if cb in idx:
            c[idx[cb]] -= 1.0
        est = float(c @ fit.beta)
        se = float(_sqrt(c @ cov @ c))
        note = _bad_se(se)
        z = p = p_small = np.nan
        p_exact = np.nan
        if fit.kind == "Firth":
            method = "Firth penalised LRT"
            T = _null_map(names, ca if ca in idx else None, cb if cb in idx else None)
            try:
                _, p = firth_lrt(fit.X, fit.y, T, max_iter=a_par.firth_max_iter, tol=a_par.firth_tol)
                note = ""                  # the likelihood-ratio test needs no standard error
            except (SolverError, InputError, np.linalg.LinAlgError) as err:
                note = f"not estimable: restricted Firth fit failed ({err})"
            p_small = p
            if not _bad_se(se):
                z = est / se
            p_exact = _fisher(fit, factor, ca if ca in idx else None, cb if cb in idx else None)
        else:
            method = (f"GEE Wald ({fit.stars_cov.replace('_', '-')} cov)" if fit.kind == "GEE"
                      else "LMM Wald (REML)")
            if not note:
                z = est / se
                p = float(2.0 * stats.norm.sf(abs(z)))
                p_small = float(2.0 * stats.t.sf(abs(z), dfree))
        lo, hi = (est - q * se, est + q * se) if not _bad_se(se) else (np.nan, np.nan)
        kind, eff, e_lo, e_hi = _effect(fit, est, lo, hi)
        se_r = p_r = np.nan
        if "robust" in fit.covs:
            se_r = float(_sqrt(c @ fit.covs["robust"] @ c))
            if not _bad_se(se_r):
                p_r = float(2.0 * stats.norm.sf(abs(est / se_r)))
        rows.append([fit.metric, fit.subgroup, fit.cell, factor, a_lev, b_lev, est, se, z, p,
                     np.nan, dfree if fit.kind != "Firth" else np.nan, p_small, np.nan, "", kind,
                     eff, e_lo, e_hi, se_r, p_r, p_exact, method, fit.n_obs, fit.n_groups, note])
    out = pd.DataFrame(rows, columns=CONTRAST_COLUMNS)
    if len(out):
        out["p_holm"] = holm(out["p_unc"].to_numpy())
        out["p_holm_small"] = holm(out["p_small"].to_numpy())
        basis = out["p_holm_small"] if a_par.small_sample else out["p_holm"]
        if fit.n_groups < a_par.min_clusters_for_stars:
            out["stars"] = ""
            few = (f"{fit.n_groups} participants (< {a_par.min_clusters_for_stars}, "
                   "analysis.min_clusters_for_stars): no stars")
            out["note"] = [f"{n}; {few}" if n else few for n in out["note"]]
        else:
            out["stars"] = [stars(p, a_par) for p in basis]
    return out


def _wald(beta: np.ndarray, V: np.ndarray) -> tuple[float, str]:
    """Wald chi-square ``beta' V^-1 beta`` or NaN with why (singular / non-finite covariance)."""
    if not (np.all(np.isfinite(V)) and np.all(np.isfinite(beta))):
        return np.nan, "covariance or coefficients not finite"
    if np.linalg.matrix_rank(V) < len(beta):
        return np.nan, "singular covariance of the interaction coefficients"
    return float(beta @ np.linalg.solve(V, beta)), ""


def interaction_test(fit: ModelFit, term: str, analysis: AnalysisParams) -> dict:
    """Joint Wald test that every coefficient of interaction ``term`` (e.g. ``"mode:expertise"``) is 0.

    Asymptotic: chi-square on q df (GEE robust sandwich as geepack's ``anova``; LMM REML
    covariance as a Wald test on lme4's ``vcov``). Small sample: ``F = W / q`` on
    ``(q, clusters - 1)`` df, W with the bias-reduced GEE covariance (LMM: REML). Firth:
    penalised likelihood-ratio chi-square, no F.
    """
    a, b = term.split(":")
    cols = [i for i, n in enumerate(fit.names) if n.startswith(f"{a}[") and f"]:{b}[" in n]
    q = len(cols)
    dd = max(fit.n_groups - 1, 1)
    row = {"metric": fit.metric, "subgroup": fit.subgroup, "model": fit.kind, "term": term,
           "chisq": np.nan, "df": q, "p": np.nan, "F": np.nan, "df_denom": dd,
           "p_small_sample": np.nan, "cov": "", "cov_small_sample": "", "n_obs": fit.n_obs,
           "n_clusters": fit.n_groups, "note": ""}
    if q == 0:
        row["note"] = "not estimable: no interaction coefficients (one level of a factor)"
        return row
    bsub = fit.beta[cols]
    if fit.kind == "Firth":
        T = np.delete(np.eye(len(fit.names)), cols, axis=1)
        try:
            full = firth_logit(fit.X, fit.y, max_iter=analysis.firth_max_iter,
                               tol=analysis.firth_tol)
            stat, p = firth_lrt(fit.X, fit.y, T, full=full, max_iter=analysis.firth_max_iter,
                                tol=analysis.firth_tol)
        except (SolverError, InputError, np.linalg.LinAlgError) as err:
            row["note"] = f"not estimable: Firth fit failed ({err})"
            return row
        row.update(chisq=stat, p=p, cov="penalised LRT", note="separation: Firth penalised "
                   "likelihood-ratio test (observations independent); no small-sample F")
        return row
    asym, small = ("robust", analysis.gee_stars_cov) if fit.kind == "GEE" else ("model", "model")
    W, why = _wald(bsub, fit.covs[asym][np.ix_(cols, cols)])
    W2, why2 = _wald(bsub, fit.covs[small][np.ix_(cols, cols)])
    row.update(cov=asym, cov_small_sample=small)
    if np.isfinite(W):
        row.update(chisq=W, p=float(stats.chi2.sf(W, q)))
    if np.isfinite(W2):
        row.update(F=W2 / q, p_small_sample=float(stats.f.sf(W2 / q, q, dd)))
    notes = [f"not estimable ({w})" for w in dict.fromkeys((why, why2)) if w]
    row["note"] = "; ".join(notes)
    return row
