"""The study's models: GEE for success, linear mixed models for times and answers, Firth fallback.

- Success: GEE, binomial family, logit link, exchangeable working correlation,
  clusters = participant, fixed effects mode (+ rope). Both the robust sandwich and
  the Mancl-DeRouen bias-reduced covariance are kept; ``analysis.gee_stars_cov``
  says which one the p-values behind the stars use.
- Separation (a mode or rope level at 0 % or 100 %, or a fitted coefficient that is
  NaN or beyond ``analysis.separation_abs_coef``): the GEE is replaced by
  Firth's penalised logistic regression with penalised likelihood-ratio tests
  (:mod:`assistdlo.analysis.firth`), which stays finite; the fit records why.
- Completion time (successful trials) and each questionnaire item: ``MixedLM`` with
  a random intercept per participant, REML, fitted with every optimizer in
  ``analysis.lmm_optimizers``; the highest REML log-likelihood among the
  converged fits is kept. Convergence and boundary warnings are recorded on the fit
  (``warnings``, ``notes``) and shown in the report.

Fixed-effect designs use treatment coding with the first level of the study
design's order present as reference (paper: PT, Green); columns are named
``Intercept``, ``mode[VA]``, ``rope[Blue]``, ``mode[VA]:expertise[expert]``, ...
Contrasts and interaction tests are in :mod:`assistdlo.analysis.contrasts`. A model
that cannot be estimated raises :class:`NotEstimable` with the reason.

Each fit takes the two parameter sections it reads: ``study``
(:class:`~assistdlo.analysis.params.StudyParams`: ``modes`` and ``ropes``, the level
order when ``order`` does not give one) and ``analysis``
(:class:`~assistdlo.analysis.params.AnalysisParams`: the model settings).
"""

from __future__ import annotations

import gc
import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import statsmodels.api as sm
from statsmodels.stats.multitest import multipletests

from assistdlo.analysis.firth import firth_logit
from assistdlo.analysis.params import AnalysisParams, StudyParams
from assistdlo.errors import InputError, SolverError

__all__ = [
    "ModelFit",
    "NotEstimable",
    "design",
    "fit_lmm",
    "fit_success",
    "holm",
    "separation_reasons",
    "stars",
]


class NotEstimable(InputError):
    """A model cannot be estimated from these data; the message says why (shown as 'not estimable (why)')."""


def _full_rank(X: pd.DataFrame) -> None:
    rank = int(np.linalg.matrix_rank(X.to_numpy()))
    if rank < X.shape[1]:
        raise NotEstimable(f"the design ({X.shape[0]} rows, {X.shape[1]} columns: "
                           f"{', '.join(X.columns)}) has rank {rank}: some factor levels are confounded "
                           "or empty in this subset")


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
        for col, val in (("terms", str(self.extra.get("terms", ""))), ("metric", self.metric),
                         ("subgroup", self.subgroup), ("cell", self.cell), ("model", self.kind)):
            out.insert(0, col, val)
        return out


def _sqrt(v: np.ndarray | float) -> np.ndarray:
    """Square root of variances; a negative variance (broken covariance) gives NaN, silently."""
    v = np.asarray(v, dtype=float)
    return np.sqrt(np.where(v >= 0, v, np.nan))


def stars(p: float, analysis: AnalysisParams | None = None) -> str:
    """'***', '**', '*' or '' for p below ``analysis.star_3/2/1`` (default 0.001/0.01/0.05)."""
    a = analysis or AnalysisParams()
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


def design(df: pd.DataFrame, factors: tuple[str, ...], study: StudyParams,
           order: dict[str, tuple[str, ...]] | None = None) -> tuple[pd.DataFrame, dict]:
    """Treatment-coded fixed-effect design (n, p) and the levels present per factor.

    ``factors`` are column names, or ``"a:b"`` for the interaction of two of them
    (columns ``a[x]:b[y]`` for every non-reference pair). Level order: ``order``
    (a study design), else ``study.modes`` / ``study.ropes`` for mode/rope, else order
    of appearance.
    """
    base = {"mode": study.modes, "rope": study.ropes}
    cols: dict[str, np.ndarray] = {"Intercept": np.ones(len(df))}
    levels: dict[str, list[str]] = {}

    def lv_of(f: str) -> list[str]:
        if f not in levels:
            present = list(pd.unique(df[f].dropna()))
            ref = (order or {}).get(f) or base.get(f) or ()
            levels[f] = [v for v in ref if v in set(present)] + [v for v in present if v not in set(ref)]
        return levels[f]

    for f in factors:
        if ":" in f:
            a, b = f.split(":")
            for la in lv_of(a)[1:]:
                for lb in lv_of(b)[1:]:
                    cols[f"{a}[{la}]:{b}[{lb}]"] = ((df[a] == la) & (df[b] == lb)).to_numpy(dtype=float)
            continue
        for lev in lv_of(f)[1:]:
            cols[f"{f}[{lev}]"] = (df[f] == lev).to_numpy(dtype=float)
    return pd.DataFrame(cols, index=df.index), levels


def separation_reasons(df: pd.DataFrame, factors: tuple[str, ...], outcome: str = "success") -> list[str]:
    """All-success / all-failure margins of the outcome over each factor level (and overall);
    ``"a:b"`` checks every cell of the two factors."""
    y = df[outcome].astype(bool)
    out = []
    if y.all() or (~y).all():
        out.append(f"every trial is a {'success' if y.all() else 'failure'}")
    for f in factors:
        keys = f.split(":")
        for lev, g in y.groupby([df[k] for k in keys] if len(keys) > 1 else df[f], sort=False):
            k, n = int(g.sum()), len(g)
            if k in (0, n):
                name = " x ".join(keys)
                out.append(f"{name} {lev!r}: {k}/{n} successes")
    return out


def _record(ws: list[warnings.WarningMessage]) -> list[str]:
    seen: list[str] = []
    for w in ws:
        msg = f"{w.category.__name__}: {str(w.message).strip().splitlines()[0]}"
        if msg not in seen:
            seen.append(msg)
    return seen


def fit_success(df: pd.DataFrame, study: StudyParams, analysis: AnalysisParams,
                factors: tuple[str, ...] = ("mode", "rope"),
                subgroup: str = "all", cell: str = "",
                order: dict[str, tuple[str, ...]] | None = None) -> ModelFit:
    """Fit success ~ factors by GEE, or by Firth logistic regression when the data separate.

    Raises
    ------
    NotEstimable
        Fewer than 2 participants, or a design without full column rank.
    """
    if df["participant"].nunique() < 2:
        raise NotEstimable(f"{df['participant'].nunique()} participant(s): GEE needs at least 2 "
                           "clusters")
    X, levels = design(df, factors, study, order)
    _full_rank(X)
    y = df["success"].to_numpy(dtype=float)
    groups = df["participant"].to_numpy()
    reasons = separation_reasons(df, factors)
    a = analysis
    common = dict(metric="success", subgroup=subgroup, cell=cell, names=list(X.columns),
                  n_obs=len(df), n_groups=len(set(groups)), levels=levels)
    if not reasons:
        with warnings.catch_warnings(record=True) as ws:
            warnings.simplefilter("always")
            model = sm.GEE(y, X.to_numpy(), groups=groups, family=sm.families.Binomial(),
                           cov_struct=sm.cov_struct.Exchangeable())
            try:
                res = model.fit(cov_type="bias_reduced", ddof_scale=a.gee_ddof_scale)
            except (np.linalg.LinAlgError, ValueError, ZeroDivisionError, FloatingPointError) as err:
                res = None
                reasons.append(f"GEE failed ({type(err).__name__}: {err})")
        recorded = _record(ws)
        if res is None:
            if not reasons:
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
    try:
        fr = firth_logit(Xn, y, max_iter=a.firth_max_iter, tol=a.firth_tol)
    except (SolverError, InputError, np.linalg.LinAlgError) as err:
        raise NotEstimable(f"separation ({'; '.join(reasons)}) and the Firth fit failed: {err}") from err
    fit = ModelFit(kind="Firth", beta=fr.beta, covs={"penalised": fr.cov}, stars_cov="penalised",
                   X=Xn, y=y, **common)
    fit.notes.append("separation (" + "; ".join(reasons) + "): Firth penalised logistic "
                     "regression with penalised likelihood-ratio tests instead of GEE "
                     "(observations treated as independent)")
    if not fr.converged:
        fit.notes.append(f"Firth fit stopped after {fr.n_iter} iterations without converging")
    fit.extra["penalised_loglik"] = fr.loglik
    return fit


def fit_lmm(df: pd.DataFrame, ycol: str, study: StudyParams, analysis: AnalysisParams,
            factors: tuple[str, ...] = ("mode", "rope"),
            subgroup: str = "all", cell: str = "", metric: str | None = None,
            order: dict[str, tuple[str, ...]] | None = None) -> ModelFit:
    """Fit ``ycol ~ factors + (1 | participant)`` by REML with several optimizers, keep the best.

    Raises
    ------
    NotEstimable
        No values, too few for the parameters, one participant, a rank-deficient design
        or constant values (zero residual variance).
    """
    d = df[np.isfinite(df[ycol].to_numpy(dtype=float))]
    if len(d) == 0:
        raise NotEstimable(f"no values of {ycol!r}")
    X, levels = design(d, factors, study, order)
    y = d[ycol].to_numpy(dtype=float)
    groups = d["participant"].to_numpy()
    if len(d) <= X.shape[1] + 1 or len(set(groups)) < 2:
        raise NotEstimable(f"{len(d)} values of {ycol!r} from {len(set(groups))} participant(s): too "
                           f"few for {X.shape[1]} fixed effects and a random intercept")
    _full_rank(X)
    if np.ptp(y) == 0:
        raise NotEstimable(f"every value of {ycol!r} is {y[0]:g}: no variance to model")
    a = analysis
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
        raise NotEstimable("every optimizer failed: " + "; ".join(f"{m}: {e}" for m, _, e, _ in tries))
    conv = [t for t in ok if t[1].converged]
    method, res, _, recorded = max(conv or ok, key=lambda t: t[1].llf)
    try:
        cov = _gls_cov(X.to_numpy(), groups, float(res.scale), float(np.asarray(res.cov_re)[0, 0]))
    except np.linalg.LinAlgError as err:
        raise NotEstimable(f"singular fixed-effect information matrix ({err})") from err
    fit = ModelFit(metric=metric or ycol, subgroup=subgroup, cell=cell, kind="LMM",
                   names=list(X.columns), beta=np.asarray(res.fe_params, dtype=float),
                   covs={"model": cov},
                   stars_cov="model",
                   n_obs=len(d), n_groups=len(set(groups)), levels=levels, warnings=recorded)
    var_re = float(np.asarray(res.cov_re)[0, 0])
    fit.extra.update(optimizer=method, reml_llf=float(res.llf), participant_sd=float(np.sqrt(max(var_re, 0))),
                     residual_sd=float(np.sqrt(res.scale)),
                     total_sd=float(np.sqrt(max(var_re, 0) + res.scale)))
    if not conv:
        fit.notes.append(f"no optimizer converged ({', '.join(a.lmm_optimizers)}); "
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
