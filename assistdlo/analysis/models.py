"""The study's models: GEE for success, linear mixed models for times and answers, Firth fallback.

- Success: GEE, binomial family, logit link, exchangeable working correlation,
  clusters = participant, fixed effects mode (+ rope). Both the robust sandwich and
  the Mancl-DeRouen bias-reduced covariance are kept; ``params.analysis.gee_stars_cov``
  says which one the p-values behind the stars use.
- Separation (a mode or rope level at 0 % or 100 %, or a fitted coefficient that is
  NaN or beyond ``params.analysis.separation_abs_coef``): the GEE is replaced by
  Firth's penalised logistic regression with penalised likelihood-ratio tests
  (:mod:`assistdlo.analysis.firth`), which stays finite; the fit records why.
- Completion time (successful trials) and each questionnaire item: ``MixedLM`` with
  a random intercept per participant, REML, fitted with every optimizer in
  ``params.analysis.lmm_optimizers``; the highest REML log-likelihood among the
  converged fits is kept. Convergence and boundary warnings are recorded on the fit
  (``warnings``, ``notes``) and shown in the report.

Fixed-effect designs use treatment coding with the first level of
``params.study.modes`` / ``params.study.ropes`` present as reference (PT, Green);
columns are named ``Intercept``, ``mode[VA]``, ``rope[Blue]``, ...
"""

from __future__ import annotations

import gc
import itertools
import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import statsmodels.api as sm
from scipy.stats import fisher_exact, norm
from statsmodels.stats.multitest import multipletests

from assistdlo.analysis.firth import firth_logit, firth_lrt
from assistdlo.errors import InputError
from assistdlo.params import Params

__all__ = [
    "CONTRAST_COLUMNS",
    "ModelFit",
    "design",
    "fit_lmm",
    "fit_success",
    "holm",
    "pairwise",
    "separation_reasons",
    "stars",
]

CONTRAST_COLUMNS = ["metric", "subgroup", "cell", "factor", "A", "B", "estimate", "se", "z",
                    "p_unc", "p_holm", "stars", "se_robust", "p_robust", "p_exact", "method", "n_obs"]


@dataclass
class ModelFit:
    """One fitted model and what the report must say about it.

    ``covs`` maps a covariance name (``robust``, ``bias_reduced``, ``model``,
    ``penalised``) to a (p, p) matrix over ``names``; ``stars_cov`` names the one
    the tests use.
    """

    metric: str
    subgroup: str
    cell: str
    kind: str                      # "GEE", "LMM" or "Firth"
    names: list[str]
    beta: np.ndarray               # (p,)
    covs: dict[str, np.ndarray]
    stars_cov: str
    n_obs: int
    n_groups: int
    levels: dict[str, list[str]]
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    extra: dict[str, float | str] = field(default_factory=dict)
    X: np.ndarray | None = None    # kept for Firth likelihood-ratio tests
    y: np.ndarray | None = None

    def coef_table(self) -> pd.DataFrame:
        """Tidy coefficients: ``term, estimate, se_<cov> ...``."""
        out = pd.DataFrame({"term": self.names, "estimate": self.beta})
        for k, v in self.covs.items():
            out[f"se_{k}"] = _sqrt(np.diag(v))
        for col, val in (("metric", self.metric), ("subgroup", self.subgroup), ("cell", self.cell),
                         ("model", self.kind)):
            out.insert(0, col, val)
        return out


def _sqrt(v: np.ndarray | float) -> np.ndarray:
    """Square root of variances; a negative variance (broken covariance) gives NaN, silently."""
    v = np.asarray(v, dtype=float)
    return np.sqrt(np.where(v >= 0, v, np.nan))


def stars(p: float, params: Params | None = None) -> str:
    """'***', '**', '*' or '' for p below ``params.analysis.star_3/2/1`` (0.001/0.01/0.05)."""
    a = (params or Params()).analysis
    if not np.isfinite(p):
        return ""
    return "***" if p < a.star_3 else "**" if p < a.star_2 else "*" if p < a.star_1 else ""


def holm(p: np.ndarray | list[float]) -> np.ndarray:
    """Holm step-down adjusted p-values (``statsmodels multipletests``), NaN kept as NaN."""
    p = np.asarray(p, dtype=float)
    out = np.full(p.shape, np.nan)
    ok = np.isfinite(p)
    if ok.any():
        # multipletests(method="holm") calls gc.collect(), which costs ~0.5 s with a
        # large heap; freezing the heap first makes that collection nearly free.
        gc.freeze()
        try:
            out[ok] = multipletests(p[ok], method="holm")[1]
        finally:
            gc.unfreeze()
    return out


def design(df: pd.DataFrame, factors: tuple[str, ...], params: Params) -> tuple[pd.DataFrame, dict]:
    """Treatment-coded fixed-effect design (n, p) and the levels present per factor."""
    order = {"mode": params.study.modes, "rope": params.study.ropes}
    cols: dict[str, np.ndarray] = {"Intercept": np.ones(len(df))}
    levels: dict[str, list[str]] = {}
    for f in factors:
        present = set(df[f])
        lv = [lev for lev in order[f] if lev in present]
        levels[f] = lv
        for lev in lv[1:]:
            cols[f"{f}[{lev}]"] = (df[f] == lev).to_numpy(dtype=float)
    return pd.DataFrame(cols, index=df.index), levels


def separation_reasons(df: pd.DataFrame, factors: tuple[str, ...], outcome: str = "success") -> list[str]:
    """All-success / all-failure margins of the outcome over each factor level (and overall)."""
    y = df[outcome].astype(bool)
    out = []
    if y.all() or (~y).all():
        out.append(f"every trial is a {'success' if y.all() else 'failure'}")
    for f in factors:
        for lev, g in y.groupby(df[f], sort=False):
            k, n = int(g.sum()), len(g)
            if k in (0, n):
                out.append(f"{f} {lev!r}: {k}/{n} successes")
    return out


def _record(ws: list[warnings.WarningMessage]) -> list[str]:
    seen: list[str] = []
    for w in ws:
        msg = f"{w.category.__name__}: {str(w.message).strip().splitlines()[0]}"
        if msg not in seen:
            seen.append(msg)
    return seen


def fit_success(df: pd.DataFrame, params: Params, factors: tuple[str, ...] = ("mode", "rope"),
                subgroup: str = "all", cell: str = "") -> ModelFit:
    """Fit success ~ factors by GEE, or by Firth logistic regression when the data separate."""
    if df["participant"].nunique() < 2:
        raise InputError(f"fit_success: {df['participant'].nunique()} participant(s) for subgroup "
                         f"{subgroup!r} {cell}: need at least 2 clusters")
    X, levels = design(df, factors, params)
    y = df["success"].to_numpy(dtype=float)
    groups = df["participant"].to_numpy()
    reasons = separation_reasons(df, factors)
    a = params.analysis
    common = dict(metric="success", subgroup=subgroup, cell=cell, names=list(X.columns),
                  n_obs=len(df), n_groups=len(set(groups)), levels=levels)
    if not reasons:
        with warnings.catch_warnings(record=True) as ws:
            warnings.simplefilter("always")
            model = sm.GEE(y, X.to_numpy(), groups=groups, family=sm.families.Binomial(),
                           cov_struct=sm.cov_struct.Exchangeable())
            res = model.fit(cov_type="bias_reduced", ddof_scale=a.gee_ddof_scale)
        recorded = _record(ws)
        if res is None:
            reasons.append("GEE did not converge")
        else:
            beta = np.asarray(res.params, dtype=float)
            covs = {"robust": np.asarray(res.cov_robust), "bias_reduced": np.asarray(res.cov_robust_bc)}
            se = _sqrt(np.diag(covs["robust"]))
            if not (np.all(np.isfinite(beta)) and np.all(np.isfinite(se))):
                reasons.append("GEE returned NaN coefficients or standard errors")
            elif np.max(np.abs(beta[1:])) > a.separation_abs_coef:
                k = int(np.argmax(np.abs(beta[1:]))) + 1
                reasons.append(f"GEE coefficient {X.columns[k]} = {beta[k]:.3g} beyond "
                               f"+/-{a.separation_abs_coef:g}")
            else:
                fit = ModelFit(kind="GEE", beta=beta, covs=covs, stars_cov=a.gee_stars_cov,
                               warnings=recorded, **common)
                fit.extra["exchangeable_corr"] = float(np.ravel(model.cov_struct.dep_params)[0])
                return fit
    Xn = X.to_numpy()
    fr = firth_logit(Xn, y, max_iter=a.firth_max_iter, tol=a.firth_tol)
    fit = ModelFit(kind="Firth", beta=fr.beta, covs={"penalised": fr.cov}, stars_cov="penalised",
                   X=Xn, y=y, **common)
    fit.notes.append("separation (" + "; ".join(reasons) + "): Firth penalised logistic "
                     "regression with penalised likelihood-ratio tests instead of GEE "
                     "(observations treated as independent)")
    if not fr.converged:
        fit.notes.append(f"Firth fit stopped after {fr.n_iter} iterations without converging")
    fit.extra["penalised_loglik"] = fr.loglik
    return fit


def fit_lmm(df: pd.DataFrame, ycol: str, params: Params, factors: tuple[str, ...] = ("mode", "rope"),
            subgroup: str = "all", cell: str = "", metric: str | None = None) -> ModelFit:
    """Fit ``ycol ~ factors + (1 | participant)`` by REML with several optimizers, keep the best."""
    d = df[np.isfinite(df[ycol].to_numpy(dtype=float))]
    if len(d) == 0:
        raise InputError(f"fit_lmm: no values of {ycol!r} for subgroup {subgroup!r} {cell}")
    X, levels = design(d, factors, params)
    y = d[ycol].to_numpy(dtype=float)
    groups = d["participant"].to_numpy()
    if len(d) <= X.shape[1] + 1 or len(set(groups)) < 2:
        raise InputError(f"fit_lmm: {len(d)} values of {ycol!r} from {len(set(groups))} participant(s) "
                         f"for subgroup {subgroup!r} {cell}: too few for {X.shape[1]} fixed effects "
                         "and a random intercept")
    a = params.analysis
    tries: list[tuple[str, object, str, list[str]]] = []

    def attempt(methods: tuple[str, ...]) -> None:
        for method in methods:
            with warnings.catch_warnings(record=True) as ws:
                warnings.simplefilter("always")
                try:
                    res = sm.MixedLM(y, X.to_numpy(), groups=groups).fit(reml=True, method=[method])
                except (np.linalg.LinAlgError, ValueError) as err:
                    tries.append((method, None, f"{type(err).__name__}: {err}", []))
                    continue
            tries.append((method, res, "", _record(ws)))

    def settled() -> bool:
        good = [t[1] for t in tries if t[1] is not None and t[1].converged and np.isfinite(t[1].llf)]
        return bool(good) and max(r.llf for r in good) - min(r.llf for r in good) <= a.lmm_llf_tol

    attempt(a.lmm_optimizers)
    if not settled():
        attempt(a.lmm_fallback_optimizers)
    ok = [t for t in tries if t[1] is not None and np.isfinite(t[1].llf)]
    if not ok:
        raise InputError(f"fit_lmm: every optimizer failed for {metric or ycol} ({subgroup} {cell}): "
                         + "; ".join(f"{m}: {e}" for m, _, e, _ in tries))
    conv = [t for t in ok if t[1].converged]
    method, res, _, recorded = max(conv or ok, key=lambda t: t[1].llf)
    fit = ModelFit(metric=metric or ycol, subgroup=subgroup, cell=cell, kind="LMM",
                   names=list(X.columns), beta=np.asarray(res.fe_params, dtype=float),
                   covs={"model": _gls_cov(X.to_numpy(), groups, float(res.scale),
                                           float(np.asarray(res.cov_re)[0, 0]))},
                   stars_cov="model",
                   n_obs=len(d), n_groups=len(set(groups)), levels=levels, warnings=recorded)
    var_re = float(np.asarray(res.cov_re)[0, 0])
    fit.extra.update(optimizer=method, reml_llf=float(res.llf), participant_sd=float(np.sqrt(max(var_re, 0))),
                     residual_sd=float(np.sqrt(res.scale)))
    if not conv:
        fit.notes.append(f"no optimizer converged ({', '.join(params.analysis.lmm_optimizers)}); "
                         f"kept {method} with the highest REML llf {res.llf:.4f}")
    if var_re <= 1e-6 * res.scale:
        fit.notes.append("participant variance on the boundary (~0): the random intercept "
                         "is not identified; fixed effects equal OLS")
    failed = [f"{m}: {e}" for m, r, e, _ in tries if r is None]
    llfs = [r.llf for _, r, _, _ in ok]
    if max(llfs) - min(llfs) > a.lmm_llf_tol or failed:
        fit.notes.append("optimizers: " + ", ".join(
            [f"{m} REML llf {r.llf:.4f}{'' if r.converged else ' (not converged)'}"
             for m, r, _, _ in ok] + [f"{f} (failed)" for f in failed]) + f"; kept {method}")
    return fit


def _gls_cov(X: np.ndarray, groups: np.ndarray, sigma2: float, tau2: float) -> np.ndarray:
    """Fixed-effect covariance ``(X' V^-1 X)^-1`` at the REML variance estimates (lme4's ``vcov``).

    ``V_i = sigma2 I + tau2 J`` per participant (random intercept), so
    ``X_i' V_i^-1 X_i = (X_i'X_i - tau2 / (sigma2 + n_i tau2) s_i s_i') / sigma2``
    with ``s_i = X_i' 1``. statsmodels' ``cov_params()`` instead inverts the joint
    Hessian over fixed effects and variance parameters, which differs slightly in
    unbalanced data; we align with lme4, the reference implementation.
    """
    info = np.zeros((X.shape[1], X.shape[1]))
    tau2 = max(tau2, 0.0)
    for g in np.unique(groups):
        Xi = X[groups == g]
        si = Xi.sum(axis=0)
        info += (Xi.T @ Xi - tau2 / (sigma2 + len(Xi) * tau2) * np.outer(si, si)) / sigma2
    return np.linalg.inv(info)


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
    cols = [i for n, i in idx.items() if n.startswith(f"{factor}[")]

    def member(col: str | None) -> np.ndarray:
        if col is None:
            return ~np.any(fit.X[:, cols] == 1.0, axis=1)
        return fit.X[:, idx[col]] == 1.0

    ma, mb = member(a), member(b)
    table = [[int(fit.y[ma].sum()), int((1 - fit.y[ma]).sum())],
             [int(fit.y[mb].sum()), int((1 - fit.y[mb]).sum())]]
    return float(fisher_exact(table)[1])


def pairwise(fit: ModelFit, factor: str, params: Params) -> pd.DataFrame:
    """All pairwise level contrasts of ``factor`` (A minus B, A the later level), Holm within them."""
    levels = fit.levels.get(factor, [])
    names = fit.names
    idx = {n: i for i, n in enumerate(names)}
    rows = []
    cov = fit.covs[fit.stars_cov]
    for b_lev, a_lev in itertools.combinations(levels, 2):
        c = np.zeros(len(names))
        ca, cb = f"{factor}[{a_lev}]", f"{factor}[{b_lev}]"
        if ca in idx:
            c[idx[ca]] += 1.0
        if cb in idx:
            c[idx[cb]] -= 1.0
        est = float(c @ fit.beta)
        se = float(_sqrt(c @ cov @ c))
        z = est / se if se > 0 else np.nan
        if not np.isfinite(se):
            fit.notes.append(f"{factor} contrast {a_lev} - {b_lev}: covariance not positive "
                             "definite, no standard error")
        if fit.kind == "Firth":
            T = _null_map(names, ca if ca in idx else None, cb if cb in idx else None)
            _, p = firth_lrt(fit.X, fit.y, T, max_iter=params.analysis.firth_max_iter,
                             tol=params.analysis.firth_tol)
            method = "Firth penalised LRT"
            p_exact = _fisher(fit, factor, ca if ca in idx else None, cb if cb in idx else None)
        else:
            p = float(2.0 * norm.sf(abs(z)))
            method = (f"GEE Wald z ({fit.stars_cov} cov)" if fit.kind == "GEE"
                      else "LMM Wald z (REML)")
        if fit.kind != "Firth":
            p_exact = np.nan
        se_r = p_r = np.nan
        if "robust" in fit.covs:
            se_r = float(_sqrt(c @ fit.covs["robust"] @ c))
            p_r = float(2.0 * norm.sf(abs(est / se_r)))
        rows.append([fit.metric, fit.subgroup, fit.cell, factor, a_lev, b_lev, est, se, z, p,
                     np.nan, "", se_r, p_r, p_exact, method, fit.n_obs])
    out = pd.DataFrame(rows, columns=CONTRAST_COLUMNS)
    if len(out):
        out["p_holm"] = holm(out["p_unc"].to_numpy())
        out["stars"] = [stars(p, params) for p in out["p_holm"]]
    return out
