"""Completion time as time to event: Cox model over every trial, failures censored at the limit.

The paper analyses completion time over successful trials only, which conditions on
success: a condition that rescues hard trials can look slower. The time-to-event
view uses every trial: a success is an event at its completion time, a failure is
censored at the time limit (it had not completed by then). ``PHReg`` (statsmodels,
Efron ties) with the condition and object as fixed effects and robust sandwich
errors clustered by participant (Lin & Wei 1989); with ``analysis.small_sample`` the
Wald statistics are also referred to t on (participants - 1) df (``p_small``), which
the stars and CIs use. A hazard ratio above 1 means *faster* completion than the
reference level.
"""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pandas as pd
from scipy import stats
from statsmodels.duration.hazard_regression import PHReg

from assistdlo.analysis.models import NotEstimable, design, holm, stars
from assistdlo.analysis.params import AnalysisParams, StudyParams

__all__ = ["SURVIVAL_COLUMNS", "fit_time_to_event"]

SURVIVAL_COLUMNS = ["subgroup", "factor", "A", "B", "log_hr", "se", "hazard_ratio", "ci_low",
                    "ci_high", "z", "p_unc", "p_holm", "p_small", "p_holm_small", "stars", "n_trials",
                    "n_events", "n_clusters", "note"]


def fit_time_to_event(trials: pd.DataFrame, time_limit_s: float, study: StudyParams,
                      analysis: AnalysisParams, subgroup: str = "all",
                      order: dict | None = None) -> pd.DataFrame:
    """Pairwise hazard ratios of the condition (and object) levels, Holm within each factor.

    ``time_limit_s`` (s) censors the failures; ``study`` gives the default level order
    (:func:`~assistdlo.analysis.models.design`), ``analysis`` the inference settings.

    Raises
    ------
    NotEstimable
        No events, every trial an event at the same time, one participant, or a failed fit.
    """
    d = trials.reset_index(drop=True)
    event = d["success"].to_numpy(dtype=bool)
    time = np.where(event, d["completion_time_s"].to_numpy(dtype=float), time_limit_s)
    if d["participant"].nunique() < 2:
        raise NotEstimable("one participant: clustered errors need at least 2")
    if not event.any():
        raise NotEstimable("no trial completed (every trial censored)")
    factors = tuple(f for f in ("mode", "rope") if d[f].nunique() > 1)
    if not factors:
        raise NotEstimable("one condition and one object: nothing to compare")
    X, levels = design(d, factors, study, order)
    Xn = X.drop(columns="Intercept").to_numpy()
    if np.linalg.matrix_rank(Xn) < Xn.shape[1]:
        raise NotEstimable("rank-deficient design")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            res = PHReg(time, Xn, status=event.astype(float), ties="efron").fit(
                groups=d["participant"].to_numpy())
        except (np.linalg.LinAlgError, ValueError, ZeroDivisionError) as err:
            raise NotEstimable(f"Cox fit failed ({type(err).__name__}: {err})") from err
    beta = np.asarray(res.params, dtype=float)
    cov = np.asarray(res.cov_params(), dtype=float)
    names = list(X.columns[1:])
    idx = {n: i for i, n in enumerate(names)}
    n_cl = d["participant"].nunique()
    small = analysis.small_sample
    zq = (stats.t.ppf(0.5 + analysis.ci_level / 2, n_cl - 1) if small
          else stats.norm.ppf(0.5 + analysis.ci_level / 2))
    out = []
    for f in factors:
        rows = []
        for b_lev, a_lev in itertools.combinations(levels[f], 2):
            c = np.zeros(len(names))
            if f"{f}[{a_lev}]" in idx:
                c[idx[f"{f}[{a_lev}]"]] += 1
            if f"{f}[{b_lev}]" in idx:
                c[idx[f"{f}[{b_lev}]"]] -= 1
            est = float(c @ beta)
            var = float(c @ cov @ c)
            se = float(np.sqrt(var)) if np.isfinite(var) and var > 0 else np.nan
            ok = np.isfinite(se) and np.isfinite(est) and abs(est) < analysis.separation_abs_coef
            z = est / se if ok else np.nan
            note = "" if ok else "not estimable: no finite standard error or a level with no (or only) events"
            rows.append([subgroup, f, a_lev, b_lev, est, se, np.exp(est) if ok else np.nan,
                         np.exp(est - zq * se) if ok else np.nan, np.exp(est + zq * se) if ok else np.nan,
                         z, float(2 * stats.norm.sf(abs(z))) if ok else np.nan, np.nan,
                         float(2 * stats.t.sf(abs(z), n_cl - 1)) if ok else np.nan, np.nan, "", len(d),
                         int(event.sum()), n_cl, note])
        fam = pd.DataFrame(rows, columns=SURVIVAL_COLUMNS)
        fam["p_holm"] = holm(fam["p_unc"].to_numpy())
        fam["p_holm_small"] = holm(fam["p_small"].to_numpy())
        fam["stars"] = [stars(p, analysis) for p in fam["p_holm_small" if small else "p_holm"]]
        if n_cl < analysis.min_clusters_for_stars:
            fam["stars"] = ""
        out.append(fam)
    return pd.concat(out, ignore_index=True)
