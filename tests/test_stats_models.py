"""Models: Holm, stars, Firth (against independent computations), separation, MixedLM diagnostics."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
import statsmodels.api as sm
import statsmodels.formula.api as smf
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize
from scipy.stats import chi2

from assistdlo.analysis.contrasts import pairwise
from assistdlo.analysis.firth import firth_logit, firth_lrt, penalised_loglik
from assistdlo.analysis.models import (
    ModelFit,
    fit_lmm,
    fit_success,
    holm,
    separation_reasons,
    stars,
)
from assistdlo.analysis.params import AnalysisParams, StudyParams
from assistdlo.analysis.pipeline import load_study
from assistdlo.analysis.report import to_booktabs
from assistdlo.analysis.study import merge_survey
from assistdlo.errors import InputError

STUDY, ANALYSIS = StudyParams(), AnalysisParams()


@pytest.fixture(scope="module")
def trials() -> pd.DataFrame:
    return load_study()[0]


def test_holm_by_hand():
    # p = (0.01, 0.04, 0.03, 0.005). Sorted: 0.005, 0.01, 0.03, 0.04; multiply by m - i + 1
    # = 4, 3, 2, 1: 0.02, 0.03, 0.06, 0.04; running max: 0.02, 0.03, 0.06, 0.06.
    # Back in the original order: 0.01 -> 0.03, 0.04 -> 0.06, 0.03 -> 0.06, 0.005 -> 0.02.
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    # NaN stays NaN and is not counted, so m = 3: sorted 0.2, 0.6, 0.7 times 3, 2, 1 = 0.6, 1.2,
    # 0.7; capped at 1 and running max: 0.6, 1, 1. Original order: 0.6 -> 1, 0.2 -> 0.6, 0.7 -> 1.
    np.testing.assert_allclose(holm([0.6, np.nan, 0.2, 0.7]), [1.0, np.nan, 0.6, 1.0])


def test_stars_thresholds():
    assert [stars(p) for p in (0.2, 0.05, 0.049, 0.01, 0.0099, 0.001, 0.0009, np.nan)] == \
        ["", "", "*", "*", "**", "**", "***", ""]


def test_firth_2x2_closed_form():
    """For one binary covariate the Firth fit is the logistic fit of the table with 1/2 added to
    each cell (Firth 1993): slope = log((a+.5)(d+.5) / ((b+.5)(c+.5))), even with a zero cell."""
    a, b, c, d = 12, 0, 8, 4      # x=1: 12 successes, 0 failures; x=0: 8 successes, 4 failures
    x = np.r_[np.ones(a + b), np.zeros(c + d)]
    y = np.r_[np.ones(a), np.zeros(b), np.ones(c), np.zeros(d)]
    X = np.column_stack([np.ones_like(x), x])
    fit = firth_logit(X, y)
    assert fit.converged
    assert fit.beta[0] == pytest.approx(np.log((c + 0.5) / (d + 0.5)), abs=1e-9)
    assert fit.beta[1] == pytest.approx(np.log((a + 0.5) * (d + 0.5) / ((b + 0.5) * (c + 0.5))), abs=1e-9)


def test_firth_matches_direct_maximisation_and_lrt():
    rng = np.random.default_rng(3)
    n = 40
    X = np.column_stack([np.ones(n), rng.normal(size=n), (np.arange(n) % 3 == 0).astype(float)])
    y = (X[:, 1] + rng.normal(size=n) > 0).astype(float)
    y[X[:, 2] == 1] = 1.0                               # quasi-separation in the third column
    fit = firth_logit(X, y)
    direct = minimize(lambda b: -penalised_loglik(b, X, y), np.zeros(3), method="Nelder-Mead",
                      options={"xatol": 1e-10, "fatol": 1e-12, "maxiter": 20000})
    np.testing.assert_allclose(fit.beta, direct.x, atol=1e-5)
    assert np.all(np.abs(fit.beta) < 10)
    # LRT of beta_2 = 0: the restricted maximum of the same l* (penalty of the full design).
    T = np.eye(3)[:, :2]
    restricted = minimize(lambda g: -penalised_loglik(T @ g, X, y), np.zeros(2), method="Nelder-Mead",
                          options={"xatol": 1e-10, "fatol": 1e-12, "maxiter": 20000})
    stat, p = firth_lrt(X, y, T)
    assert stat == pytest.approx(2 * (fit.loglik + restricted.fun), abs=1e-6)
    assert p == pytest.approx(chi2.sf(stat, 1))


def test_firth_rejects_bad_input():
    with pytest.raises(InputError, match="only 0 and 1"):
        firth_logit(np.ones((3, 1)), np.array([0, 1, 2]))
    with pytest.raises(InputError, match="rank deficient"):
        firth_logit(np.ones((4, 2)), np.array([0, 1, 0, 1]))


def test_separated_cell_uses_firth(trials):
    """Naive users on Orange with SA-CBF are 12/12: a mode-only GEE would separate."""
    cell = trials[(trials["rope"] == "Orange") & (trials["expertise"] == "naive")]
    assert separation_reasons(cell, ("mode",)) == ["mode 'SA-CBF': 12/12 successes"]
    fit = fit_success(cell, STUDY, ANALYSIS, factors=("mode",), subgroup="naive", cell="Orange")
    assert fit.kind == "Firth" and "separation" in fit.notes[0]
    assert np.all(np.isfinite(fit.beta)) and np.max(np.abs(fit.beta)) < ANALYSIS.separation_abs_coef
    c = pairwise(fit, "mode", ANALYSIS)
    assert len(c) == 6 and set(c["method"]) == {"Firth penalised LRT"}
    assert c["p_unc"].between(0, 1).all()


def test_whole_mode_at_100_percent_detected(trials):
    d = trials.copy()
    d.loc[d["mode"] == "SA-CBF", "success"] = True
    fit = fit_success(d, STUDY, ANALYSIS)
    assert fit.kind == "Firth" and "mode 'SA-CBF': 88/88 successes" in fit.notes[0]


def test_huge_coefficient_triggers_firth(trials):
    """No 0/100 % margin, but a coefficient beyond the threshold still counts as separation."""
    fit = fit_success(trials, STUDY, replace(ANALYSIS, separation_abs_coef=0.5))
    assert fit.kind == "Firth" and "beyond +/-0.5" in fit.notes[0]


def test_gee_design_matches_formula_api(trials):
    ours = fit_success(trials, STUDY, ANALYSIS)
    assert ours.kind == "GEE"
    d = trials.assign(y=trials["success"].astype(float))
    ref = smf.gee("y ~ C(mode, Treatment('PT')) + C(rope, Treatment('Green'))", groups="participant",
                  data=d, family=sm.families.Binomial(), cov_struct=sm.cov_struct.Exchangeable()
                  ).fit(ddof_scale=0)
    names = {"C(mode, Treatment('PT'))[T.VA]": "mode[VA]", "C(rope, Treatment('Green'))[T.Orange]": "rope[Orange]"}
    for ref_name, our_name in names.items():
        assert ours.beta[ours.names.index(our_name)] == pytest.approx(ref.params[ref_name], rel=1e-8)
    # bias-reduced SEs are larger than robust ones with 22 clusters (NOTES: 5-10 %)
    se_r = np.sqrt(np.diag(ours.covs["robust"]))
    se_b = np.sqrt(np.diag(ours.covs["bias_reduced"]))
    assert np.all(se_b > se_r)


def test_pairwise_contrast_by_hand(trials):
    fit = fit_lmm(trials[trials["success"]], "completion_time_s", STUDY, ANALYSIS, metric="tct")
    c = pairwise(fit, "mode", ANALYSIS).set_index(["A", "B"])
    i, j = fit.names.index("mode[SA-CBF]"), fit.names.index("mode[VA]")
    V = fit.covs["model"]
    est = fit.beta[i] - fit.beta[j]
    se = np.sqrt(V[i, i] + V[j, j] - 2 * V[i, j])
    assert c.loc[("SA-CBF", "VA"), "estimate"] == pytest.approx(est)
    assert c.loc[("SA-CBF", "VA"), "se"] == pytest.approx(se)
    assert c.loc[("VA", "PT"), "estimate"] == pytest.approx(fit.beta[j])
    assert (c["p_holm"] >= c["p_unc"]).all()


def test_lmm_keeps_best_optimum_and_reports_boundary():
    """No participant effect at all: the variance sits on the boundary, which must be reported."""
    rng = np.random.default_rng(0)
    rows = [{"participant": f"P{p}", "mode": m, "rope": r, "y": float(rng.normal())}
            for p in range(8) for m in STUDY.modes for r in STUDY.ropes]
    d = pd.DataFrame(rows)
    d["y"] -= d.groupby("participant")["y"].transform("mean")   # exactly zero between-participant spread
    fit = fit_lmm(d, "y", STUDY, ANALYSIS, metric="y")
    assert any("boundary" in n for n in fit.notes)
    ols = sm.OLS(d["y"].to_numpy(), np.column_stack([np.ones(len(d))] + [
        (d["mode"] == m).to_numpy(float) for m in STUDY.modes[1:]] + [
        (d["rope"] == r).to_numpy(float) for r in STUDY.ropes[1:]])).fit()
    np.testing.assert_allclose(fit.beta, ols.params, atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0, 1, allow_nan=False), min_size=1, max_size=12))
def test_holm_invariants(p):
    adj = holm(p)
    assert np.all(adj >= np.asarray(p) - 1e-15) and np.all(adj <= 1.0)
    order = np.argsort(p, kind="stable")
    assert np.all(np.diff(adj[order]) >= -1e-15)      # monotone in the raw p


def test_failed_optimizer_is_reported_and_fallback_used():
    """lbfgs hits a singular matrix on this item; the fallback optimizers take over, visibly."""
    merged = merge_survey(*load_study())
    a = replace(ANALYSIS, lmm_optimizers=("lbfgs",))
    fit = fit_lmm(merged, "CTRL", STUDY, a)
    ref = fit_lmm(merged, "CTRL", STUDY, ANALYSIS)
    assert any("lbfgs" in n and "(failed)" in n for n in fit.notes)
    assert fit.extra["optimizer"] in ANALYSIS.lmm_fallback_optimizers
    assert fit.extra["reml_llf"] == pytest.approx(ref.extra["reml_llf"], abs=1e-4)


def test_booktabs_escapes():
    tex = to_booktabs(pd.DataFrame({"rate %": ["5_1"], "p": [0.0001]}), "A & B", "tab:x")
    assert r"\textbf{rate \%}" in tex and r"5\_1" in tex and r"\caption{A \& B}" in tex
    assert tex.index(r"\toprule") < tex.index(r"\midrule") < tex.index(r"\bottomrule")


def test_firth_contrasts_carry_fisher_exact(trials):
    # Orange, naive: SA-CBF 12/12 vs PT 8/12. Fisher two-sided by hand: with margins 20 successes,
    # 4 failures, 12 per row, P(X = k successes in row SA-CBF) = C(12,k) C(12,20-k) / C(24,20);
    # tables at least as extreme as k=12 are k=12 and k=8: 2 * 495/10626 = 0.0931659...
    cell = trials[(trials["rope"] == "Orange") & (trials["expertise"] == "naive")]
    c = pairwise(fit_success(cell, STUDY, ANALYSIS, factors=("mode",)), "mode",
                 ANALYSIS).set_index(["A", "B"])
    assert c.loc[("SA-CBF", "PT"), "p_exact"] == pytest.approx(2 * 495 / 10626, rel=1e-9)
    assert c.loc[("VA", "PT"), "p_exact"] == pytest.approx(1.0)


def _fake_fit(cov: np.ndarray, kind: str = "GEE") -> ModelFit:
    names = ["Intercept", "mode[b]", "expertise[y]", "mode[b]:expertise[y]"]
    return ModelFit(metric="success", subgroup="all", cell="", kind=kind, names=names,
                    beta=np.array([0.1, 0.5, -0.2, 0.8]), covs={"robust": cov, "bias_reduced": cov},
                    stars_cov="bias_reduced", n_obs=40, n_groups=10,
                    levels={"mode": ["a", "b"], "expertise": ["x", "y"]})


def test_zero_standard_error_is_not_estimable():
    """Issue 11: est / se_r with se_r == 0 raised ZeroDivisionError; now p = NaN with a note."""
    cov = np.diag([0.1, 0.0, 0.1, 0.1])
    out = pairwise(_fake_fit(cov), "mode", ANALYSIS)
    assert np.isnan(out["p_unc"].iloc[0]) and np.isnan(out["p_robust"].iloc[0])
    assert "standard error is 0" in out["note"].iloc[0] and out["stars"].iloc[0] == ""
    cov[1, 1] = np.nan
    assert "not finite" in pairwise(_fake_fit(cov), "mode", ANALYSIS)["note"].iloc[0]


def test_interaction_with_singular_covariance_is_not_estimable():
    from assistdlo.analysis.contrasts import interaction_test

    ok = interaction_test(_fake_fit(np.eye(4) * 0.04), "mode:expertise", ANALYSIS)
    # one coefficient 0.8 with variance 0.04: Wald chi-square 0.8^2 / 0.04 = 16 on 1 df,
    # F = 16 on (1, 10 - 1) df
    assert ok["chisq"] == pytest.approx(16.0) and ok["df"] == 1 and ok["df_denom"] == 9
    assert ok["p"] == pytest.approx(chi2.sf(16.0, 1)) and ok["F"] == pytest.approx(16.0)
    bad = interaction_test(_fake_fit(np.diag([0.1, 0.1, 0.1, 0.0])), "mode:expertise", ANALYSIS)
    assert np.isnan(bad["chisq"]) and "singular covariance" in bad["note"]


def test_bias_reduced_gee_covariance_by_hand():
    """The bias-reduced sandwich against the Mancl-DeRouen formula computed with numpy.

    Mancl & DeRouen (2001), Biometrics 57:126-134, eq. (5):
    ``V = A^-1 [sum_i D_i' V_i^-1 (I - H_ii)^-1 e_i e_i' (I - H_ii)^-T V_i^-1 D_i] A^-1`` with
    ``A = sum_i D_i' V_i^-1 D_i``, ``H_ii = D_i A^-1 D_i' V_i^-1``, ``D_i = diag(mu(1-mu)) X_i``,
    ``V_i = W^1/2 R(alpha) W^1/2`` (exchangeable, binomial scale 1), evaluated at the fitted beta and
    alpha; without the (I - H_ii)^-1 factor it is Liang & Zeger's robust sandwich.
    """
    rng = np.random.default_rng(7)
    rows = []
    for i in range(8):                     # 8 clusters x 2 modes x 2 ropes x 2 repeats
        u = rng.normal(0, 0.8)
        for m in ("a", "b"):
            for r in ("x", "y"):
                for _ in range(2):
                    eta = -0.2 + 0.9 * (m == "b") - 0.5 * (r == "y") + u
                    rows.append({"participant": f"p{i}", "expertise": "g", "mode": m, "rope": r,
                                 "success": bool(rng.random() < 1 / (1 + np.exp(-eta)))})
    df = pd.DataFrame(rows)
    fit = fit_success(df, STUDY, ANALYSIS)
    assert fit.kind == "GEE" and fit.names == ["Intercept", "mode[b]", "rope[y]"]
    X = np.column_stack([np.ones(len(df)), df["mode"].eq("b"), df["rope"].eq("y")]).astype(float)
    y, g = df["success"].to_numpy(float), df["participant"].to_numpy()
    alpha = fit.extra["exchangeable_corr"]
    mu = 1 / (1 + np.exp(-X @ fit.beta))
    A, parts = np.zeros((3, 3)), []
    for c in pd.unique(g):
        k = g == c
        w, n = mu[k] * (1 - mu[k]), int(k.sum())
        D = w[:, None] * X[k]
        R = (1 - alpha) * np.eye(n) + alpha * np.ones((n, n))
        Vinv = np.linalg.inv(np.sqrt(w)[:, None] * R * np.sqrt(w)[None, :])
        A += D.T @ Vinv @ D
        parts.append((D, Vinv, y[k] - mu[k], n))
    Ainv = np.linalg.inv(A)
    meat_lz, meat_md = np.zeros((3, 3)), np.zeros((3, 3))
    for D, Vinv, e, n in parts:
        s = D.T @ Vinv @ e
        meat_lz += np.outer(s, s)
        H = D @ Ainv @ D.T @ Vinv
        s = D.T @ Vinv @ np.linalg.solve(np.eye(n) - H, e)
        meat_md += np.outer(s, s)
    np.testing.assert_allclose(fit.covs["robust"], Ainv @ meat_lz @ Ainv, rtol=1e-9, atol=0)
    np.testing.assert_allclose(fit.covs["bias_reduced"], Ainv @ meat_md @ Ainv, rtol=1e-9, atol=0)
    # the reference values themselves (SEs), so a change of either side shows
    np.testing.assert_allclose(np.sqrt(np.diag(fit.covs["bias_reduced"])),
                               [0.47946219, 0.66944136, 0.4775545], rtol=1e-6)
